"""The valve side owns the safe state: fresh, finite, in-range commands only (DESIGN.md)."""

from __future__ import annotations

import math

from hydro_model.paramspec import ParamSpec

__all__ = ["SAFETY_SPECS", "ValveGuard"]

#: Parameters of whichever node drives the valve (SIL plant or CAN driver).
SAFETY_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "safe_spool_m", "float", "m", "spool position commanded in the safe state", -1e-1, 1e-1
    ),
    ParamSpec(
        "command_timeout_s", "float", "s", "a valve command older than this is stale", 1e-4, 10.0
    ),
)


class ValveGuard:
    """Decides, every cycle, which spool position the valve may be driven to.

    The last command is applied only while it is fresh (received within ``timeout_ns`` on
    the monotonic clock), finite and within ``+-limit_m``; otherwise, and under e-stop, the
    output is ``safe_m`` and :attr:`reason` says why.
    """

    def __init__(self, limit_m: float, safe_m: float, timeout_ns: int) -> None:
        self.limit_m = limit_m
        self.safe_m = safe_m
        self.timeout_ns = timeout_ns
        self._u: float | None = None
        self._rx_ns = 0
        self._estop = False
        self.reason = "no command yet"
        self.rejected = 0
        self.safe_cycles = 0
        self.last_stamp_ns = 0

    def command(self, u_m: float, stamp_ns: int, now_ns: int) -> bool:
        """Take a new command; returns False (and goes safe) when it is invalid."""
        if not math.isfinite(u_m) or abs(u_m) > self.limit_m * (1 + 1e-9):
            self.rejected += 1
            self._u = None
            self.reason = (
                "rejected non-finite command"
                if not math.isfinite(u_m)
                else f"rejected command {u_m:.3g} m outside +-{self.limit_m:g} m"
            )
            return False
        self._u = u_m
        self._rx_ns = now_ns
        self.last_stamp_ns = stamp_ns
        return True

    def estop(self, active: bool) -> None:
        """Latch or release the emergency stop."""
        self._estop = active

    def output(self, now_ns: int) -> float:
        """The spool position to apply now [m]."""
        if self._estop:
            self.reason = "e-stop"
        elif self._u is None:
            if self.reason == "ok":
                self.reason = "no command"
        elif now_ns - self._rx_ns > self.timeout_ns:
            self.reason = f"stale command ({(now_ns - self._rx_ns) / 1e6:.1f} ms old)"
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
