"""Run series from messages (:mod:`hydro_bringup.analysis`)."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_bringup.analysis import series_from_messages
from hydro_runtime import messages as m
from hydro_runtime import topics as T

from ..conftest import PARAMS


def test_epoch_stamps_keep_every_command_on_its_sample():
    """Real-time stamps are epoch nanoseconds (1.8e18), which float64 holds only to 256 ns:
    the command and force-reference times are taken from t0 in integers, so each is exactly
    its sample's time (before, about a tenth of a real-time bag's commands missed their
    sample, and the fit took the previous command for them)."""
    rng = np.random.default_rng(1)
    t0 = 1_765_800_000_123_456_789
    stamps = t0 + np.arange(2000) * 1_000_000 + rng.integers(-300_000, 300_000, 2000)
    records = []
    for k, st in enumerate(int(s) for s in stamps):
        records += [
            (T.CAP_PRESSURE.name, m.fluid_pressure(st, "cap", 3e6 + k)),
            (T.ROD_PRESSURE.name, m.fluid_pressure(st, "rod", 3e6 - k)),
            (T.JOINT_STATES.name, m.joint_state(st, ("p", "j", "t", "s"), (0.0, 0.0, 0.0, 0.0))),
            (T.VALVE_COMMAND.name, m.joint_state(st, ("valve_spool",), (1e-6 * k,))),
            (T.FORCE_REF.name, m.wrench_x(st, float(k))),
        ]
    s = series_from_messages(records, {})
    assert s is not None and s.t_s.size == 2000
    assert np.array_equal(s.cmd_t_s, s.t_s) and np.array_equal(s.ref_t_s, s.t_s)
    assert np.array_equal(s.t_s, (stamps - stamps[0]) / 1e9)
    assert np.array_equal(s.cmd_m, 1e-6 * np.arange(2000))


def test_a_retune_during_a_run_is_listed_with_its_time_and_values(tmp_path):
    """A lockstep run recorded by the real recorder, the servo retuned at 1 s: the bag holds
    its second parameter set and the summary lists the one change."""
    from hydro_bringup.analysis import parameter_changes, summarize
    from hydro_bringup.experiments.runs import pendulum_overrides
    from hydro_bringup.setups import NODE_CLASSES, load_setup
    from hydro_runtime.lockstep import LockstepGraph
    from hydro_runtime.recorder_node import RecorderNode

    bag = tmp_path / "bag"
    over = {**pendulum_overrides("proposed", -10.0, None), "recorder": {"bag_path": str(bag)}}
    v = load_setup(PARAMS, over).values
    nodes = [NODE_CLASSES[n](v[n]) for n in ("plant_sim", "balancer", "force_servo")]
    graph = LockstepGraph(
        [
            *nodes,
            RecorderNode(v["recorder"], custom_data={"experiment": "pendulum", "rate_hz": "1000"}),
        ]
    )
    graph.run(1.0)
    kp = nodes[2].params["kp_1_s"]
    assert nodes[2].retune({"kp_1_s": 2 * kp}) == ""
    graph.run(1.0)
    graph.shutdown()
    changes = parameter_changes(bag)
    assert [(c["node"], c["name"], c["from"], c["to"]) for c in changes] == [
        ("force_servo", "kp_1_s", kp, 2 * kp)
    ]
    summary = summarize(bag)
    assert summary["parameter_changes"][0]["t_s"] == pytest.approx(1.0, abs=0.01)
