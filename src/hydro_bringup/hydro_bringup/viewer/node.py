"""The viewer as a node: joins a running graph (hydro's DDS transport or rclpy) as one more
process and serves every topic to Foxglove (:class:`.core.FoxgloveView`).

It cannot disturb the control loop by design: its own process at niceness
``nice_increment`` and normal scheduling, raw (undecoded) best-effort subscriptions read in
batches every ``TICK_DIVIDER`` ticks with a deep queue, so no publisher ever waits on it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from hydro_model import NOMINAL_SPECS, NominalParams, ParamSpec
from hydro_runtime.cdr import stamp_of
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node
from hydro_runtime.topics import CONTROL_TOPICS, TOPICS

from .core import FoxgloveView

__all__ = ["VIEWER_SPECS", "ViewerNode", "main"]

VIEWER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("host", "str", "", "address the Foxglove WebSocket server listens on",
              default="127.0.0.1"),
    ParamSpec("port", "int", "", "its TCP port (0: any free one)", 0, 65535, default=8765),
    ParamSpec("max_rate_hz", "float", "Hz", "per-topic decimation (0: every message)", 0.0,
              1e5, default=0.0),
    ParamSpec("derived", "bool", "", "serve F, C_f and the force error too", default=True),
    ParamSpec("nice_increment", "int", "", "niceness added to the process (lower priority)",
              0, 19, default=10),
)  # fmt: skip


class ViewerNode(Node):
    """Forwards every topic's CDR bytes to the Foxglove server; serves derived signals."""

    NAME = "viewer"
    OBSERVER = True
    TICK_DIVIDER = 10  # reads its queues every 10 ms: batches, never in the control path
    SPECS = (*COMMON_SPECS, *NOMINAL_SPECS, *VIEWER_SPECS)

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        self.view: FoxgloveView | None = None
        #: the oldest a control message was when it reached the viewer [ns] (its stamp is
        #: the sample's): past its readers' queue (2 s at 1 kHz) messages were lost
        self.input_age_max_ns = 0

    def setup(self, ctx: Context) -> None:
        p = self.params
        if p["nice_increment"]:
            os.nice(int(p["nice_increment"]))
        raw = getattr(ctx, "subscribe_raw", None)
        if raw is None:
            raise RuntimeError("viewer: needs a transport with raw subscriptions (DDS, rclpy)")
        nominal = NominalParams.from_values(p) if p["derived"] else None
        self.view = FoxgloveView(
            TOPICS, nominal, str(p["host"]), int(p["port"]), float(p["max_rate_hz"])
        )
        ctx.log("info", f"Foxglove WebSocket at ws://{p['host']}:{self.view.port}")
        print(f"viewer: serving ws://{p['host']}:{self.view.port}", flush=True)
        for topic in TOPICS:
            raw(topic, self._forward(topic.name), wake=False, depth=2000, best_effort=True)

    def _forward(self, name: str) -> Callable[[bytes, int], None]:
        view = self.view
        assert view is not None
        aged = name in {t.name for t in CONTROL_TOPICS}

        def on_raw(data: bytes, t_ns: int) -> None:
            if aged:
                age = t_ns - stamp_of(data)
                if age > self.input_age_max_ns:
                    self.input_age_max_ns = age
            view.log(name, bytes(data), t_ns)

        return on_raw

    def tick(self) -> None:
        """Nothing per tick: the transport drains the queues into the callbacks."""

    def shutdown(self) -> None:
        if self.view is not None:
            self.view.stop()

    def summary(self) -> dict[str, Any]:
        return {
            "viewer_logged": dict(self.view.logged) if self.view else {},
            "viewer_input_age_max_us": self.input_age_max_ns / 1e3,
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_bringup viewer`` / ``viewer`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(ViewerNode, argv)
