"""hydro tune: the pattern search, the score, and the study with its overlay."""

from __future__ import annotations

import json
import math

import pytest

from hydro_bringup.cli import main
from hydro_bringup.experiments.tune import evaluate_rows, search
from hydro_bringup.setups import find_config, load_setup

SPEC = """
name: tiny
experiment: pendulum
duration_s: 1.5
servos: [proposed]
samples: 5
seed: 3
parameters:
  plant_sim.hose_length_m: {uniform: [0.5, 4.0]}
"""


def test_the_search_climbs_to_the_best_gain_within_its_limits_and_budget():
    calls = []

    def score(g):
        calls.append(dict(g))
        return -(math.log(g["kp_1_s"] / 100.0) ** 2) - math.log(g["tr_s"] / 0.006) ** 2, 0.0

    limits = {"kp_1_s": (0.1, 1e4), "tr_s": (1e-3, 1.0)}
    best, best_score, hist = search(score, {"kp_1_s": 30.0, "tr_s": 0.02}, limits, 60)
    assert hist[0]["values"] == {"kp_1_s": 30.0, "tr_s": 0.02} and len(calls) == len(hist) <= 60
    # within the last factor (2^(1/8)): the factor was refined, not only doubled
    assert abs(math.log(best["kp_1_s"] / 100.0)) < math.log(1.1)
    assert abs(math.log(best["tr_s"] / 0.006)) < math.log(1.1)
    taken = [h["score"] for h in hist if h["taken"]]
    assert taken == sorted(taken) and best_score == taken[-1]
    # an optimum beyond the limit: the search stops at the limit
    best, _, hist = search(
        score, {"kp_1_s": 30.0, "tr_s": 0.005}, {**limits, "kp_1_s": (1, 50)}, 10
    )
    assert best["kp_1_s"] == 50 and all(h["values"]["kp_1_s"] <= 50 for h in hist)
    assert len(hist) <= 10


def test_the_score_is_the_balanced_fraction_then_the_faster_settle():
    rows = [
        {"balanced": 1.0, "settle_time_s": 1.0, "error": ""},
        {"balanced": 1.0, "settle_time_s": 3.0, "error": ""},
        {"balanced": 0.0, "settle_time_s": math.nan, "error": ""},
        {"balanced": math.nan, "settle_time_s": math.nan, "error": "RuntimeError: x"},
    ]
    assert evaluate_rows(rows) == (0.5, -2.0)
    assert evaluate_rows(rows[2:]) == (0.0, -math.inf)
    assert evaluate_rows(rows[:1]) > evaluate_rows(rows[:2])  # same fraction, faster


def test_hydro_tune_writes_a_study_and_an_overlay_that_loads(tmp_path, capsys):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "tune"
    args = ["tune", str(spec), "--servo", "proposed", "--out", str(out), "--train", "3",
            "--budget", "3", "--workers", "1", "--json"]  # fmt: skip
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["train_plants"] == 3 and res["held_out_plants"] == 2 and res["evaluations"] == 3
    assert res["train_balanced_tuned"] >= res["train_balanced_configured"]
    assert res["runs"] == 3 * 3 + 2 * 2
    # the force step with each gain set: the configured gains' is the configured servo's
    from hydro_bringup.experiments.runs import run_step

    step = run_step(None, "proposed", 500.0, 1.0, record=False).summary
    assert res["step_error_rel_configured"] == step["steady_state_error_rel"]
    assert 0.0 <= res["step_error_rel_tuned"] < 0.2 and res["step_rise_time_s_tuned"] > 0
    hist = json.loads((out / "tune.json").read_text())["history"]
    assert len(hist) == 3 and hist[0]["values"] == res["configured"]
    setup = load_setup([find_config("rig.yaml"), out / "overlay.yaml"])
    assert setup.values["force_servo"]["kp_1_s"] == pytest.approx(res["tuned"]["kp_1_s"])
    assert setup.values["balancer"]["tr_s"] == pytest.approx(res["tuned"]["tr_s"])
    assert (out / "tune.png").stat().st_size > 10_000
    assert main(["tune", str(spec), "--servo", "nope", "--out", str(out)]) == 2
    assert main(["tune", str(spec), "--servo", "proposed", "--out", str(out), "--train", "5"]) == 2


@pytest.mark.parametrize("servo", ["proposed", "proposed_i"])
def test_the_shipped_overlays_load_on_the_configuration_and_name_their_servo(servo):
    setup = load_setup([find_config("rig.yaml"), find_config(f"overlays/tuned_{servo}.yaml")])
    assert setup.values["force_servo"]["servo"] == servo
    assert setup.values["balancer"]["tr_s"] == setup.values["force_servo"]["tr_s"]
    assert setup.values["force_servo"]["kp_1_s"] != load_setup(None).values["force_servo"]["kp_1_s"]


def test_the_tuned_proposed_i_keeps_the_force_step_within_its_target():
    from hydro_bringup.experiments.runs import run_step

    params = [find_config("rig.yaml"), find_config("overlays/tuned_proposed_i.yaml")]
    tuned = run_step(None, "proposed_i", 500.0, 1.0, params=params, record=False).summary
    paper = run_step(None, "proposed", 500.0, 1.0, record=False).summary
    assert tuned["steady_state_error_rel"] <= 5e-4 < paper["steady_state_error_rel"]
