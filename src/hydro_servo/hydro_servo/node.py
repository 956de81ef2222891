"""The force-servo node: pressures, piston position and ``F^d`` in, spool command out.

It computes as soon as it holds a complete, consistent sample set (both pressures, the
joint states and a force reference, all stamped with the same measurement time), so the
command for sample ``k`` leaves with the stamp of sample ``k``. Its tick is a watchdog: when
no complete set arrived within ``input_timeout_s`` it stops commanding (the valve side then
goes safe) and says so on ``/diagnostics``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from hydro_model import NOMINAL_SPECS, NominalParams, ParamSpec
from hydro_model.nominal import SPOOL_LIMIT_SPEC, TR_SPEC
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node

from .servo import SERVO_KINDS, ForceServo, ServoSettings

__all__ = ["SERVO_SPECS", "ServoNode", "main"]

SERVO_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("servo", "str", "", "which force servo runs", choices=SERVO_KINDS),
    ParamSpec("kp_1_s", "float", "1/s", "feedback gain Kp on C_f (same for both servos)", 0.1, 1e4),
    TR_SPEC,
    ParamSpec("td_s", "float", "s", "conventional: pseudo-derivative time constant Td", 1e-4, 10.0),
    ParamSpec("prewarp_hz", "float", "Hz", "Tustin prewarping frequency", 0.1, 1e4),
    ParamSpec("gf_guard_pa", "float", "Pa", "smallest pressure drop used in g_f", 1.0, 1e6),
    ParamSpec("input_timeout_s", "float", "s", "inputs older than this are stale", 1e-4, 10.0),
    ParamSpec(
        "enable_after_s",
        "float",
        "s",
        "command the safe spool until this time",
        0.0,
        1e6,
        default=0.0,
    ),
    SPOOL_LIMIT_SPEC,
)


class ServoNode(Node):
    """Runs :class:`~hydro_servo.servo.ForceServo` on the rig's topics."""

    NAME = "force_servo"
    SPECS = (*COMMON_SPECS, *NOMINAL_SPECS, *SERVO_SPECS)

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        p = self.params
        self.nominal = NominalParams.from_values(p)
        self.servo = ForceServo(
            self.nominal,
            ServoSettings(
                p["servo"],
                p["kp_1_s"],
                p["tr_s"],
                p["td_s"],
                self.rate_hz,
                p["spool_limit_m"],
                p["gf_guard_pa"],
                p["prewarp_hz"],
            ),
        )
        self.timeout_ns = round(p["input_timeout_s"] * 1e9)
        self.enable_ns = round(p["enable_after_s"] * 1e9)
        self._cap: tuple[int, float] | None = None
        self._rod: tuple[int, float] | None = None
        self._piston: tuple[int, float] | None = None
        self._ref: tuple[int, float] | None = None
        self._done_stamp = -1
        self._last_cmd_mono = 0
        self._enabled = False  # filters initialised
        self.state = "waiting for inputs"
        self._last_state = ""
        self.commands = 0
        self.saturated = 0
        self.dropped = 0

    def setup(self, ctx: Context) -> None:
        self._pub = ctx.publisher(T.VALVE_COMMAND)
        self._diag = ctx.publisher(T.DIAGNOSTICS)
        ctx.subscribe(T.CAP_PRESSURE, self._on_cap)
        ctx.subscribe(T.ROD_PRESSURE, self._on_rod)
        ctx.subscribe(T.JOINT_STATES, self._on_js)
        ctx.subscribe(T.FORCE_REF, self._on_ref)
        self._last_cmd_mono = ctx.monotonic_ns()

    # --- inputs: keep the latest finite value of each, then try to compute ------------
    def _take(self, value: float, stamp: int) -> tuple[int, float] | None:
        if not math.isfinite(value):
            self.dropped += 1
            return None
        return stamp, value

    def _on_cap(self, msg: Any) -> None:
        self._cap = self._take(float(msg.fluid_pressure), m.stamp_ns(msg)) or self._cap
        self._try()

    def _on_rod(self, msg: Any) -> None:
        self._rod = self._take(float(msg.fluid_pressure), m.stamp_ns(msg)) or self._rod
        self._try()

    def _on_js(self, msg: Any) -> None:
        s = float(msg.position[0]) if len(msg.position) else float("nan")
        self._piston = self._take(s, m.stamp_ns(msg)) or self._piston
        self._try()

    def _on_ref(self, msg: Any) -> None:
        self._ref = self._take(float(msg.wrench.force.x), m.stamp_ns(msg)) or self._ref
        self._try()

    def _try(self) -> None:
        if self._cap is None or self._rod is None or self._piston is None or self._ref is None:
            return
        stamp = self._cap[0]
        if not (stamp == self._rod[0] == self._piston[0] == self._ref[0]) or (
            stamp <= self._done_stamp
        ):
            return
        self._done_stamp = stamp
        assert self.ctx is not None
        now = self.ctx.now_ns()
        s_m, f_ref = self._piston[1], self._ref[1]
        if not self._enabled:
            # the filters run from the first sample on, so a reference step that coincides
            # with the start of control reaches the feedforward as a step
            self.servo.reset(f_ref, s_m)
            self._enabled = True
        out = self.servo.update(f_ref, s_m, self._cap[1], self._rod[1])
        if now < self.enable_ns:
            u = 0.0
            self.state = f"disabled until t = {self.enable_ns / 1e9:g} s"
        else:
            u = out.u_m
            self.saturated += out.saturated
            self.state = "ok"
        self._pub.publish(m.joint_state(stamp, ("valve_spool",), (u,)))
        self.commands += 1
        self._last_cmd_mono = self.ctx.monotonic_ns()

    def tick(self) -> None:
        assert self.ctx is not None
        if self.ctx.monotonic_ns() - self._last_cmd_mono > self.timeout_ns:
            self.state = "inputs stale: not commanding"
        if self.state != self._last_state:
            self._last_state = self.state
            level = m.OK if self.state == "ok" or self.state.startswith("disabled") else m.WARN
            self._diag.publish(
                m.diagnostic_array(
                    self.ctx.now_ns(),
                    [
                        (
                            level,
                            "force_servo",
                            self.state,
                            {
                                "servo": self.params["servo"],
                                "dropped_non_finite": str(self.dropped),
                            },
                        )
                    ],
                )
            )

    def summary(self) -> dict[str, Any]:
        return {
            "servo_commands": self.commands,
            "servo_saturated": self.saturated,
            "servo_dropped_non_finite": self.dropped,
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_servo force_servo`` / ``force_servo`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(ServoNode, argv)
