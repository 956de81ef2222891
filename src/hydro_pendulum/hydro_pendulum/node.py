"""The balancer node: joint states in, desired driving force ``F^d`` out (same stamp)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

from hydro_model import (
    MECHANISM_SPECS,
    NOMINAL_SPECS,
    ChainParams,
    NominalParams,
    ParamSpec,
    driving_force,
)
from hydro_model.nominal import TR_SPEC
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node

from .balancer import BALANCER_LAWS, Balancer, BalancerSettings

__all__ = ["BALANCER_SPECS", "BalancerNode", "main"]

BALANCER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("law", "str", "", "balancer law", choices=BALANCER_LAWS),
    ParamSpec("k_theta_n_deg", "float", "N/deg", "paper law gain K_theta", -1e5, 1e5, tunable=True),
    ParamSpec(
        "k_theta_dot_n_s_deg",
        "float",
        "N*s/deg",
        "paper_pd damping gain",
        -1e5,
        1e5,
        tunable=True,
    ),
    ParamSpec(
        "lqr_q",
        "float_list",
        "",
        "LQR state weights (phi, theta [rad], phi_dot, theta_dot [rad/s], F [N])",
        0.0,
        1e12,
        tunable=True,
    ),
    ParamSpec("lqr_r", "float", "1/N^2", "LQR force weight", 1e-12, 1e12, tunable=True),
    ParamSpec("force_limit_n", "float", "N", "|F^d| limit", 0.0, 1e5, tunable=True),
    ParamSpec("angle_limit_deg", "float", "deg", "give up beyond this |theta|", 1.0, 90.0),
    ParamSpec("velocity_cutoff_hz", "float", "Hz", "rate-estimate low-pass cutoff", 0.1, 1e3),
    ParamSpec(
        "output_cutoff_hz", "float", "Hz", "F^d low-pass cutoff (0: none)", 0.0, 1e3, default=0.0
    ),
    TR_SPEC,
    ParamSpec(
        "reference_delay_samples",
        "int",
        "samples",
        "publish F^d this many samples late (experiments: the loop's delay margin)",
        0,
        100,
        default=0,
    ),
)


class BalancerNode(Node):
    """Computes ``F^d`` on every joint-state sample."""

    NAME = "balancer"
    TICK_DIVIDER = 4  # event-driven: the tick is a watchdog, 250 Hz is plenty
    SPECS = (*COMMON_SPECS, *NOMINAL_SPECS, *MECHANISM_SPECS, *BALANCER_SPECS)

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        p = self.params
        if len(p["lqr_q"]) != 5:
            raise ValueError("balancer: parameter 'lqr_q' needs 5 weights")
        self.balancer = Balancer(
            self._settings(p), ChainParams.from_values(p), NominalParams.from_values(p)
        )
        self.nominal = NominalParams.from_values(p)
        self._cap = float("nan")
        self._rod = float("nan")
        self._reported = False
        self.dropped = 0
        self.published = 0  # F^d messages
        self._delay: deque[tuple[int, float]] = deque()

    def apply_tuning(self, params: Mapping[str, Any]) -> str:
        """New gains, LQR weights, force limit or Tr: the law's gain designed again; the
        rate estimates and the output filter keep their state (no jump but the gain's)."""
        if len(params["lqr_q"]) != 5:
            return "balancer: parameter 'lqr_q' needs 5 weights"
        self.balancer.retune(self._settings(params))
        return ""

    def _settings(self, p: Mapping[str, Any]) -> BalancerSettings:
        return BalancerSettings(
            p["law"],
            p["k_theta_n_deg"],
            p["k_theta_dot_n_s_deg"],
            tuple(p["lqr_q"]),
            p["lqr_r"],
            p["force_limit_n"],
            p["angle_limit_deg"],
            p["velocity_cutoff_hz"],
            self.rate_hz,
            p["tr_s"],
            p["output_cutoff_hz"],
        )

    def setup(self, ctx: Context) -> None:
        self._pub = ctx.publisher(T.FORCE_REF)
        self._diag = ctx.publisher(T.DIAGNOSTICS)
        ctx.subscribe(T.CAP_PRESSURE, self._on_cap, wake=False)
        ctx.subscribe(T.ROD_PRESSURE, self._on_rod, wake=False)
        ctx.subscribe(T.JOINT_STATES, self._on_js)

    def _on_cap(self, msg: Any) -> None:
        self._cap = float(msg.fluid_pressure)

    def _on_rod(self, msg: Any) -> None:
        self._rod = float(msg.fluid_pressure)

    def _on_js(self, msg: Any) -> None:
        pos = msg.position
        phi, theta = (float(pos[1]), float(pos[2])) if len(pos) >= 3 else (math.nan, math.nan)
        force = driving_force(self.nominal, self._cap, self._rod)
        if not (math.isfinite(phi) and math.isfinite(theta)):
            self.dropped += 1  # no estimate from a broken sample; the servo holds its inputs
            return
        f = self.balancer.update(phi, theta, force if math.isfinite(force) else 0.0)
        self._delay.append((m.stamp_ns(msg), f))
        if len(self._delay) > self.params["reference_delay_samples"]:
            self._pub.publish(m.wrench_x(*self._delay.popleft()))
            self.published += 1

    def tick(self) -> None:
        assert self.ctx is not None
        if self.balancer.gave_up and not self._reported:
            self._reported = True
            self._diag.publish(
                m.diagnostic_array(
                    self.ctx.now_ns(),
                    [
                        (
                            m.ERROR,
                            "balancer",
                            "pendulum past the angle limit: gave up, F^d = 0",
                            {"angle_limit_deg": str(self.params["angle_limit_deg"])},
                        )
                    ],
                )
            )

    def summary(self) -> dict[str, Any]:
        return {
            "balancer_gave_up": self.balancer.gave_up,
            "balancer_dropped": self.dropped,
            "balancer_published": self.published,
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_pendulum balancer`` / ``balancer`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(BalancerNode, argv)
