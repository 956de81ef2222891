"""The emulated rig: the SIL plant behind the rig's CAN database.

It applies ValveSetpoint frames (with the valve electronics' own watchdog: a setpoint older
than ``command_timeout_s`` centres the spool) and sends ValveActual, Pressures and Positions
frames every cycle, as the devices would on a SYNC: one after the other, ``jitter_us`` (a
random delay per cycle, real-time runs) after the sample. Across processes it serves its bus
itself (``can_interface: socketcand_server``), and with ``wait_for_driver_s`` its clock starts
with the driver's first setpoint frame. Fault injection for tests: :attr:`silence` names
frames to stop.
"""

from __future__ import annotations

import contextlib
import random
import time
from collections.abc import Mapping, Sequence
from typing import Any

import can

from hydro_model import MECHANISM_SPECS, NOMINAL_SPECS, ChainParams, NominalParams, ParamSpec
from hydro_plant_sim.params import PLANT_SPECS, PlantParams
from hydro_plant_sim.plant import HydraulicPlant, Measurement
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node
from hydro_runtime.safety import ValveGuard

from .bus import BUS_SPECS, open_bus
from .codec import FrameCodec
from .socketcand_server import SocketcandServerBus

__all__ = ["RigEmulatorNode", "main"]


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
        ParamSpec(
            "wait_for_driver_s",
            "float",
            "s",
            "before the first cycle, wait this long for the driver's first setpoint frame "
            "(0: start at once)",
            0.0,
            600.0,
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
        # the valve electronics' setpoint watchdog: arrival only
        self.guard = ValveGuard(
            pp.spool_limit_m, pp.safe_spool_m, round(pp.command_timeout_s * 1e9), False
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
        #: cycles by the setpoint frames that came since the last: none (the previous one
        #: held: the controller's command missed the cycle), one, several (one never applied)
        self.setpoint_arrivals = [0, 0, 0]
        self.ticks = 0
        self.frames_tx = 0

    def setup(self, ctx: Context) -> None:
        if self.bus is None:
            self.bus = open_bus(self.params)
        if isinstance(self.bus, SocketcandServerBus):
            host, port = self.bus.address
            ctx.log("info", f"serving the CAN bus (socketcand) on {host}:{port}")
        if self.params["wait_for_driver_s"] > 0:
            self._wait_for_setpoint(self.params["wait_for_driver_s"])

    def _wait_for_setpoint(self, timeout_s: float) -> None:
        assert self.bus is not None and self.ctx is not None
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            frame = self.bus.recv(timeout=0.05)
            if frame is not None and frame.arbitration_id == self._ids["ValveSetpoint"]:
                self._apply(frame, self.ctx.monotonic_ns())
                return
        raise TimeoutError(f"no ValveSetpoint frame from the driver within {timeout_s:g} s")

    def _apply(self, frame: can.Message, now_ns: int) -> bool:
        """Take a ValveSetpoint frame (others are ignored); True if it was one."""
        if frame.arbitration_id != self._ids["ValveSetpoint"]:
            return False
        dec = self.codec.decode(frame.arbitration_id, frame.data)
        if dec is not None:
            u = dec.values["Setpoint"] / 100.0 * self.guard.limit_m
            self.guard.command(u if dec.values["Enable"] else 0.0, 0, now_ns, 0)
        return True

    def _send(self, name: str, values: dict[str, Any], t_ns: int) -> None:
        assert self.bus is not None
        if name in self.silence:
            return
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
        setpoints = 0
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            setpoints += self._apply(frame, now)
        if self._started:
            # how this cycle's setpoint came: none new, one, several
            self.setpoint_arrivals[min(setpoints, 2)] += 1
            self.plant.step(self.guard.output(now, 0))
        self._started = True
        meas = self.plant.measure()
        t = self.ctx.now_ns()
        k = self.ticks % 256
        spool_pct = max(-100.0, min(100.0, 100.0 * meas.spool_m / self.guard.limit_m))
        status = 0 if self.guard.reason == "ok" else 1
        jitter = self.params["jitter_us"]
        if jitter > 0:
            time.sleep(self._rng.uniform(0.0, jitter) * 1e-6)
        with getattr(self.bus, "batch", contextlib.nullcontext)():
            self._send_cycle(t, k, spool_pct, status, meas)
        self.ticks += 1

    def _send_cycle(self, t: int, k: int, spool_pct: float, status: int, meas: Measurement) -> None:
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

    def shutdown(self) -> None:
        if self.bus is not None and self._own_bus:
            self.bus.shutdown()

    def summary(self) -> dict[str, Any]:
        return {
            "emulator_ticks": self.ticks,
            "emulator_frames_tx": self.frames_tx,
            "emulator_safe_cycles": self.guard.safe_cycles,
            "emulator_cycles_without_new_setpoint": self.setpoint_arrivals[0],
            "emulator_cycles_with_several_setpoints": self.setpoint_arrivals[2],
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``rig_emulator`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(RigEmulatorNode, argv)
