"""The emulated rig: the SIL plant behind the rig's three CANopen devices.

The valve (CiA 408), the pressure transmitters and the position sensors (CiA 404) are
CANopen slaves on one bus (:mod:`.emulated`): boot-up, an SDO server on their EDS, NMT,
heartbeats, TPDOs on the event timer the driver configured, EMCY; the valve's state machine,
setpoint deadline, heartbeat consumer and fault reaction decide the spool setpoint the
plant gets. Each tick: the frames that came are handled, the plant integrates the interval
with the valve's spool setpoint, and the devices send what is due (``jitter_us``: a random
delay first, real-time runs). Across processes it serves its bus itself (``can_interface:
socketcand_server``); with ``wait_for_driver_s`` it starts ticking once the driver has
brought the devices up (NMT start), the devices sending heartbeats and the plant held
(no PDO yet), and the run's clock starts with the driver's first setpoint (its cycle runs:
its peers, the recorder among them, have matched). Fault injection for tests and the
campaign: :meth:`inject` starts one of :data:`DEVICE_FAULTS` (``fault_on_sigusr1``: on the
signal, from outside the process, real-time campaign), :meth:`clear` ends it.
"""

from __future__ import annotations

import contextlib
import gc
import math
import random
import signal
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import can
import canopen

from hydro_model import MECHANISM_SPECS, NOMINAL_SPECS, ChainParams, NominalParams, ParamSpec
from hydro_plant_sim.params import PLANT_SPECS, PlantParams
from hydro_plant_sim.plant import HydraulicPlant
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node

from .bus import BUS_SPECS, CAN_ERR_BUSOFF, error_frame, open_bus
from .cia import ENCODER_RAD, heartbeat_id, spool_counts, spool_m_of
from .devices import CANOPEN_SPECS, default_eds
from .emulated import EmulatedDevice, EmulatedValve
from .offsets import OFFSET_SPECS, Offsets
from .socketcand_server import SocketcandServerBus

__all__ = ["DEVICE_FAULTS", "RigEmulatorNode", "main"]

_I32 = 2**31 - 1
_I16 = 2**15 - 1
#: the EMCY code of an injected valve fault (device hardware)
INJECTED_EMCY = 0x5530
#: the device faults the emulated rig injects, by name: a device mute, its heartbeat alone
#: stopped (its communication stack hung), the pressure transmitters sending their last
#: values (frozen), the valve tripping with an EMCY, the bus going off (a SocketCAN error
#: frame a cycle)
DEVICE_FAULTS = (
    "valve silent",
    "pressure sensors silent",
    "position sensors silent",
    "valve heartbeat lost",
    "frozen pressure PDO",
    "valve EMCY",
    "bus-off",
)


class RigEmulatorNode(Node):
    """Valve, pressure transmitters and encoders as CANopen devices, on the SIL plant."""

    NAME = "rig_emulator"
    PARAM_SECTIONS = ("plant_sim",)
    SPECS = (
        *COMMON_SPECS,
        *NOMINAL_SPECS,
        *MECHANISM_SPECS,
        *PLANT_SPECS,
        *BUS_SPECS,
        *CANOPEN_SPECS,
        *OFFSET_SPECS,
        ParamSpec(
            "pump_on",
            "bool",
            "",
            "the hydraulic power unit runs (false: no supply pressure, the lines at tank "
            "pressure: `hydro calibrate sensors`)",
            default=True,
        ),
        ParamSpec(
            "jitter_us",
            "float",
            "us",
            "random delay of each cycle's frames (real time only)",
            0.0,
            1000.0,
            default=0.0,
        ),
        ParamSpec(
            "fault_on_sigusr1",
            "str",
            "",
            "a device fault the emulator injects when it gets SIGUSR1 (fault campaigns; "
            "empty: none)",
            choices=("", *DEVICE_FAULTS),
            default="",
        ),
        ParamSpec(
            "wait_for_driver_s",
            "float",
            "s",
            "before the first cycle, wait this long for the driver to bring the devices up "
            "(NMT start; 0: start at once and answer the bring-up meanwhile, lockstep)",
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
        self.limit_m = pp.spool_limit_m
        self.plant = HydraulicPlant(
            pp,
            self.nominal,
            ChainParams.from_values(p),
            tick_s=1.0 / self.rate_hz,
            locked=pp.lock_piston,
        )
        self.offsets = Offsets.from_values(p)  # an uncalibrated rig's sensors and valve
        if p["pump_on"]:
            self.plant.reset(joint_rad=pp.initial_joint_rad, pendulum_rad=pp.initial_pendulum_rad)
        else:  # the lines at tank pressure
            self.plant.set_supply_pressure(0.0)
            self.plant.reset(pp.initial_joint_rad, pp.initial_pendulum_rad, 0.0, 0.0)
        self.bus = bus
        self._own_bus = bus is None
        self._rng = random.Random(pp.seed)
        self.ticks = 0
        self.frames_tx = 0
        self.rpdos_this_tick = 0
        #: cycles by the setpoint PDOs that came since the last: none (the previous one
        #: held), one, several (one never applied)
        self.setpoint_arrivals = [0, 0, 0]
        self._helper: threading.Thread | None = None
        self._helper_stop = threading.Event()
        self._lock = threading.Lock()
        self.faults: set[str] = set()  # the injected device faults now active
        self._signalled = False  # SIGUSR1 came: inject ``fault_on_sigusr1`` at the next tick

    # --- the devices ---------------------------------------------------------------------
    def _send(self, cob_id: int, data: bytes) -> None:
        assert self.bus is not None
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
        self.frames_tx += 1

    def setup(self, ctx: Context) -> None:
        p = self.params
        if self.bus is None:
            self.bus = open_bus(p)
        if isinstance(self.bus, SocketcandServerBus):
            host, port = self.bus.address
            ctx.log("info", f"serving the CAN bus (socketcand) on {host}:{port}")
        self.network = canopen.Network(self.bus)
        self.valve = EmulatedValve(
            "valve", p["valve_node_id"], default_eds("valve"), self.network, self._send
        )
        self.sensors = [
            EmulatedDevice(role, p[key], default_eds(role), self.network, self._send)
            for role, key in (
                ("pressure sensors", "pressure_node_id"),
                ("position sensors", "position_node_id"),
            )
        ]
        self.devices = [self.valve, *self.sensors]
        master = int(p["master_node_id"])
        self.network.subscribe(heartbeat_id(master), self._master_heartbeat)
        self.network.subscribe(0x200 + p["valve_node_id"], self._count_rpdo)
        if p["fault_on_sigusr1"] and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGUSR1, self._on_sigusr1)
        #: the plant integrates and the run's clock counts from the driver's first setpoint
        self.running = p["wait_for_driver_s"] <= 0
        if p["wait_for_driver_s"] > 0:
            # a process of its own: what exists now out of the collector's sight, so that
            # the transport's full collection before the first tick (tens of ms holding
            # the interpreter) does not silence the devices' heartbeats on their thread
            gc.collect()
            gc.freeze()
            self._wait_for_driver(p["wait_for_driver_s"])
        # until the first tick (lockstep: the driver's bring-up runs before it; real time:
        # the transport's start), the devices answer and send heartbeats on a thread
        self._helper = threading.Thread(target=self._serve, name="bring-up", daemon=True)
        self._helper.start()

    def _master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del can_id, data, timestamp
        assert self.ctx is not None
        self.valve.producer_heartbeat(int(self.params["master_node_id"]), self._watch_now())

    def _count_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del can_id, data, timestamp
        self.rpdos_this_tick += 1

    def _now(self) -> int:
        """The devices' clock: the tick's scheduled time (evenly spaced in real time, a
        cycle a tick; the simulated time in lockstep); during a lockstep bring-up the
        system's monotonic clock."""
        assert self.ctx is not None
        return self.ctx.now_ns() if self._helper is None else time.monotonic_ns()

    def _watch_now(self) -> int:
        """The valve's watchdog clock (setpoint deadline, heartbeat consumer): the monotonic
        clock (the simulated time in lockstep), not the tick's scheduled time. After a stall
        of the emulator its catch-up ticks run back to back: on the schedule, time would
        pass without a frame able to arrive, a setpoint timeout of the emulator's own
        making."""
        assert self.ctx is not None
        return self.ctx.monotonic_ns() if self._helper is None else time.monotonic_ns()

    def _poll(self) -> None:
        """Every frame that came: to the devices' services (SDO, NMT, RPDO, heartbeats)."""
        assert self.bus is not None
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            if frame.is_error_frame or frame.is_extended_id or frame.is_remote_frame:
                continue
            self.network.notify(frame.arbitration_id, frame.data, frame.timestamp)

    def _service(self, now_ns: int) -> None:
        """Boot-ups and heartbeats while the plant waits (no PDO before its first sample)."""
        for dev in self.devices:
            dev.tick(now_ns, pdo=False)

    def _serve(self) -> None:
        """The lockstep bring-up: answer the driver on a thread until the first tick."""
        while not self._helper_stop.is_set():
            with self._lock:
                self._poll()
                self._service(time.monotonic_ns())
            time.sleep(0.0005)

    def _wait_for_driver(self, timeout_s: float) -> None:
        """Answer the driver's bring-up until every device is operational (NMT start)."""
        end = time.monotonic() + timeout_s
        while not all(d.operational for d in self.devices):
            if time.monotonic() > end:
                raise TimeoutError(
                    f"the driver did not bring the devices up within {timeout_s:g} s"
                )
            self._poll()
            self._service(time.monotonic_ns())
            time.sleep(0.0005)

    def _on_sigusr1(self, signum: int, frame: Any) -> None:
        del signum, frame
        self._signalled = True

    def inject(self, fault: str) -> None:
        """Start one of :data:`DEVICE_FAULTS` (it lasts until :meth:`clear`)."""
        if fault not in DEVICE_FAULTS:
            raise ValueError(f"unknown device fault {fault!r}: one of {', '.join(DEVICE_FAULTS)}")
        self.faults.add(fault)
        if fault == "valve EMCY":
            self.valve.injected = INJECTED_EMCY
        self._apply_faults()

    def clear(self, fault: str) -> None:
        """End an injected device fault."""
        self.faults.discard(fault)
        if fault == "valve EMCY":
            self.valve.injected = None
        self._apply_faults()

    def _apply_faults(self) -> None:
        for dev in self.devices:
            dev.silent = f"{dev.role} silent" in self.faults
        self.valve.beating = "valve heartbeat lost" not in self.faults

    # --- the cycle -----------------------------------------------------------------------
    def tick(self) -> None:
        assert self.ctx is not None and self.bus is not None
        if self._helper is not None:
            self._helper_stop.set()
            self._helper.join()
            self._helper = None
            for dev in self.devices:
                dev.retime(self._now())
        now = self._now()
        self.rpdos_this_tick = 0
        self._poll()
        if not self.running and self.rpdos_this_tick:
            self.running = True  # the driver's cycle runs: the plant and the clock start
        if self.ticks:
            self.setpoint_arrivals[min(self.rpdos_this_tick, 2)] += 1
        if self._signalled:  # once per signal
            self._signalled = False
            self.inject(self.params["fault_on_sigusr1"])
            self.ctx.log("warn", f"fault injected on SIGUSR1: {self.params['fault_on_sigusr1']}")
        self.valve.update(self._watch_now())
        if self.ticks:
            u = spool_m_of(self.valve.spool_setpoint(), self.limit_m)
            self.plant.step(u - self.offsets.valve_null_m)
        meas = self.plant.measure()
        spool_m = meas.spool_m + self.offsets.valve_null_m
        self.valve.report(spool_counts(spool_m, self.limit_m))
        cap, rod, piston, joint, pendulum = self.offsets.reading(
            meas.cap_pressure_pa, meas.rod_pressure_pa, meas.piston_m, meas.joint_rad,
            meas.pendulum_rad,
        )  # fmt: skip
        pressure, position = self.sensors
        if "frozen pressure PDO" not in self.faults:  # frozen: its last values stand
            for sub, value in ((1, cap), (2, rod)):
                pressure.set(0x9130, sub, int(max(-_I32, min(_I32, round(value)))))
        position.set(0x9130, 1, int(max(-_I32, min(_I32, round(piston * 1e6)))))
        for sub, angle in ((2, joint), (3, pendulum)):
            counts = round(angle / ENCODER_RAD) if math.isfinite(angle) else _I16
            position.set(0x7130, sub, int(max(-_I16, min(_I16, counts))))
        jitter = self.params["jitter_us"]
        if jitter > 0:
            time.sleep(self._rng.uniform(0.0, jitter) * 1e-6)
        with getattr(self.bus, "batch", contextlib.nullcontext)():
            for dev in self.devices:  # held: heartbeats only, no PDO of a plant at rest
                dev.tick(now, pdo=self.running)
            if "bus-off" in self.faults:
                self.bus.send(error_frame(CAN_ERR_BUSOFF))
        if self.running:
            self.ticks += 1

    def clock_started(self) -> bool:
        """The run's clock: from the driver's first setpoint (lockstep: the first tick)."""
        return self.running

    def shutdown(self) -> None:
        if self._helper is not None:
            self._helper_stop.set()
            self._helper.join()
        if self.bus is not None and self._own_bus:
            self.bus.shutdown()

    def summary(self) -> dict[str, Any]:
        return {
            "emulator_ticks": self.ticks,
            "emulator_frames_tx": self.frames_tx,
            "emulator_pdos_tx": sum(d.tpdo_tx for d in self.devices),
            "emulator_valve_state": self.valve.state.name,
            "emulator_valve_faults": self.valve.faults,
            "emulator_cycles_without_new_setpoint": self.setpoint_arrivals[0],
            "emulator_cycles_with_several_setpoints": self.setpoint_arrivals[2],
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``rig_emulator`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(RigEmulatorNode, argv)
