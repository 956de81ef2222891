"""The valve side's sensor sample on its three topics (the SIL plant and the CAN driver)."""

from __future__ import annotations

from collections.abc import Sequence

from . import messages as m
from . import topics as T
from .node import Context

__all__ = ["SensorPublisher"]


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
