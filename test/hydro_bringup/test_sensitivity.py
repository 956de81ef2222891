"""hydro sensitivity: Saltelli points in the spec's box, Sobol' indices that follow the
parameter an outcome depends on, the study written and resumable."""

from __future__ import annotations

import json
import math

import pytest

from hydro_bringup.cli import main
from hydro_bringup.experiments.sensitivity import analyze, outcome, sobol_plans
from hydro_bringup.experiments.sweep import load_rows, load_spec
from hydro_bringup.setups import find_config

SPEC = """
name: tiny
experiment: pendulum
duration_s: 1.5
servos: [proposed, conventional]
samples: 1
seed: 3
parameters:
  plant_sim.hose_length_m: {uniform: [0.5, 4.0]}
  plant_sim.viscous_friction_ns_m: {loguniform: [20.0, 2000.0]}
"""


def test_the_plan_is_n_times_d_plus_2_points_in_the_box():
    spec = load_spec(find_config("sweeps/robustness.yaml"))
    problem, plans = sobol_plans(spec, "proposed", 8)
    d = len(spec.draws)
    assert len(plans) == 8 * (d + 2) and problem["names"] == [x.key for x in spec.draws]
    assert len({p.run_id for p in plans}) == len(plans)
    assert len({p.seed for p in plans}) == 1  # one noise stream: the values alone decide
    for draw in spec.draws:
        lo, hi = draw.args
        vals = [p.values[draw.key] for p in plans]
        assert all(lo <= v <= hi for v in vals), draw.key
        assert max(vals) - min(vals) > 0.5 * (hi - lo), draw.key  # spread over the box
    assert [p.values for p in sobol_plans(spec, "proposed", 8)[1]] == [p.values for p in plans]
    with pytest.raises(ValueError, match="power of 2"):
        sobol_plans(spec, "proposed", 6)


def test_the_indices_follow_the_parameter_an_outcome_depends_on():
    spec = load_spec(find_config("sweeps/robustness.yaml"))
    problem, plans = sobol_plans(spec, "proposed", 256)
    hose, gain = "plant_sim.hose_length_m", "plant_sim.valve_flow_gain_scale"
    rows = [
        {
            "balanced": 1.0 if p.values[hose] > 2.25 else 0.0,
            "settle_time_s": 1.0 + p.values[gain] if p.values[gain] < 1.4 else math.nan,
            "error": "",
        }
        for p in plans
    ]
    idx = analyze(problem, rows, 10.0, spec.seed)
    assert idx["balanced"][hose]["ST"] > 0.8
    assert all(v["ST"] < 0.1 for k, v in idx["balanced"].items() if k != hose)
    assert idx["settle_time_s"][gain]["ST"] > 0.8  # never settled: the run's duration
    assert all(v["ST"] < 0.1 for k, v in idx["settle_time_s"].items() if k != gain)
    some = [{"balanced": 1.0, "settle_time_s": 1.2, "error": ""},
            {"balanced": math.nan, "settle_time_s": math.nan, "error": "RuntimeError: x"},
            {"balanced": 0.0, "settle_time_s": math.nan, "error": ""}]  # fmt: skip
    assert outcome(some, "balanced", 10.0).tolist() == [1.0, 0.0, 0.0]
    assert outcome(some, "settle_time_s", 10.0).tolist() == [1.2, 10.0, 10.0]


def test_hydro_sensitivity_writes_the_study_and_resumes(tmp_path, capsys):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "study"
    args = ["sensitivity", str(spec), "--out", str(out), "--n", "4", "--servo", "proposed",
            "--workers", "1", "--batch", "20", "--json"]  # fmt: skip
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["runs_per_servo"] == 16 and res["failed"] == {"proposed": 0}
    rows = load_rows(out)
    balanced = sum(r["balanced"] == 1.0 for r in rows) / len(rows)
    assert res["balanced_fraction"] == {"proposed": pytest.approx(balanced)}
    assert len(load_rows(out)) == 16
    names = {"plant_sim.hose_length_m", "plant_sim.viscous_friction_ns_m"}
    for indices in res["servos"]["proposed"].values():
        assert "constant" in indices or set(indices) == names
    assert json.loads((out / "sensitivity.json").read_text())["n"] == 4
    assert "# Sobol' indices: tiny, N = 4" in (out / "sensitivity.md").read_text()
    assert (out / "sensitivity_proposed.png").stat().st_size > 10_000
    assert main(args[:-1]) == 0  # the same command again: every run already there
    assert "16 already in" in capsys.readouterr().err.replace("\n", " ")
    assert main(["sensitivity", str(spec), "--out", str(out), "--n", "6"]) == 2
