"""The valve side owns the safe state: fresh, finite, in-range commands only.

Whichever node drives the valve (the SIL plant or the CAN driver) runs a :class:`ValveGuard`
every cycle. A command is applied only while the measurement it was computed from (its
stamp) is at most ``command_timeout_s`` old on the node's own clock and it arrived within
that time; a late, backlogged, non-finite or out-of-range command is dropped and counted by
reason. The e-stop (``/rig/estop`` true) and faults (a valve fault, a reopened bus) latch
the safe state; only a deliberate reset (``/rig/estop_reset`` while the newest e-stop is
false) releases it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

from hydro_model.paramspec import ParamSpec

__all__ = ["SAFETY_SPECS", "ValveGuard"]

#: Parameters of whichever node drives the valve (SIL plant or CAN driver).
SAFETY_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "safe_spool_m", "float", "m", "spool position commanded in the safe state", -1e-1, 1e-1
    ),
    ParamSpec(
        "command_timeout_s",
        "float",
        "s",
        "a valve command computed from a measurement older than this (or received longer "
        "ago) is stale",
        1e-4,
        10.0,
    ),
)


class ValveGuard:
    """Decides, every cycle, which spool position the valve may be driven to.

    Two clocks: ``mono_ns`` (monotonic: when a command arrived) and ``stamp_now_ns`` (the
    clock the measurement stamps come from: the node's ROS time). :attr:`reason` says why
    the output is safe, ``"ok"`` when it is not; :attr:`dropped` counts rejected commands by
    reason. ``check_stamps=False``: arrival only (a valve's own setpoint watchdog, whose
    frames carry no measurement stamp). ``on_latch(why)``: the latch was set (``why``) or
    released (``""``), for a store that keeps it across restarts.
    """

    def __init__(
        self,
        limit_m: float,
        safe_m: float,
        timeout_ns: int,
        check_stamps: bool = True,
        on_latch: Callable[[str], None] | None = None,
    ) -> None:
        self.on_latch = on_latch
        self.limit_m = limit_m
        self.check_stamps = check_stamps
        self.safe_m = safe_m
        self.timeout_ns = timeout_ns
        self._u: float | None = None
        self._rx_ns = 0
        self._stamp_ns = 0
        self._estop_active = False
        self._latched = ""  # e-stop or fault, until reset()
        self.reason = "no command yet"
        self.dropped: Counter[str] = Counter()
        self.safe_cycles = 0
        self.resets = 0
        self.last_stamp_ns = -(2**62)
        #: the last command dropped for a reason other than its age (for diagnostics)
        self.last_rejected = ""

    @property
    def rejected(self) -> int:
        """Commands dropped, all reasons."""
        return sum(self.dropped.values())

    def command(self, u_m: float, stamp_ns: int, mono_ns: int, stamp_now_ns: int) -> bool:
        """Take a new command; returns False (and drops it, counted) when it may not be
        applied: non-finite, out of range, computed from a stale measurement, or not newer
        than the last one (a backlog or a reordered command)."""
        why = ""
        if not math.isfinite(u_m):
            why = "non-finite"
        elif abs(u_m) > self.limit_m * (1 + 1e-9):
            why = "out of range"
        elif self.check_stamps and stamp_now_ns - stamp_ns > self.timeout_ns:
            why = "stale stamp"
        elif self.check_stamps and stamp_ns - stamp_now_ns > self.timeout_ns:
            why = "future stamp"  # from no sample of this valve side: it would block the rest
        elif self.check_stamps and stamp_ns <= self.last_stamp_ns:
            why = "not newer"
        if why:
            self.dropped[why] += 1
            if why in ("non-finite", "out of range"):
                self._u = None  # a broken controller: go safe now
                self.reason = (
                    "rejected non-finite command"
                    if why == "non-finite"
                    else f"rejected command {u_m:.3g} m outside +-{self.limit_m:g} m"
                )
            elif why == "future stamp":
                ahead = (stamp_ns - stamp_now_ns) / 1e9
                self.last_rejected = f"rejected a command stamped {ahead:.3g} s in the future"
            return False
        self._u = u_m
        self._rx_ns = mono_ns
        self._stamp_ns = stamp_ns
        self.last_stamp_ns = stamp_ns
        return True

    def stop(self, why: str) -> None:
        """The controller says it cannot command (an explicit stop: a command without a
        position): safe now, until its next valid command."""
        self.dropped["controller stop"] += 1
        self._u = None
        self.reason = f"controller stopped: {why}"

    def estop(self, active: bool) -> None:
        """The newest ``/rig/estop``: true latches the safe state; false alone releases
        nothing (a reset does)."""
        self._estop_active = active
        if active:
            self._latch("e-stop latched")

    def fault(self, why: str) -> None:
        """Latch the safe state for a fault (valve fault, bus reopened ...) until reset."""
        self._latch(why)

    def _latch(self, why: str) -> None:
        if not self._latched:
            self._latched = why
            if self.on_latch is not None:
                self.on_latch(why)
        self._u = None

    def reset(self) -> str:
        """``/rig/estop_reset``: release the latch if the newest e-stop is false. Returns
        ``""`` when released (or nothing was latched), else why not."""
        if self._estop_active:
            return "e-stop still active: reset refused"
        if not self._latched:
            return ""  # nothing latched: commands flow on undisturbed
        self.resets += 1
        self._latched = ""
        if self.on_latch is not None:
            self.on_latch("")
        self._u = None  # a fresh command is needed after a reset
        self.reason = "no command since the reset"
        self.last_stamp_ns = -(2**62)
        return ""

    @property
    def estop_held(self) -> bool:
        """The newest ``/rig/estop`` is true (a reset is refused)."""
        return self._estop_active

    @property
    def latched(self) -> str:
        """The latched e-stop or fault (``""`` when none)."""
        return self._latched

    @property
    def held_m(self) -> float:
        """The spool position [m] :meth:`output` gives while nothing changes and the
        command stays fresh (no side effects: for work done ahead of the cycle)."""
        return self.safe_m if self._latched or self._u is None else self._u

    def output(self, mono_ns: int, stamp_now_ns: int) -> float:
        """The spool position to apply now [m]."""
        if self._latched:
            self.reason = self._latched
        elif self._u is None:
            if self.reason == "ok":
                self.reason = "no command"
        elif mono_ns - self._rx_ns > self.timeout_ns:
            self.reason = f"stale command (received {(mono_ns - self._rx_ns) / 1e6:.1f} ms ago)"
            self._u = None
        elif self.check_stamps and stamp_now_ns - self._stamp_ns > self.timeout_ns:
            age = (stamp_now_ns - self._stamp_ns) / 1e6
            self.reason = f"stale command (from a measurement {age:.1f} ms old)"
            self._u = None
        else:
            self.reason = "ok"
            return self._u
        self.safe_cycles += 1
        return self.safe_m

    @property
    def safe(self) -> bool:
        """True while the output is the safe position."""
        return self.reason != "ok"
