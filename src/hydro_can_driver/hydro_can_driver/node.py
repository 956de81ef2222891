"""The CAN driver node: the rig's sensors and valve behind the same topics as the SIL plant.

Each cycle it reads every frame waiting on the bus, validates it against the DBC (length,
ranges; see :mod:`hydro_can_driver.codec`) and publishes a sample once the Pressures and
Positions frames with the same counter are in. Valve commands are sent as CiA 408 setpoint
frames as they arrive and at least once a cycle; the :class:`ValveGuard` decides what may
be sent. A silent device, an error frame or a bus error (``CanOperationError``) puts the valve
in its safe state and is reported on ``/diagnostics`` naming the device; after a bus error
the driver reopens the bus every ``reconnect_period_s``.

Latched until an e-stop reset (``/rig/estop_reset``): a valve fault (ValveActual status
"fault" or a non-zero error code, a ValveEmcy with a non-zero code), bus-off, and a bus that
failed after it had been open (the reopened bus stays safe). While latched the setpoint frame
carries Enable = 0 and the safe setpoint.

With ``rx_thread`` frames are handled on python-can's Notifier thread as they arrive; one
lock serialises that thread with the node's (commands, ticks, reports), and the Notifier
path stamps with the system clocks, not the node's tick clock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import can

from hydro_model import ParamSpec
from hydro_model.nominal import SPOOL_LIMIT_SPEC
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.node import Context, Node
from hydro_runtime.safety import SAFETY_SPECS, ValveGuard
from hydro_runtime.sensor_topics import SensorPublisher
from hydro_runtime.stats import Histogram

from .bus import BUS_SPECS, open_bus
from .codec import FrameCodec

__all__ = ["DEVICES", "CanDriverNode", "main"]


VALVE_FAULT = 2  # ValveActual Status "fault" (config/rig.dbc)
#: SocketCAN error-frame classes (linux/can/error.h)
CAN_ERR_CRTL, CAN_ERR_BUSOFF = 0x04, 0x40
CAN_ERR_CRTL_RX_PASSIVE, CAN_ERR_CRTL_TX_PASSIVE = 0x10, 0x20

#: device -> the frame that proves it alive
DEVICES = {"valve": "ValveActual", "pressure sensors": "Pressures", "position sensors": "Positions"}


class _RxListener(can.Listener):
    """The driver on python-can's Notifier thread. A receive error (the peer gone, the bus
    down) ends the thread quietly: the node thread sees ``Notifier.exception`` at its next
    tick, goes safe and reopens the bus, and nothing prints a traceback."""

    def __init__(self, driver: CanDriverNode) -> None:
        self.driver = driver

    def on_message_received(self, msg: can.Message) -> None:
        self.driver._on_frame(msg)

    def on_error(self, exc: Exception) -> bool:
        notifier = self.driver._notifier
        if notifier is not None:
            notifier._stopped = True  # no retry loop on a dead socket: the node reopens it
        return True


class CanDriverNode(Node):
    """python-can + cantools driver publishing the plant's topics."""

    NAME = "can_driver"
    SPECS = (
        *COMMON_SPECS,
        *BUS_SPECS,
        *SAFETY_SPECS,
        SPOOL_LIMIT_SPEC,
        ParamSpec("dbc_path", "str", "", "CAN database (default: config/rig.dbc)", default=""),
        ParamSpec(
            "sensor_timeout_s",
            "float",
            "s",
            "a device silent this long is lost",
            1e-4,
            10.0,
            default=0.003,
        ),
        ParamSpec(
            "reconnect_period_s",
            "float",
            "s",
            "retry a failed bus this often",
            1e-3,
            60.0,
            default=0.5,
        ),
        ParamSpec(
            "stamp_source",
            "str",
            "",
            "'frame': frame timestamps; 'receive': the node clock when read (lockstep)",
            choices=("frame", "receive"),
            default="frame",
        ),
        ParamSpec(
            "arm_on_start",
            "bool",
            "",
            "enable the valve as soon as the arming checks pass (the emulated rig); else wait "
            "for the operator's /rig/arm (`hydro arm`)",
            default=False,
        ),
        ParamSpec(
            "arm_pressure_window_pa",
            "float_list",
            "Pa",
            "arming: both port pressures must lie in [low, high]",
            0.0,
            1e8,
            default=[1.0e5, 7.5e6],
        ),
        ParamSpec(
            "rx_thread",
            "bool",
            "",
            "receive in a python-can Notifier thread (real "
            "time: a sample is published as its last frame arrives); else every tick",
            default=False,
        ),
    )

    def __init__(self, params: Mapping[str, Any], bus: can.BusABC | None = None) -> None:
        super().__init__(params)
        p = self.params
        self.codec = FrameCodec(p["dbc_path"] or None)
        self.limit = p["spool_limit_m"]
        self.guard = ValveGuard(self.limit, p["safe_spool_m"], round(p["command_timeout_s"] * 1e9))
        self.timeout_ns = round(p["sensor_timeout_s"] * 1e9)
        self.bus = bus
        self._bus_given = bus is not None
        self._setpoint_id = self.codec.frame_id("ValveSetpoint")
        self._last_rx: dict[str, int] = {}
        self._pending: dict[int, dict[str, Any]] = {}  # counter -> frames of one sample
        self._spool_m = 0.0
        self._counter = 0
        self._sent_this_cycle = False
        self._silent: set[str] = set()
        self._last_error_frame = -(10**18)
        self._bus_error = ""
        self._next_reconnect = 0
        self._started_ns: int | None = None
        self.stats = {
            "frames_rx": 0,
            "frames_tx": 0,
            "samples": 0,
            "error_frames": 0,
            "bus_errors": 0,
            "reconnects": 0,
        }
        self._last_diag = ""
        self._last_problem = ""  # the last error reported on /diagnostics
        self._notifier: can.Notifier | None = None
        self._latency = Histogram()  # sample stamp -> command arrival [ns]
        self._awaiting: int | None = None  # stamp of the sample whose command is due
        self.late = 0
        self._lock = threading.RLock()  # Notifier thread vs node thread
        self._arm_wanted = bool(p["arm_on_start"])
        self.armed = False
        self.was_armed = False
        self.arm_refused = ""
        self._pressures: tuple[float, float] | None = None
        self._was_open = False
        self.valve_faults = 0

    # --- setup --------------------------------------------------------------------------
    def setup(self, ctx: Context) -> None:
        self._sensors = SensorPublisher(ctx)
        self._pub_diag = ctx.publisher(T.DIAGNOSTICS)
        ctx.subscribe(T.VALVE_COMMAND, self._on_command)
        ctx.subscribe(T.ESTOP, self._on_estop)
        ctx.subscribe(T.ESTOP_RESET, self._on_reset)
        ctx.subscribe(T.ARM, self._on_arm)
        if self.bus is None:
            self._open()

    def _open(self) -> None:
        try:
            self.bus = open_bus(self.params)
            self._bus_error = ""
        except (can.CanError, OSError) as exc:
            self.bus = None
            self._fail(f"cannot open bus: {exc}")
            return
        self._was_open = True
        if self.params["rx_thread"]:
            self._notifier = can.Notifier(self.bus, [_RxListener(self)], timeout=0.1)

    def _on_frame(self, frame: can.Message) -> None:
        """Notifier thread: handle a frame as it arrives (system clocks: the node's clock
        is its tick's scheduled time while a tick runs)."""
        with self._lock:
            self._handle(frame, time.monotonic_ns(), time.time_ns())

    def _on_arm(self, msg: Any) -> None:
        del msg
        with self._lock:
            self._arm_wanted = True
            self._try_arm()

    def _arm_blocker(self) -> str:
        """Why the valve may not be enabled yet (``""``: it may)."""
        lo, hi = self.params["arm_pressure_window_pa"]
        if self.bus is None or self._bus_error:
            return "no bus"
        missing = [d for d in DEVICES if d not in self._last_rx] + sorted(self._silent)
        if missing:
            return "devices not alive: " + ", ".join(missing)
        if self._pressures is None:
            return "no pressure sample yet"
        bad = [v for v in self._pressures if not lo <= v <= hi]
        if bad:
            cap, rod = self._pressures
            return f"pressures {cap:.3g} / {rod:.3g} Pa outside [{lo:g}, {hi:g}] Pa"
        return ""

    def _try_arm(self) -> None:
        if self.armed or not self._arm_wanted:
            return
        self.arm_refused = self._arm_blocker()
        if not self.arm_refused:
            self.armed = self.was_armed = True
            assert self.ctx is not None
            self.ctx.log("info", "armed: the valve follows the servo")

    def _on_estop(self, msg: Any) -> None:
        with self._lock:
            self.guard.estop(bool(msg.data))

    def _on_reset(self, msg: Any) -> None:
        del msg
        with self._lock:
            refused = self.guard.reset()
        if refused and self.ctx is not None:
            self.ctx.log("warn", refused)

    def _fail(self, why: str) -> None:
        assert self.ctx is not None
        if self._was_open:  # a bus that comes back resumes only after a reset
            self.guard.fault(f"bus failed ({why}): reset needed")
        self.stats["bus_errors"] += 1
        self._bus_error = why
        self._next_reconnect = self.ctx.monotonic_ns() + round(
            self.params["reconnect_period_s"] * 1e9
        )
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None
        if self.bus is not None and not self._bus_given:
            try:
                self.bus.shutdown()
            except (can.CanError, OSError):
                pass
            self.bus = None

    # --- valve side -----------------------------------------------------------------------
    def _on_command(self, msg: Any) -> None:
        assert self.ctx is not None
        stamp = m.stamp_ns(msg)
        with self._lock:
            now = self.ctx.now_ns()
            if not len(msg.position):  # an explicit stop from the servo
                self.guard.stop(msg.header.frame_id or "no position")
            else:
                self.guard.command(float(msg.position[0]), stamp, self.ctx.monotonic_ns(), now)
            self._latency.add(now - stamp)
            if stamp == self._awaiting:
                self._awaiting = None
            self._send_setpoint()

    def _send_setpoint(self) -> None:
        assert self.ctx is not None
        if self.bus is None:
            return
        u = self.guard.output(self.ctx.monotonic_ns(), self.ctx.now_ns())
        enable = self.armed and not (self._silent or self._bus_error or self.guard.latched)
        if not enable:
            u = self.params["safe_spool_m"]
        data = self.codec.encode_setpoint(u, self.limit, self._counter, enable)
        try:
            self.bus.send(
                can.Message(arbitration_id=self._setpoint_id, data=data, is_extended_id=False)
            )
            self.stats["frames_tx"] += 1
            self._sent_this_cycle = True
        # CanOperationError and friends; OSError: a socket-based interface lost its peer
        except (can.CanError, OSError) as exc:
            self._fail(f"send failed: {exc}")

    # --- sensor side ----------------------------------------------------------------------
    def _handle(self, frame: can.Message, now_mono: int, now_ns: int) -> None:
        self.stats["frames_rx"] += 1
        if frame.is_error_frame:
            self.stats["error_frames"] += 1
            self._last_error_frame = now_mono
            self._error_state(frame)
            return
        dec = self.codec.decode(frame.arbitration_id, frame.data)
        if dec is None:
            return
        for device, name in DEVICES.items():
            if name == dec.name:
                self._last_rx[device] = now_mono
        if dec.name == "ValveActual":
            self._spool_m = dec.values["SpoolActual"] / 100.0 * self.limit
            status, code = int(dec.values["Status"]), int(dec.values["ErrorCode"])
            if status == VALVE_FAULT or code:
                self._valve_fault(f"valve fault: status {status}, error code 0x{code:02x}")
        elif dec.name == "ValveEmcy":
            code, register = int(dec.values["ErrorCode"]), int(dec.values["ErrorRegister"])
            if code:
                self._valve_fault(f"valve EMCY 0x{code:04x} (error register 0x{register:02x})")
        elif dec.name in ("Pressures", "Positions"):
            stamp = (
                round(frame.timestamp * 1e9) if self.params["stamp_source"] == "frame" else now_ns
            )
            part = self._pending.setdefault(int(dec.values["Counter"]), {"stamp": stamp})
            part[dec.name] = dec.values
            if "Pressures" in part and "Positions" in part:
                self._pressures = (
                    part["Pressures"]["CapPressure"],
                    part["Pressures"]["RodPressure"],
                )
                self._publish(part)

    def _valve_fault(self, why: str) -> None:
        if not self.guard.latched:
            self.valve_faults += 1
        self.guard.fault(f"{why}: reset needed")

    def _error_state(self, frame: can.Message) -> None:
        """SocketCAN error-frame classes: bus-off latches the safe state, error-passive is
        counted and reported."""
        cls = frame.arbitration_id
        if cls & CAN_ERR_BUSOFF:
            self.stats["bus_off"] = self.stats.get("bus_off", 0) + 1
            self.guard.fault("bus-off: reset needed")
        ctrl = frame.data[1] if cls & CAN_ERR_CRTL and len(frame.data) > 1 else 0
        if ctrl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            self.stats["error_passive"] = self.stats.get("error_passive", 0) + 1

    def _publish(self, part: dict[str, Any]) -> None:
        counter = int(part["Pressures"]["Counter"])
        for k in [k for k in self._pending if k == counter or (counter - k) % 256 < 128]:
            del self._pending[k]
        t = int(part["stamp"])
        pr, po = part["Pressures"], part["Positions"]
        if self._awaiting is not None:
            self.late += 1  # the command for the previous sample had not arrived
        self._awaiting = t
        self._sensors.publish(
            t,
            pr["CapPressure"],
            pr["RodPressure"],
            (po["Piston"], po["Joint"], po["Pendulum"], self._spool_m),
        )
        self.stats["samples"] += 1

    # --- the cycle ------------------------------------------------------------------------
    def tick(self) -> None:
        assert self.ctx is not None
        now = self.ctx.monotonic_ns()
        if self._started_ns is None:
            self._started_ns = now
        if self.bus is None:
            with self._lock:
                if self._bus_error and now >= self._next_reconnect:
                    self.stats["reconnects"] += 1
                    self._open()
                self._check(now)
            return
        with self._lock:
            if self._notifier is None:
                try:
                    while (frame := self.bus.recv(timeout=0.0)) is not None:
                        self._handle(frame, now, self.ctx.now_ns())
                except (can.CanError, OSError) as exc:
                    self._fail(f"receive failed: {exc}")
            elif self._notifier.exception is not None:
                self._fail(f"receive failed: {self._notifier.exception}")
            self._check(now)
            if not self._sent_this_cycle:
                self._send_setpoint()  # keep-alive, or the safe setpoint
            self._sent_this_cycle = False
            self._counter += 1

    def _check(self, now: int) -> None:
        grace = self._started_ns is not None and now - self._started_ns < 2 * self.timeout_ns
        silent = (
            set()
            if grace
            else {d for d in DEVICES if now - self._last_rx.get(d, -(10**18)) > self.timeout_ns}
        )
        if now - self._last_error_frame <= self.timeout_ns:
            silent.add("bus (error frames)")
        self._silent = silent
        if self._bus_error:
            why = f"bus error: {self._bus_error}"
        elif self._silent:
            why = "silent: " + ", ".join(sorted(self._silent)) + " -> valve safe"
        elif self.guard.latched:
            why = self.guard.latched
        elif not self.armed:
            self._try_arm()
            why = (
                "disarmed: waiting for `hydro arm`"
                if not self._arm_wanted
                else f"arming: {self.arm_refused or 'checks pending'}"
            )
            if self.armed:
                why = "ok"
        else:
            why = "ok"
        self._report(m.OK if why == "ok" else m.ERROR, why)

    def _report(self, level: int, why: str) -> None:
        with self._lock:  # the reject counter grows on the Notifier thread
            self._report_locked(level, why)

    def _report_locked(self, level: int, why: str) -> None:
        assert self.ctx is not None
        if why == self._last_diag:
            return
        self._last_diag = why
        if level == m.ERROR:
            self._last_problem = why
        rejected = {k: str(v) for k, v in self.codec.rejected.items()}
        self._pub_diag.publish(
            m.diagnostic_array(
                self.ctx.now_ns(),
                [
                    (
                        level,
                        "can_driver",
                        why,
                        {**{k: str(v) for k, v in self.stats.items()}, **rejected},
                    )
                ],
            )
        )

    def shutdown(self) -> None:
        """Every exit path: a last setpoint frame with the valve disabled, said on the
        console and in /diagnostics."""
        with self._lock:
            self.armed = False
            self._arm_wanted = False
            if self.ctx is not None:
                if self.bus is not None:
                    self._send_setpoint()
                    why = "stopped: valve disabled at its safe setpoint"
                else:
                    why = "stopped without a bus: the valve's own setpoint watchdog holds it safe"
                self._report(m.WARN, why)
                self.ctx.log("info", why)
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None
        if self.bus is not None and not self._bus_given:
            self.bus.shutdown()

    def summary(self) -> dict[str, Any]:
        return {
            **self.stats,
            "rejected_frames": dict(self.codec.rejected),
            "dropped_commands": dict(self.guard.dropped),
            "valve_faults": self.valve_faults,
            "armed": self.was_armed,
            "last_problem": self._last_problem,
            "safe_cycles": self.guard.safe_cycles,
            **self._latency.summary_us("latency"),
            "late_fraction": self.late / max(1, self.stats["samples"] - 1),
            "plant_ticks": self.stats["samples"],
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_can_driver can_driver`` / ``can_driver`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(CanDriverNode, argv)
