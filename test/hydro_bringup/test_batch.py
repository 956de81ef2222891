"""Batched lockstep: the same time series as the node graph in lockstep, run by run; a run
the batch does not model, or one that leaves the graph's path, gives its graph's row."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydro_bringup.experiments.batch import SIGNALS, PendulumBatch, run_batch, series_of
from hydro_bringup.experiments.runs import _merge, pendulum_overrides, run_metadata, run_pendulum
from hydro_bringup.experiments.sweep import (
    METRICS,
    load_spec,
    plan_overrides,
    plan_runs,
    run_one,
    tasks_of,
)
from hydro_bringup.setups import find_config, load_setup

DURATION_S = 3.0
THETA0_DEG = -16.0


@pytest.fixture(scope="module")
def box():
    """20 random plants of the shipped robustness box (its spec, its plan)."""
    spec = load_spec(find_config("sweeps/robustness.yaml"))
    plans = plan_runs(spec)
    samples = np.random.default_rng(26).choice(spec.samples, 20, replace=False)
    return spec, {int(i): next(p for p in plans if p.sample == i) for i in samples}


def _series(signals_row):
    return dict(zip(SIGNALS, signals_row, strict=True))


@pytest.mark.parametrize("servo", ["proposed", "conventional", "proposed_i"])
def test_batched_runs_give_the_graphs_time_series(box, servo):
    spec, plans = box
    setups, graph = [], []
    for plan in plans.values():
        ov = plan_overrides(spec, dataclasses.replace(plan, servo=servo))
        setups.append(load_setup(None, _merge(pendulum_overrides(servo, THETA0_DEG, None), ov)))
        graph.append(run_pendulum(None, servo, THETA0_DEG, DURATION_S, overrides=ov, record=False))
    batch = PendulumBatch([s.values for s in setups])
    signals = batch.run(DURATION_S)
    assert batch.alive.all()
    worst = 0.0
    for i, (setup, res) in enumerate(zip(setups, graph, strict=True)):
        g = res.series
        assert g is not None
        want = {
            "cap_pa": g.cap_pa, "rod_pa": g.rod_pa, "piston_m": g.piston_m,
            "joint_rad": g.joint_rad, "pendulum_rad": g.pendulum_rad, "spool_m": g.spool_m,
            "ref_n": g.ref_n, "cmd_m": g.cmd_m,
        }  # fmt: skip
        got = _series(signals[i])
        for name in SIGNALS:
            assert got[name].shape == want[name].shape, name
            span = float(np.ptp(want[name])) or 1.0
            diff = float(np.max(np.abs(got[name] - want[name]))) / span
            worst = max(worst, diff)
            assert diff <= 1e-9, f"run {i} {name}: {diff:.3g} of the signal's range"
        custom = run_metadata(setup, "pendulum", {"theta0_deg": repr(THETA0_DEG)})
        from hydro_bringup.analysis import summarize

        s = summarize(".", 1.0, series_of(signals[i], batch.period_ns, custom), with_stats=False)
        for key in ("balanced", "settle_time_s", "oscillations", "max_abs_theta_deg_last_1s"):
            assert s[key] == res.summary[key], key
        assert int(batch.saturated[i]) == res.summary["servo_saturated"]
    # the plants differ: the comparison is not of one run with itself
    assert len({signals[i][0].tobytes() for i in range(len(setups))}) == len(setups)


def _spec(**changes):
    spec = load_spec(find_config("sweeps/robustness.yaml"))
    return dataclasses.replace(spec, duration_s=2.0, **changes)


def test_a_run_the_batch_does_not_model_gives_its_graphs_row():
    # a command timeout shorter than a tick: the guard goes safe between two commands
    spec = _spec(fixed={"plant_sim": {"command_timeout_s": 5e-4}})
    plans = [p for p in plan_runs(spec) if p.servo == "proposed"][:2]
    rows = run_batch(spec, plans)
    for plan, row in zip(plans, rows, strict=True):
        want = run_one(spec, plan)
        assert row["run_id"] == plan.run_id and not row["error"]
        assert {k: row[k] for k in METRICS} == pytest.approx({k: want[k] for k in METRICS},
                                                            nan_ok=True)  # fmt: skip
        assert row["safe_cycles"] > 0  # the graph's path: safe between the commands


def test_a_run_that_leaves_the_graphs_path_is_run_as_its_graph():
    # the valve's travel below the servo's: the guard refuses the servo's larger commands
    spec = _spec(fixed={"plant_sim": {"spool_limit_m": 2e-4}})
    plans = [p for p in plan_runs(spec) if p.servo == "conventional"][:2]
    from hydro_bringup.experiments import batch as B

    setup = load_setup(
        None, _merge(pendulum_overrides("conventional", THETA0_DEG, None),
                     plan_overrides(spec, plans[0]))
    )  # fmt: skip
    assert not B.batch_unsupported(setup.values)  # modelled, until a command is refused
    probe = PendulumBatch([setup.values])
    probe.run(spec.duration_s)
    assert not probe.alive[0]
    rows = run_batch(spec, plans)
    for plan, row in zip(plans, rows, strict=True):
        want = run_one(spec, plan)
        for key in METRICS:
            a, b = row[key], want[key]
            assert (math.isnan(a) and math.isnan(b)) or a == b, key
        assert row["safe_cycles"] > 0


def test_hydro_sweep_batch_gives_the_rows_of_the_node_graphs(tmp_path, capsys):
    import json

    from hydro_bringup.cli import main
    from hydro_bringup.experiments.sweep import load_rows, rows_agree, run_sweep

    spec_file = tmp_path / "small.yaml"
    spec_file.write_text(
        "experiment: pendulum\nduration_s: 1.5\nservos: [proposed, proposed_i]\n"
        "samples: 3\nseed: 4\nparameters:\n"
        "  plant_sim.hose_length_m: {uniform: [1.0, 3.0]}\n"
    )
    code = main(["sweep", str(spec_file), "--out", str(tmp_path / "b"), "--batch", "3",
                 "--workers", "1", "--json"])  # fmt: skip
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and res["batch"] == 3 and res["ran"] == 6
    run_sweep(load_spec(spec_file), tmp_path / "g", workers=1)
    agree = rows_agree(load_rows(tmp_path / "b"), load_rows(tmp_path / "g"))
    assert agree["common"] == 6 and agree["identical"] == 6, agree


def test_tasks_hold_one_servo_each_in_plan_order():
    spec = _spec()
    plans = plan_runs(spec)[:12]  # 4 samples x 3 servos, interleaved
    tasks = tasks_of(plans, 3)
    assert [len(t) for t in tasks] == [3, 1, 3, 1, 3, 1]
    assert all(len({p.servo for p in t}) == 1 for t in tasks)
    assert sorted(p.run_id for t in tasks for p in t) == sorted(p.run_id for p in plans)
    assert tasks_of(plans, 1) == [[p] for p in plans]


def test_a_batch_refuses_runs_of_different_shapes():
    a = load_setup(None, pendulum_overrides("proposed", THETA0_DEG, None)).values
    b = load_setup(None, pendulum_overrides("proposed_i", THETA0_DEG, None)).values
    with pytest.raises(ValueError, match="servo kind"):
        PendulumBatch([a, b])
    c = load_setup(None, _merge(pendulum_overrides("proposed", THETA0_DEG, None),
                                {"plant_sim": {"hose_segments": 6}})).values  # fmt: skip
    with pytest.raises(ValueError, match="state size"):
        PendulumBatch([a, c])
    late = {"balancer": {"reference_delay_samples": 2}}
    delayed = load_setup(None, _merge(pendulum_overrides("proposed", THETA0_DEG, None), late))
    with pytest.raises(ValueError, match="delayed F"):
        PendulumBatch([delayed.values])
