"""What a launched run's verdict says: what stopped it first, and no control verdict from a
bag that misses samples."""

from __future__ import annotations

from types import SimpleNamespace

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
    lines = latch_lines(stats, 10 * S)
    assert lines == ["plant_sim latched the safe state at 2.50 s: e-stop latched"]
    summary = {
        "experiment": "pendulum",
        "balanced": False,
        "plant_ticks": 100,
        "samples": 100,
        "latches": lines,
    }
    problems = _launch_problems(_res(stats), summary)
    assert problems[0] == lines[0] and "the pendulum was not balanced" in problems
