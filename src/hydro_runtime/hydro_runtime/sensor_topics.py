"""The valve side's sensor sample on its three topics: published by the SIL plant and the CAN
driver, gathered again by stamp by the nodes that act on it (servo, experiment)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from . import messages as m
from . import topics as T
from .node import Context

__all__ = ["SampleAssembler", "SensorPublisher"]


class SensorPublisher:
    """Publishes one sensor sample: both pressures and the joint states, one stamp."""

    def __init__(self, ctx: Context) -> None:
        self._cap = ctx.publisher(T.CAP_PRESSURE)
        self._rod = ctx.publisher(T.ROD_PRESSURE)
        self._js = ctx.publisher(T.JOINT_STATES)

    def publish(self, t_ns: int, cap_pa: float, rod_pa: float, positions: Sequence[float]) -> None:
        """``positions`` in :data:`~hydro_runtime.topics.JOINT_NAMES` order (SI units).

        The joint states go last: a servo that waits for all three parts computes then.
        """
        self._cap.publish(m.fluid_pressure(t_ns, "cap", cap_pa))
        self._rod.publish(m.fluid_pressure(t_ns, "rod", rod_pa))
        self._js.publish(m.joint_state(t_ns, T.JOINT_NAMES, positions))


class SampleAssembler:
    """Gathers one sample's three parts (p+ [Pa], p- [Pa], piston s [m]) by their stamp.

    :meth:`add` returns the parts once all three of a stamp are in; older incomplete stamps
    are then dropped and counted (``skipped_incomplete``). Stamps not newer than
    ``done_stamp`` (the consumer sets it for the samples it has dealt with) are ignored.
    """

    def __init__(self) -> None:
        self._pending: dict[int, list[float]] = {}  # stamp -> [p+, p-, s]
        self.done_stamp = -1
        self.skipped_incomplete = 0

    def add(self, stamp: int, index: int, value: float) -> list[float] | None:
        """Part ``index`` (0: p+, 1: p-, 2: s) of sample ``stamp``; the whole sample once
        complete, else None."""
        if stamp <= self.done_stamp:
            return None  # older than what was already dealt with
        parts = self._pending.setdefault(stamp, [math.nan, math.nan, math.nan])
        parts[index] = value
        if any(math.isnan(x) for x in parts):
            return None
        older = [k for k in self._pending if k <= stamp]
        self.skipped_incomplete += len(older) - 1
        for old in older:
            del self._pending[old]
        return parts
