"""What a launched run's verdict says: what stopped it first, and no control verdict from a
bag that misses samples."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hydro_bringup.commands.launch import (
    EXIT_BAG_INCOMPLETE,
    _launch_problems,
    bag_incomplete,
    latch_lines,
)

S = 1_000_000_000


def _res(stats):
    return SimpleNamespace(exit_code=0, message="", stats=stats, bag=None)


def test_a_starved_recorder_gives_no_balance_verdict():
    summary = {"experiment": "pendulum", "balanced": False, "plant_ticks": 8000, "samples": 281}
    assert bag_incomplete(summary) == (
        "bag incomplete: 281 of 8000 samples recorded, cannot judge the control (the "
        "recorder fell behind or failed)"
    )
    stats = {"balancer": {"balancer_gave_up": True}}
    problems = _launch_problems(_res(stats), summary)
    assert problems == [bag_incomplete(summary)]  # no "not balanced", no "gave up"
    assert EXIT_BAG_INCOMPLETE not in (0, 1, 2, 130)
    complete = {**summary, "samples": 7950}  # 99.4 %: judged
    assert bag_incomplete(complete) == ""
    assert "the pendulum was not balanced" in _launch_problems(_res(stats), complete)


def test_an_e_stop_is_named_first_with_when_and_why():
    stats = {"plant_sim": {"latches": [{"t_ns": 12 * S + S // 2, "why": "e-stop latched"}]}}
    lines, after = latch_lines(stats, 10 * S, 8.0)
    assert lines == ["plant_sim latched the safe state at 2.50 s: e-stop latched"] and not after
    summary = {
        "experiment": "pendulum",
        "balanced": False,
        "plant_ticks": 100,
        "samples": 100,
        "latches": lines,
    }
    problems = _launch_problems(_res(stats), summary)
    assert problems[0] == lines[0] and "the pendulum was not balanced" in problems


def test_a_latch_after_the_runs_end_is_no_problem_of_the_run():
    """The emulated rig's devices stop with the run's clock, before the driver: the driver's
    heartbeat consumer latching then is shutdown, told apart, not a problem of the run."""
    why = "heartbeat lost: valve (node 1): reset needed"
    stats = {"can_driver": {"latches": [{"t_ns": 15 * S + S // 20, "why": why}]}}
    during, after = latch_lines(stats, 10 * S, 5.0)
    assert during == [] and after == [f"can_driver latched the safe state at 5.05 s: {why}"]
    summary = {"experiment": "pendulum", "balanced": True, "plant_ticks": 5000,
               "samples": 5000, "latches": during, "latches_after_end": after}  # fmt: skip
    assert not any("latched" in p for p in _launch_problems(_res(stats), summary))
    assert latch_lines(stats, 10 * S, 6.0) == ([after[0]], [])  # within a longer run: one


def _run(theta_deg: np.ndarray, t: np.ndarray):
    from hydro_bringup.analysis import RunSeries

    z = np.zeros_like(t)
    return RunSeries(
        t, z, z, z + 2000.0, z, z, np.radians(theta_deg), z, t, z, t, z,
        {"control_start_s": "0.1"}, {}, [],
    )  # fmt: skip


def _catch(t: np.ndarray) -> np.ndarray:
    return -16.0 * np.exp(-t / 0.2)  # in the 1 deg band from 0.55 s on


def test_a_pendulum_that_oscillates_after_it_settled_is_not_balanced():
    from hydro_bringup.analysis import pendulum_metrics

    t = np.arange(16_000) / 1000.0
    calm = pendulum_metrics(_run(_catch(t), t))
    assert calm["balanced"] is True and calm["oscillation"] is None
    theta = _catch(t) + np.where((t >= 4) & (t < 12), 3.0 * np.sin(2 * np.pi * 1.2 * (t - 4)), 0)
    m = pendulum_metrics(_run(theta, t))
    assert m["settle_time_s"] > 11.0  # it did come back to the band, and stayed
    assert m["balanced"] is False and m["oscillated_after_settling"] is True
    osc = m["oscillation"]
    assert osc["signal"] == "pendulum angle" and osc["unit"] == "deg"
    assert 4.0 < osc["start_s"] < 6.5 and 5.0 < osc["duration_s"] <= 8.0  # the 2 s mean lags
    assert osc["frequency_hz"] == pytest.approx(1.2, rel=0.1)
    summary = {"experiment": "pendulum", "plant_ticks": 100, "samples": 100, **m}
    problems = _launch_problems(_res({}), summary)
    assert "the pendulum was not balanced (it oscillated after it had settled)" in problems
    assert any(p.startswith("a sustained oscillation of the pendulum angle: +-") for p in problems)
