"""The valve side owns the safe state: stale, non-finite, out-of-range, e-stop."""

from __future__ import annotations

from hydro_runtime.safety import ValveGuard

MS = 1_000_000


def test_fresh_command_is_applied_then_goes_stale():
    g = ValveGuard(1e-3, 0.0, 5 * MS)
    assert g.output(0) == 0.0 and "no command" in g.reason
    g.command(2e-4, 0, 0)
    assert g.output(1 * MS) == 2e-4 and g.reason == "ok"
    assert g.output(5 * MS) == 2e-4
    assert g.output(6 * MS) == 0.0 and "stale" in g.reason
    assert g.output(7 * MS) == 0.0  # stays safe until a new command


def test_non_finite_and_out_of_range_are_rejected():
    g = ValveGuard(1e-3, 0.0, 5 * MS)
    g.command(5e-4, 0, 0)
    assert not g.command(float("nan"), 1, 1)
    assert g.output(1) == 0.0 and "non-finite" in g.reason
    assert not g.command(2e-3, 2, 2)
    assert g.output(2) == 0.0 and "outside" in g.reason
    assert g.rejected == 2


def test_estop_wins():
    g = ValveGuard(1e-3, 1e-5, 5 * MS)
    g.command(5e-4, 0, 0)
    g.estop(True)
    assert g.output(1) == 1e-5 and g.reason == "e-stop"
    g.estop(False)
    assert g.output(2) == 5e-4
