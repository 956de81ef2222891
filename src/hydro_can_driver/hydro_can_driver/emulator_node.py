"""The emulated rig: the SIL plant behind the rig's CAN database.

It applies ValveSetpoint frames (with the valve electronics' own watchdog: a setpoint older
than ``command_timeout_s`` centres the spool) and sends ValveActual, Pressures and Positions
frames every cycle, as the devices would; ``jitter_us`` delays each frame by a random
amount in real-time runs. Fault injection for tests: :attr:`silence` names frames to stop.
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Mapping, Sequence
from typing import Any

import can

from hydro_model import MECHANISM_SPECS, NOMINAL_SPECS, ChainParams, NominalParams, ParamSpec
from hydro_plant_sim.params import PLANT_SPECS, PlantParams
from hydro_plant_sim.plant import HydraulicPlant
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node
from hydro_runtime.safety import ValveGuard

from .bus import BUS_SPECS, open_bus
from .codec import FrameCodec

__all__ = ["RigEmulatorNode", "main"]

logging.getLogger("can.interfaces.socketcand").setLevel(logging.ERROR)


class RigEmulatorNode(Node):
    """Valve, pressure sensors and encoders as CAN devices, on the SIL plant."""

    NAME = "rig_emulator"
    PARAM_SECTIONS = ("plant_sim",)
    SPECS = (
        *COMMON_SPECS,
        *NOMINAL_SPECS,
        *MECHANISM_SPECS,
        *PLANT_SPECS,
        *BUS_SPECS,
        ParamSpec("dbc_path", "str", "", "CAN database (default: config/rig.dbc)", default=""),
        ParamSpec(
            "jitter_us",
            "float",
            "us",
            "random delay of each frame (real time only)",
            0.0,
            1000.0,
            default=0.0,
        ),
    )

    def __init__(self, params: Mapping[str, Any], bus: can.BusABC | None = None) -> None:
        super().__init__(params)
        p = self.params
        self.nominal = NominalParams.from_values(p)
        pp = PlantParams.from_values(p)
        self.plant = HydraulicPlant(
            pp,
            self.nominal,
            ChainParams.from_values(p),
            tick_s=1.0 / self.rate_hz,
            locked=pp.lock_piston,
        )
        self.plant.reset(joint_rad=pp.initial_joint_rad, pendulum_rad=pp.initial_pendulum_rad)
        self.guard = ValveGuard(
            pp.spool_limit_m, pp.safe_spool_m, round(pp.command_timeout_s * 1e9)
        )
        self.codec = FrameCodec(p["dbc_path"] or None)
        self.bus = bus
        self._own_bus = bus is None
        self._ids = {
            n: self.codec.frame_id(n)
            for n in ("ValveSetpoint", "ValveActual", "Pressures", "Positions")
        }
        self.silence: set[str] = set()
        self._rng = random.Random(pp.seed)
        self._started = False
        self.ticks = 0
        self.frames_tx = 0

    def setup(self, ctx: Context) -> None:
        if self.bus is None:
            self.bus = open_bus(self.params)

    def _send(self, name: str, values: dict[str, Any], t_ns: int) -> None:
        assert self.bus is not None
        if name in self.silence:
            return
        jitter = self.params["jitter_us"]
        if jitter > 0:
            time.sleep(self._rng.uniform(0.0, jitter) * 1e-6)
        self.bus.send(
            can.Message(
                arbitration_id=self._ids[name],
                timestamp=t_ns / 1e9,
                data=self.codec.encode(name, values),
                is_extended_id=False,
            )
        )
        self.frames_tx += 1

    def tick(self) -> None:
        assert self.ctx is not None and self.bus is not None
        now = self.ctx.monotonic_ns()
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            if frame.arbitration_id != self._ids["ValveSetpoint"]:
                continue
            dec = self.codec.decode(frame.arbitration_id, frame.data)
            if dec is not None:
                u = dec.values["Setpoint"] / 100.0 * self.guard.limit_m
                self.guard.command(u if dec.values["Enable"] else 0.0, 0, now)
        if self._started:
            self.plant.step(self.guard.output(now))
        self._started = True
        meas = self.plant.measure()
        t = self.ctx.now_ns()
        k = self.ticks % 256
        spool_pct = max(-100.0, min(100.0, 100.0 * meas.spool_m / self.guard.limit_m))
        status = 0 if self.guard.reason == "ok" else 1
        self._send(
            "ValveActual",
            {"SpoolActual": spool_pct, "Status": status, "ErrorCode": 0, "Counter": k},
            t,
        )
        self._send(
            "Pressures",
            {
                "CapPressure": min(max(meas.cap_pressure_pa, 0.0), 1e7),
                "RodPressure": min(max(meas.rod_pressure_pa, 0.0), 1e7),
                "Status": 0,
                "Counter": k,
            },
            t,
        )
        self._send(
            "Positions",
            {
                "Piston": meas.piston_m,
                "Joint": meas.joint_rad,
                "Pendulum": max(-12.5, min(12.5, meas.pendulum_rad)),
                "Counter": k,
            },
            t,
        )
        self.ticks += 1

    def shutdown(self) -> None:
        if self.bus is not None and self._own_bus:
            self.bus.shutdown()

    def summary(self) -> dict[str, Any]:
        return {
            "emulator_ticks": self.ticks,
            "emulator_frames_tx": self.frames_tx,
            "emulator_safe_cycles": self.guard.safe_cycles,
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``rig_emulator`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(RigEmulatorNode, argv)
