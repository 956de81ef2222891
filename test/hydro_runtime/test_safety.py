"""The valve side owns the safe state: stale by arrival or by stamp, backlog, non-finite,
out-of-range, a latched e-stop and faults that only a reset releases."""

from __future__ import annotations

import pytest

from hydro_runtime.safety import ValveGuard

MS = 1_000_000


@pytest.fixture
def g() -> ValveGuard:
    return ValveGuard(1e-3, 0.0, 5 * MS)


def test_fresh_command_is_applied_then_goes_stale_by_arrival(g):
    assert g.output(0, 0) == 0.0 and "no command" in g.reason
    assert g.command(2e-4, 0, 0, 0)
    assert g.output(1 * MS, 1 * MS) == 2e-4 and g.reason == "ok"
    assert g.output(5 * MS, 5 * MS) == 2e-4
    assert g.output(6 * MS, 5 * MS) == 0.0 and "received 6.0 ms ago" in g.reason
    assert g.output(7 * MS, 7 * MS) == 0.0  # stays safe until a new command
    assert g.safe_cycles == 3


def test_command_from_an_old_measurement_is_dropped_on_arrival(g):
    """Arrived just now, but computed from a sample 100 ms old: not fresh."""
    assert not g.command(2e-4, 0, 100 * MS, 100 * MS)
    assert g.dropped == {"stale stamp": 1}
    assert g.output(100 * MS, 100 * MS) == 0.0


def test_command_goes_stale_by_its_stamp_even_while_arrival_is_recent(g):
    assert g.command(3e-4, 10 * MS, 10 * MS, 11 * MS)
    # the monotonic clock says 1 ms since arrival, the stamp clock 6 ms since the measurement
    assert g.output(11 * MS, 16 * MS) == 0.0 and "measurement 6.0 ms old" in g.reason


def test_backlog_of_old_commands_is_dropped_and_counted(g):
    assert g.command(1e-4, 50 * MS, 50 * MS, 50 * MS)
    # 50 commands stamped 0..49 ms arriving late in a burst: all older than the last one, and
    # most older than the timeout
    applied = [g.command(5e-4, k * MS, 51 * MS, 51 * MS) for k in range(50)]
    assert not any(applied)
    assert g.dropped["stale stamp"] == 46 and g.dropped["not newer"] == 4  # k = 46..49
    assert g.output(51 * MS, 51 * MS) == 1e-4  # the newest command stays in force


def test_non_finite_and_out_of_range_are_rejected_and_go_safe(g):
    g.command(5e-4, 0, 0, 0)
    assert not g.command(float("nan"), 1, 1, 1)
    assert g.output(1, 1) == 0.0 and "non-finite" in g.reason
    assert not g.command(2e-3, 2, 2, 2)
    assert g.output(2, 2) == 0.0 and "outside" in g.reason
    assert g.dropped == {"non-finite": 1, "out of range": 1} and g.rejected == 2


def test_estop_latches_until_a_reset_after_release():
    g = ValveGuard(1e-3, 1e-5, 5 * MS)
    g.command(5e-4, 0, 0, 0)
    g.estop(True)
    assert g.output(1, 1) == 1e-5 and g.reason == "e-stop latched"
    g.estop(False)  # releasing the button alone resumes nothing
    assert g.command(4e-4, 2, 2, 2)
    assert g.output(3, 3) == 1e-5 and g.reason == "e-stop latched"
    g.estop(True)
    assert "refused" in g.reset()  # reset while the e-stop is still active
    assert g.output(4, 4) == 1e-5
    g.estop(False)
    assert g.reset() == "" and g.resets == 1
    # after a reset a fresh command is needed: the one from before does not come back
    assert g.output(5, 5) == 1e-5 and "no command" in g.reason
    assert g.command(2e-4, 6, 6, 6)
    assert g.output(7, 7) == 2e-4 and g.reason == "ok"


def test_fault_latches_like_the_estop(g):
    g.command(5e-4, 0, 0, 0)
    g.fault("valve EMCY 0x5530")
    assert g.output(1, 1) == 0.0 and g.reason == "valve EMCY 0x5530"
    g.fault("bus-off")  # the first cause stays the reason
    assert g.command(4e-4, 2, 2, 2)
    assert g.output(2, 2) == 0.0 and g.latched == "valve EMCY 0x5530"
    assert g.reset() == ""
    assert g.command(3e-4, 3, 3, 3) and g.output(3, 3) == 3e-4


def test_arrival_only_watchdog_ignores_stamps():
    g = ValveGuard(1e-3, 0.0, 5 * MS, check_stamps=False)
    assert g.command(2e-4, 0, 100 * MS, 0) and g.command(3e-4, 0, 101 * MS, 0)
    assert g.output(102 * MS, 0) == 3e-4
    assert g.output(107 * MS, 0) == 0.0
