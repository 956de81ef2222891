"""hydro sweep: the plan, rows in Parquet read back by pyarrow, resume, failures recorded,
a Dask scheduler and workers on 127.0.0.1 giving the same metrics as local processes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from hydro_bringup.cli import main
from hydro_bringup.experiments.dask_cluster import dask_command, local_dask_cluster
from hydro_bringup.experiments.runs import run_pendulum
from hydro_bringup.experiments.sweep import (
    METRICS,
    load_rows,
    load_spec,
    plan_runs,
    rows_agree,
    run_one,
    run_sweep,
)

REPO = Path(__file__).resolve().parents[2]
SPEC = """
name: tiny
experiment: pendulum
duration_s: 3.0
servos: [proposed, proposed_i]
samples: 3
seed: 7
parameters:
  plant_sim.hose_length_m: {uniform: [1.0, 3.0]}
  plant_sim.valve_flow_gain_scale: {uniform: [1.0, 1.4]}
  plant_sim.coulomb_friction_n: {grid: [0.0, 50.0]}
maps:
  - [plant_sim.hose_length_m, plant_sim.valve_flow_gain_scale]
"""


@pytest.fixture
def spec_file(tmp_path):
    p = tmp_path / "tiny.yaml"
    p.write_text(SPEC)
    return p


def test_the_shipped_specs_load_and_plan_300_runs_per_servo():
    spec = load_spec(REPO / "config" / "sweeps" / "robustness.yaml")
    plans = plan_runs(spec)
    assert len(spec.servos) == 3 and len(spec.draws) >= 6
    assert len(plans) == 3 * 300 and len({p.run_id for p in plans}) == len(plans)
    assert spec.theta0_deg == -16.0
    # every servo meets the same plant draw (paired), and the plan is reproducible
    by_sample = {}
    for p in plans:
        by_sample.setdefault(p.sample, set()).add(tuple(sorted(p.values.items())))
    assert all(len(v) == 1 for v in by_sample.values())
    assert plans == plan_runs(spec)
    # a Latin hypercube: each of 300 equal strata of a uniform draw holds exactly one sample
    d = next(d for d in spec.draws if d.kind == "uniform")
    lo, hi = d.args
    strata = sorted(int((p.values[d.key] - lo) / (hi - lo) * 300) for p in plans[::3])
    assert strata == list(range(300))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("experiment: orbit\nservos: [proposed]\nsamples: 1\nparameters: {}", "experiment"),
        (SPEC.replace("proposed_i]", "pid]"), "servos"),
        (
            SPEC.replace(
                "hose_length_m: {uniform: [1.0, 3.0]}", "hose_length_m: {uniform: [3, 1]}"
            ),
            "lo < hi",
        ),
        (SPEC.replace("plant_sim.hose_length_m", "plant_sim.hose_lenght_m"), "hose_lenght_m"),
        (SPEC.replace("[1.0, 3.0]", "[1.0, 300.0]"), "300"),  # outside the parameter's range
        (SPEC + "colour: red\n", "unknown keys"),
    ],
    ids=["experiment", "servo", "range", "typo", "limit", "key"],
)
def test_a_bad_spec_says_what_is_wrong(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_spec(p)


def test_sweep_rows_resume_and_report(spec_file, tmp_path, capsys):
    out = tmp_path / "sweep"
    # the first 4 runs, then "interrupted": the rerun does only the rest
    assert main(["sweep", str(spec_file), "--out", str(out), "--limit", "4", "--json"]) == 0
    printed = capsys.readouterr()
    first = json.loads(printed.out)
    assert first["ran"] == 4 and first["failed"] == 0
    # what it will do, before it does it, and an estimate once the first wave is in
    assert f"4 runs planned, 0 already in {out}, 4 to run on 2 local worker(s)" in printed.err
    assert "estimated from the first 2 run(s): " in printed.err and "for 2 runs" in printed.err
    assert main(["sweep", str(spec_file), "--out", str(out), "--json"]) == 0
    printed = capsys.readouterr()
    second = json.loads(printed.out)
    assert second == {**second, "planned": 6, "skipped_done": 4, "ran": 2}
    assert f"6 runs planned, 4 already in {out}, 2 to run" in printed.err
    table = pq.read_table(out / "results.parquet")  # pyarrow reads what the sweep wrote
    assert table.num_rows == 6
    cols = set(table.column_names)
    assert {"run_id", "seed", "servo", "error", *METRICS} <= cols
    assert {"plant_sim__hose_length_m", "plant_sim__coulomb_friction_n"} <= cols
    rows = table.to_pylist()
    assert sorted(r["run_id"] for r in rows) == sorted(
        p.run_id for p in plan_runs(load_spec(spec_file))
    )
    # a row is the run of its drawn plant: the same figures as that plant run directly
    for r in (rows[0], next(r for r in rows if r["servo"] != rows[0]["servo"])):
        plant = {k.split("__", 1)[1]: v for k, v in r.items() if k.startswith("plant_sim__")}
        ov = {"plant_sim": {**plant, "seed": r["seed"]}}
        direct = run_pendulum(None, r["servo"], duration_s=3.0, record=False, overrides=ov).summary
        assert r["balanced"] == float(direct["balanced"]), r["run_id"]
        settle = direct["settle_time_s"]
        assert r["settle_time_s"] == pytest.approx(settle or math.nan, nan_ok=True), r["run_id"]
        assert r["oscillations"] == direct["oscillations"], r["run_id"]
    assert main(["sweep-report", str(out)]) == 0
    report = (out / "report" / "report.md").read_text()
    for servo in ("proposed", "proposed_i"):  # the report's balanced share is the rows'
        share = sum(r["balanced"] == 1.0 for r in rows if r["servo"] == servo) / 3
        assert f"| {servo} | 3 | 0 | {share:.1%} |" in report, report
    assert "hose_length_m" in report
    assert (out / "report" / "sweep_parameters.png").stat().st_size > 10_000
    pair = "plant_sim__hose_length_m__vs__plant_sim__valve_flow_gain_scale"
    assert (out / "report" / f"map_{pair}.png").stat().st_size > 10_000  # the spec's map


def test_a_failed_or_hung_run_is_a_row_not_the_end_of_the_sweep(spec_file, tmp_path):
    spec = load_spec(spec_file)
    hung = run_one(spec.__class__(**{**spec.__dict__, "timeout_s": 0.05}), plan_runs(spec)[0])
    assert hung["error"].startswith("TimeoutError") and math.isnan(hung["balanced"])
    broken = spec.__class__(**{**spec.__dict__, "fixed": {"plant_sim": {"substeps": -1}}})
    res = run_sweep(broken, tmp_path / "s", workers=1, limit=2)
    assert res["ran"] == 2 and res["failed"] == 2
    assert all("substeps" in r["error"] for r in load_rows(tmp_path / "s"))


def _metrics(rows):
    """Every metric of every run (NaN as None: NaN never equals itself)."""
    return {r["run_id"]: {k: None if math.isnan(r[k]) else r[k] for k in METRICS} for r in rows}


def test_dask_scheduler_and_two_workers_give_the_local_metrics(tmp_path):
    if dask_command() is None:
        pytest.skip("the dask command is not installed in this environment")
    spec_file = tmp_path / "short.yaml"  # 1 s runs: what is compared is where they ran
    spec_file.write_text(SPEC.replace("duration_s: 3.0", "duration_s: 1.0"))
    spec = load_spec(spec_file)
    assert spec.duration_s == 1.0
    with local_dask_cluster(workers=2) as addr:
        res = run_sweep(spec, tmp_path / "dask", scheduler=addr)
        batched = run_sweep(spec, tmp_path / "dask_batched", scheduler=addr, batch=3)
    assert res["ran"] == 6 and res["failed"] == 0
    assert batched["ran"] == 6 and batched["batch"] == 3  # one task per servo's batch
    agree = rows_agree(load_rows(tmp_path / "dask"), load_rows(tmp_path / "dask_batched"))
    assert agree == {"common": 6, "identical": 6, "differing": []}
    local = run_sweep(spec, tmp_path / "local", workers=2)
    assert local["ran"] == 6
    assert _metrics(load_rows(tmp_path / "dask")) == _metrics(load_rows(tmp_path / "local"))
    agree = rows_agree(load_rows(tmp_path / "dask"), load_rows(tmp_path / "local"))
    assert agree == {"common": 6, "identical": 6, "differing": []}


def test_rows_agree_names_the_runs_whose_metrics_differ():
    base = {k: 1.0 for k in METRICS}
    a = [
        {"run_id": "r1", **base, "error": ""},
        {"run_id": "r2", **base, "balanced": math.nan, "error": ""},
        {"run_id": "r3", **base, "error": ""},
    ]
    b = [
        {"run_id": "r1", **base, "error": ""},
        {"run_id": "r2", **base, "balanced": math.nan, "error": ""},  # NaN equals NaN here
        {"run_id": "r3", **base, "settle_time_s": 1.5, "error": ""},
        {"run_id": "r4", **base, "error": ""},
    ]
    assert rows_agree(a, b) == {"common": 3, "identical": 2, "differing": ["r3"]}
    b[0] = {**b[0], "error": "TimeoutError"}
    assert rows_agree(a, b)["differing"] == ["r1", "r3"]


def test_a_run_kept_in_memory_leaves_no_messages_for_the_cyclic_collector():
    """The graph is a reference cycle that holds the run's messages: they must go when the run
    ends, not at a full collection later (one every few runs of a sweep, about a second)."""
    import gc

    gc.collect()
    gc.disable()
    try:
        res = run_pendulum(None, duration_s=2.0, record=False)
        unreachable = gc.collect()
    finally:
        gc.enable()
    assert res.summary["samples"] == 2000  # the run's whole 2 s reached its summary
    assert unreachable < 20_000  # 2 s: 10 000 messages of ~10 objects each were left before
