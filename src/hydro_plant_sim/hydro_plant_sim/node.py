"""The SIL plant node: publishes what the rig's sensors would, applies valve commands.

Each tick it first integrates the interval just ended with the spool position the
:class:`~hydro_runtime.safety.ValveGuard` allows, then publishes sample ``k``. The
integration is done ahead, as soon as a command for the interval is taken, and adopted by
the tick when the guard then allows that same command (else redone): the tick itself only
publishes, and the sample leaves at its stamp, as a real sensor's would. This is the
node the CAN driver replaces on the rig: same topics in and out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from hydro_model import MECHANISM_SPECS, NOMINAL_SPECS, ChainParams, NominalParams
from hydro_runtime import messages as m
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.oscillation import OSCILLATION_SPECS, watches
from hydro_runtime.valve_side import DEADMAN_SPEC, LATCH_SPEC, ValveSide

from .params import PLANT_SPECS, PlantParams
from .plant import Ahead, HydraulicPlant, Measurement

__all__ = ["PlantNode", "main"]


class PlantNode(ValveSide):
    """Valve, hoses, cylinder and pendulum in simulation, behind the rig's topics: the
    valve side's SIL back end."""

    NAME = "plant_sim"
    SPECS = (
        *COMMON_SPECS,
        *NOMINAL_SPECS,
        *MECHANISM_SPECS,
        *PLANT_SPECS,
        LATCH_SPEC,
        DEADMAN_SPEC,
        *OSCILLATION_SPECS,
    )

    def __init__(self, params: Mapping[str, Any]) -> None:
        pp = PlantParams.from_values(params)
        super().__init__(params, pp.spool_limit_m)
        self.nominal = NominalParams.from_values(self.params)
        self.plant_params = pp
        self.plant = HydraulicPlant(
            pp,
            self.nominal,
            ChainParams.from_values(self.params),
            tick_s=1.0 / self.rate_hz,
            locked=pp.lock_piston,
        )
        self.plant.reset(joint_rad=pp.initial_joint_rad, pendulum_rad=pp.initial_pendulum_rad)
        self._started = False
        self._last_reason = ""
        self._diag_every = max(1, round(self.rate_hz))
        self.late_ticks = 0
        self.ticks = 0
        self._cmd_this_tick = False
        self._ahead: Ahead | None = None  # the coming tick, integrated when its command came
        #: the driving force and the pendulum, reported live when they oscillate (0 s: off)
        self._watch = watches(self.params, self.rate_hz) if self.params["oscillation_s"] else ()
        self._areas = (self.nominal.cap_area_m2, self.nominal.rod_area_m2)

    def on_command(self, taken: bool) -> None:
        self._cmd_this_tick = True
        if taken and self._started:
            self._ahead = self.plant.step_ahead(self.guard.held_m)

    def tick(self) -> None:
        assert self.ctx is not None
        now = self.ctx.monotonic_ns()
        self.watch_operator(now)
        if self._started:
            if not self._cmd_this_tick:
                self.late_ticks += 1
            self.plant.step(self.guard.output(now, self.ctx.now_ns()), self._ahead)
        self._ahead = None
        self._started = True
        self._cmd_this_tick = False
        self.ticks += 1
        self.publish_measurement(self.plant.measure(), self.ctx.now_ns())
        if self.guard.reason != self._last_reason or self.ticks % self._diag_every == 0:
            self._last_reason = self.guard.reason
            self._publish_diag()

    def publish_measurement(self, meas: Measurement, t_ns: int) -> None:
        """Publish one sensor sample stamped ``t_ns``; a sustained oscillation of the
        driving force or the pendulum is logged as it begins and ends."""
        cap, rod = meas.cap_pressure_pa, meas.rod_pressure_pa
        self.publish_sample(t_ns, cap, rod, (meas.piston_m, meas.joint_rad, meas.pendulum_rad,
                                             meas.spool_m))  # fmt: skip
        if self._watch and self.ctx is not None:
            force = self._areas[0] * cap - self._areas[1] * rod
            for watch, x in zip(self._watch, (force, meas.pendulum_rad), strict=True):
                said = watch.add(t_ns, x)
                if said:
                    self.ctx.log("warn", said)

    def _publish_diag(self) -> None:
        assert self.ctx is not None
        level = m.OK if self.guard.reason == "ok" else m.WARN
        self._pub_diag.publish(
            m.diagnostic_array(
                self.ctx.now_ns(),
                [
                    (
                        level,
                        "plant_sim: valve",
                        self.guard.reason,
                        {
                            "rejected_commands": str(self.guard.rejected),
                            **{f"dropped {k}": str(v) for k, v in self.guard.dropped.items()},
                            "safe_cycles": str(self.guard.safe_cycles),
                        },
                    )
                ],
            )
        )

    def summary(self) -> dict[str, Any]:
        return {
            **self.side_summary(),
            "late_fraction": self.late_ticks / max(1, self.ticks - 1),
            "plant_ticks": self.ticks,
            "late_ticks": self.late_ticks,
            "rejected_commands": self.guard.rejected,
            "dropped_commands": dict(self.guard.dropped),
            "safe_cycles": self.guard.safe_cycles,
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_plant_sim plant_sim`` / ``plant_sim`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(PlantNode, argv)
