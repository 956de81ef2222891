"""A force-reference node for the step experiment: ``F^d`` jumps at ``step_time_s``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from hydro_model import ParamSpec
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node

__all__ = ["ForceStepNode", "main"]


class ForceStepNode(Node):
    """Publishes ``F^d`` for every joint-state sample, stamped with that sample's time."""

    NAME = "force_step"
    TICK_DIVIDER = 4  # event-driven: the tick is a watchdog, 250 Hz is plenty
    SPECS = (
        *COMMON_SPECS,
        ParamSpec("force_initial_n", "float", "N", "F^d before the step", -1e5, 1e5, default=0.0),
        ParamSpec("force_step_n", "float", "N", "F^d after the step", -1e5, 1e5, default=500.0),
        ParamSpec("step_time_s", "float", "s", "time of the step", 0.0, 1e6, default=0.1),
    )

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        self.step_ns = round(self.params["step_time_s"] * 1e9)

    def setup(self, ctx: Context) -> None:
        self._pub = ctx.publisher(T.FORCE_REF)
        ctx.subscribe(T.JOINT_STATES, self._on_js)

    def _on_js(self, msg: Any) -> None:
        t = m.stamp_ns(msg)
        f = self.params["force_step_n"] if t >= self.step_ns else self.params["force_initial_n"]
        self._pub.publish(m.wrench_x(t, f))

    def tick(self) -> None:
        """Event-driven: nothing periodic."""


def main(argv: Sequence[str] | None = None) -> int:
    """``force_step`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(ForceStepNode, argv)
