"""The CAN driver: the valve side's CANopen back end, on the rig's valve and sensors.

At start it brings the devices up (:class:`~.master.CanopenMaster`: reset, boot-up,
configuration by SDO read back, NMT start) and fails naming the device, the object and the
values when a device does not take its configuration. Then every cycle: the devices' TPDOs
become a sensor sample as soon as a pressure and a position PDO have both come since the
last one (on the receive thread with ``rx_thread``), the valve's setpoint PDO (control word
0x6040 and spool setpoint 0x6300) goes out at most once a cycle, on the first command of the
cycle or as the cycle's keep-alive, and the driver's heartbeat goes out on its period from
the tick (a frozen loop stops it: the valve's own watchdogs then act).

Arming is the CiA 408 state machine: a granted ``/rig/arm`` walks the valve DISABLED ->
HOLD -> ACTIVE through the control word, each step checked in the status word; disarming,
the e-stop and every latched fault leave ACTIVE for DISABLED (the valve's fail-safe spool).
A latched fault (the valve reporting FAULT or an EMCY, the envelope below, a lost heartbeat,
bus-off, a failed bus, a setpoint PDO from another sender) needs a deliberate reset
(``/rig/estop_reset``), which also resets the valve's fault, and then a new arm.

The envelope, checked every cycle while armed: both pressures in ``envelope_pressure_pa``,
the piston within ``envelope_stroke_m``, the valve's status and warning bits, a PDO that
stops changing (``frozen_pdo_cycles``), the spool following its setpoint
(``following_error``), a sustained oscillation of the force or the pendulum angle; and an
optional slew limit on the setpoint. Freshness is judged on the node's monotonic clock.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import can

from hydro_model import ParamError, ParamSpec
from hydro_model.nominal import NOMINAL_SPECS, SPOOL_LIMIT_SPEC
from hydro_runtime import messages as m
from hydro_runtime.common import COMMON_SPECS
from hydro_runtime.dds.config import network_exposure
from hydro_runtime.lifecycle import ACTIVATE, ACTIVATING, ACTIVE, DEACTIVATE, FINALIZED, INACTIVE
from hydro_runtime.oscillation import OSCILLATION_SPECS, SWINGS, set_limits, watches
from hydro_runtime.safety import SAFETY_SPECS
from hydro_runtime.topics import ARM_ANSWER, ARM_GRANTED, ARMED
from hydro_runtime.valve_side import DEADMAN_SPEC, LATCH_SPEC, UNDER_WAY, ValveSide

from .bus import (
    BUS_SPECS,
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_RX_PASSIVE,
    CAN_ERR_CRTL_TX_PASSIVE,
    open_bus,
)
from .can_log import CanLog, RecordedBus
from .cia import (
    ENCODER_RAD,
    SW_CONTROL_DEVIATION,
    Nmt,
    ValveState,
    control_word,
    rpdo1_id,
    spool_counts,
    spool_m_of,
    state_of,
    tpdo1_id,
)
from .devices import DRIVER_CANOPEN_SPECS, rig_devices
from .master import BringUpError, CanopenMaster
from .offsets import OFFSET_SPECS, Offsets

__all__ = ["DEVICES", "CanDriverNode", "main"]


def _reason(text: str) -> str:
    """An error's own words: python-can's socketcand client appends a formatted traceback
    to its message; the text before it (else the first line)."""
    head = text.split("Traceback", 1)[0].strip() or text.strip()
    return head.splitlines()[0] if head else text


#: the devices whose TPDO proves them alive
DEVICES = ("valve", "pressure sensors", "position sensors")
#: 14-bit encoders: 2 pi / 16384 rad per count
#: the piston areas (Table II): the envelope judges the driving force's oscillation
AREA_SPECS = tuple(s for s in NOMINAL_SPECS if s.name in ("cap_area_m2", "rod_area_m2"))

ENVELOPE_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "envelope_pressure_pa",
        "float_list",
        "Pa",
        "armed: both port pressures stay in [low, high], else the safe state latches",
        0.0,
        1e8,
        tunable=True,
        default=[2.0e5, 7.2e6],
    ),
    ParamSpec(
        "envelope_stroke_m",
        "float",
        "m",
        "armed: |piston| stays within this",
        1e-4,
        1.0,
        tunable=True,
        default=0.036,
    ),
    ParamSpec(
        "frozen_pdo_cycles",
        "int",
        "",
        "a valve or pressure PDO whose data does not change "
        "for this many cycles is a frozen device (0: off)",
        0,
        100_000,
        tunable=True,
        default=50,
    ),
    ParamSpec(
        "following_error",
        "float",
        "",
        "armed: |spool actual - setpoint| above this share of the travel ...",
        0.01,
        2.0,
        tunable=True,
        default=0.3,
    ),
    ParamSpec(
        "following_error_s",
        "float",
        "s",
        "... for this long latches the safe state",
        1e-3,
        10.0,
        tunable=True,
        default=0.02,
    ),
    ParamSpec(
        "max_spool_rate_m_s",
        "float",
        "m/s",
        "slew limit on the setpoint (0: none)",
        0.0,
        100.0,
        tunable=True,
        default=0.0,
    ),
    *(replace(spec, tunable=True) for spec in OSCILLATION_SPECS),
)


def _window_error(p: Mapping[str, Any], name: str) -> str:
    """Why ``p[name]`` is not a pressure window ``[low, high]`` with low < high ("": it is)."""
    window = p[name]
    if len(window) != 2 or not window[0] < window[1]:
        return f"parameter '{name}' must be [low, high] with low < high [Pa], got {window!r}"
    return ""


class CanDriverNode(ValveSide):
    """The rig's CANopen master behind the valve side's topics."""

    NAME = "can_driver"
    ARMS = True
    SPECS = (
        *COMMON_SPECS,
        *BUS_SPECS,
        *SAFETY_SPECS,
        LATCH_SPEC,
        DEADMAN_SPEC,
        SPOOL_LIMIT_SPEC,
        *DRIVER_CANOPEN_SPECS,
        *ENVELOPE_SPECS,
        *AREA_SPECS,
        *OFFSET_SPECS,
        ParamSpec(
            "sensor_timeout_s",
            "float",
            "s",
            "a device whose PDO has not come this long is silent: the valve safe until it is back",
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
            "arm_on_exposed_network",
            "bool",
            "",
            "arm although the DDS graph reaches beyond this machine without DDS Security (a "
            "network interface, peer or multicast in CYCLONEDDS_URI): anyone on that network "
            "could command the valve",
            default=False,
        ),
        ParamSpec(
            "arm_on_start",
            "bool",
            "",
            "arm once, as soon as the arming checks pass after the start (the emulated rig; a "
            "latch first cancels it); else on the operator's /rig/arm (`hydro arm`)",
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
            "can_log",
            "str",
            "",
            "record every frame sent and received to this CAN log file, its format by the "
            "suffix: .blf, .asc, .trc or .log (candump); empty: no log",
            default="",
        ),
        ParamSpec(
            "rx_thread",
            "bool",
            "",
            "receive on a thread of its own (real time: a "
            "sample is published as its last PDO arrives); else every tick",
            default=False,
        ),
    )

    def __init__(self, params: Mapping[str, Any], bus: can.BusABC | None = None) -> None:
        limit = float(params["spool_limit_m"])
        super().__init__(params, limit)
        p = self.params
        self.devices = rig_devices(p)
        self.bus = bus
        self._bus_given = bus is not None
        self.master: CanopenMaster | None = None
        self.timeout_ns = round(p["sensor_timeout_s"] * 1e9)
        self.hb_period_ns = round(p["heartbeat_period_s"] * 1e9)
        self.hb_timeout_ns = round(p["heartbeat_timeout_s"] * 1e9)
        self.valve_id = int(p["valve_node_id"])
        self.offsets = Offsets.from_values(p)  # `hydro calibrate`'s overlay
        self._lock = threading.RLock()  # receive thread vs node thread
        self._last_pdo: dict[str, int] = {}  # device -> monotonic time of its last TPDO
        self._last_data: dict[str, tuple[bytes, int]] = {}  # device -> (data, unchanged for)
        self._pressures: tuple[float, float] | None = None
        self._positions: tuple[float, float, float] | None = None
        self._fresh = {"pressure sensors": False, "position sensors": False}
        self._status = 0
        self._spool_m = 0.0
        self._sent_this_cycle = False
        self._setpoint_m = p["safe_spool_m"]
        self._silent: set[str] = set()
        self._bus_error = ""
        self._was_open = False
        self._next_reconnect = 0
        self._next_heartbeat = 0
        self._started_ns: int | None = None
        self.rejected: Counter[str] = Counter()  # frames, by message and reason
        self.stats = Counter(
            pdos_rx=0,
            frames_rx=0,
            frames_tx=0,
            samples=0,
            error_frames=0,
            bus_errors=0,
            reconnects=0,
            nmt_restarts=0,
        )
        self._awaiting: int | None = None  # stamp of the sample whose command is due
        self.late = 0
        self.target = ValveState.DISABLED  # what the control word asks for
        self.armed = False  # the valve is ACTIVE for the servo
        self.finalized = False  # shut down through the lifecycle: never armed again
        self.was_armed = False
        self.arm_refused = ""
        self._arm_once = bool(p["arm_on_start"])
        self._reset_pending = False
        self._valve_reset_until: int | None = None  # a valve reset under way, until then
        self.valve_faults = 0
        self.safe_cycles_disarmed = 0
        self._last_diag = ""
        self._last_problem = ""
        self._deviation_since: int | None = None
        why = _window_error(p, "envelope_pressure_pa") or _window_error(p, "arm_pressure_window_pa")
        if why:
            raise ParamError(f"can_driver: {why}")
        self._watch = watches(p, self.rate_hz)  # the force's and the pendulum's swings
        self._areas = (float(p["cap_area_m2"]), float(p["rod_area_m2"]))
        self.emcy_seen = 0
        self.can_log: CanLog | None = None

    # --- setup: open the bus, bring the devices up ---------------------------------------
    def setup(self, ctx: Any) -> None:
        super().setup(ctx)
        #: why the graph is open to the network unsecured ("": it is not)
        self.exposure = network_exposure() if getattr(ctx, "on_network", False) else ""
        if self.exposure:
            allowed = self.params["arm_on_exposed_network"]
            ctx.log(
                "warn",
                f"DDS reaches beyond this machine without DDS Security: {self.exposure} ("
                + ("arm_on_exposed_network: arming allowed" if allowed else "arming refused")
                + ")",
            )
        if self.params["can_log"]:
            try:
                self.can_log = CanLog(self.params["can_log"], str(self.params["can_channel"]))
            except (ValueError, OSError) as exc:
                raise RuntimeError(f"can_log: {exc}") from exc
            ctx.log("info", f"recording the CAN bus to {self.can_log.path}")
        if self.bus is None:
            try:
                self.bus = self._open_bus()
            except (can.CanError, OSError) as exc:
                p = self.params
                raise RuntimeError(
                    f"cannot open the CAN bus {p['can_interface']}:{p['can_channel']}: {exc}"
                ) from exc
        else:
            self.bus = self._recorded(self.bus)
        self._was_open = True
        self.master = CanopenMaster(
            self.bus,
            self.devices,
            int(self.params["master_node_id"]),
            ctx.monotonic_ns,
            float(self.params["sdo_timeout_s"]),
            self._on_emcy,
        )
        self._subscribe()
        self.master.listen(self._on_other, self._on_receive_error)
        try:
            self.master.bring_up(
                float(self.params["bootup_timeout_s"]), lambda text: ctx.log("info", text)
            )
        except BringUpError:
            self.master.stop_listening()
            if not self._bus_given:
                self.bus.shutdown()
                self.bus = None
            if self.can_log is not None:
                self.can_log.stop()  # the failed bring-up's frames, for commissioning
            raise
        if not self.params["rx_thread"]:
            self.master.stop_listening()  # lockstep: frames are read in the tick

    def _subscribe(self) -> None:
        assert self.master is not None
        for d in self.devices:
            self.master.subscribe(tpdo1_id(d.node_id), self._pdo(d.role))
        # the valve's setpoint PDO: only the driver may send it (python-can does not echo
        # our own frames back)
        self.master.subscribe(rpdo1_id(self.valve_id), self._foreign_setpoint)

    # --- receive side --------------------------------------------------------------------
    def _pdo(self, role: str) -> Any:
        def on_pdo(can_id: int, data: bytearray, timestamp: float) -> None:
            del can_id, timestamp
            with self._lock:
                self._on_pdo(role, bytes(data))

        return on_pdo

    def _on_pdo(self, role: str, data: bytes) -> None:
        assert self.ctx is not None and self.master is not None
        self.stats["pdos_rx"] += 1
        link = self.master.links[role]
        assert link.tpdo is not None
        try:
            raw = link.tpdo.decode(data)
        except Exception:
            self.rejected[f"{role} TPDO1: {len(data)} bytes, not {link.tpdo.size}"] += 1
            return
        now = self.ctx.monotonic_ns()
        self._last_pdo[role] = now
        last, same = self._last_data.get(role, (b"", 0))
        self._last_data[role] = (data, same + 1 if data == last else 0)
        if role == "valve":
            self._status = int(raw[0])
            self._spool_m = spool_m_of(raw[1], self.limit_m) - self.offsets.valve_null_m
            if self._valve_reset_until is not None:
                self._valve_reset_done(now)
            self._check_valve_status()
            return
        if role == "pressure sensors":
            cap, rod = (float(x) for x in raw)
            # a transmitter reads a little below zero gauge; far below or above is garbage
            if not (-1e6 <= cap <= 1e8 and -1e6 <= rod <= 1e8):
                self.rejected["pressure sensors TPDO1: pressure outside -1-100 MPa"] += 1
                return
            o = self.offsets
            self._pressures = (cap - o.cap_pressure_offset_pa, rod - o.rod_pressure_offset_pa)
        else:
            o = self.offsets
            self._positions = (
                raw[0] * 1e-6 - o.piston_offset_m,
                raw[1] * ENCODER_RAD - o.joint_offset_rad,
                raw[2] * ENCODER_RAD - o.pendulum_offset_rad,
            )
        self._fresh[role] = True
        if all(self._fresh.values()):
            self._publish(now)

    def _publish(self, now_mono: int) -> None:
        assert self.ctx is not None and self._pressures and self._positions
        self._fresh = dict.fromkeys(self._fresh, False)
        t = self.ctx.now_ns()
        if self._awaiting is not None:
            self.late += 1  # the command for the previous sample had not arrived
        self._awaiting = t
        cap, rod = self._pressures
        piston, joint, pendulum = self._positions
        self.publish_sample(t, cap, rod, (piston, joint, pendulum, self._spool_m))
        self.stats["samples"] += 1
        if self.armed and not self.guard.latched:
            self._envelope(t, cap, rod, piston, pendulum)
        if self._arm_once:  # arm_on_start: as soon as the checks pass, never past a latch
            if self.guard.latched:
                self._arm_once = False
            elif not self.arm_blocker():
                self._arm_once = not self.request_arm(quiet=True)

    def _foreign_setpoint(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del data, timestamp
        with self._lock:
            self.stats["frames_rx"] += 1
            self._latch(f"a setpoint PDO 0x{can_id:03X} from another sender on the bus")

    def _on_emcy(self, event: Any) -> None:
        """A device's emergency message: latched (an error reset, code 0x00xx, is only
        kept in the master's log)."""
        with self._lock:
            if event.code & 0xFF00 and self.bus is not None:
                self.emcy_seen += 1
                if event.role == "valve" and not self.guard.latched:
                    self.valve_faults += 1
                self._latch(str(event))
                self._read_history(event.role)

    def _on_other(self, frame: can.Message) -> None:
        """Error frames; extended and remote frames are rejected, never read as PDOs."""
        with self._lock:
            self.stats["frames_rx"] += 1
            if frame.is_error_frame:
                self.stats["error_frames"] += 1
                self._error_frame(frame)
            elif frame.is_extended_id:
                self.rejected["extended-id frame"] += 1
            else:
                self.rejected["remote frame"] += 1

    def _on_receive_error(self, exc: Exception) -> None:
        del exc  # the tick sees the receive thread's exception and reopens the bus

    def _error_frame(self, frame: can.Message) -> None:
        """SocketCAN error-frame classes: bus-off latches the safe state, error-passive is
        counted; any error frame makes the bus suspect for ``sensor_timeout_s``."""
        assert self.ctx is not None
        self._last_error_frame = self.ctx.monotonic_ns()
        cls = frame.arbitration_id
        if cls & CAN_ERR_BUSOFF:
            self.stats["bus_off"] += 1
            self._latch("bus-off")
        ctrl = frame.data[1] if cls & CAN_ERR_CRTL and len(frame.data) > 1 else 0
        if ctrl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            self.stats["error_passive"] += 1

    # --- faults and the envelope ---------------------------------------------------------
    def _latch(self, why: str) -> None:
        """Latch the safe state (the valve leaves ACTIVE) until a reset."""
        if not self.guard.latched:
            assert self.ctx is not None
            self.ctx.log("warn", f"{why}: valve safe until a reset")
        self.guard.fault(f"{why}: reset needed")
        self._disarm()

    def _disarm(self) -> None:
        self.armed = False
        self.target = ValveState.DISABLED

    def _check_valve_status(self) -> None:
        state = state_of(self._status)
        if state is not None and state.fault and not self.guard.latched:
            self.valve_faults += 1  # a fault without an EMCY (or before it)
            self._latch(f"the valve reports {state.name}")
            self._read_history("valve")
        if self.armed and self._status & SW_CONTROL_DEVIATION:
            self._latch("the valve reports a control deviation")

    def _read_history(self, role: str) -> None:
        assert self.master is not None

        def done(role: str, codes: list[int]) -> None:
            if self.ctx is not None:
                listed = ", ".join(f"0x{c:08X}" for c in codes) or "empty"
                self.ctx.log("warn", f"{role}: error history (0x1003): {listed}")

        self.master.read_error_history(role, done)

    def apply_tuning(self, params: Mapping[str, Any]) -> str:
        """New envelope limits (``ros2 param set``): checked by the next cycle's envelope,
        which reads them from :attr:`params`; the oscillation detector keeps its swings."""
        why = _window_error(params, "envelope_pressure_pa")
        if why:
            return f"can_driver: {why}"
        set_limits(self._watch, params)
        return ""

    def _envelope(self, t_ns: int, cap: float, rod: float, piston: float, pend: float) -> None:
        p = self.params
        lo, hi = p["envelope_pressure_pa"]
        if not (lo <= cap <= hi and lo <= rod <= hi):
            self._latch(f"envelope: pressures {cap:.3g} / {rod:.3g} Pa outside [{lo:g}, {hi:g}]")
            return
        if abs(piston) > p["envelope_stroke_m"]:
            self._latch(
                f"envelope: piston at {piston * 1e3:.1f} mm, beyond "
                f"+-{p['envelope_stroke_m'] * 1e3:g} mm"
            )
            return
        frozen = int(p["frozen_pdo_cycles"])
        for role in ("valve", "pressure sensors"):
            if frozen and self._last_data.get(role, (b"", 0))[1] >= frozen:
                self._latch(f"{role}: its PDO has not changed for {frozen} cycles (frozen)")
                return
        travel = abs(self._spool_m - self._setpoint_m) / self.limit_m
        if travel > p["following_error"]:
            self._deviation_since = self._deviation_since or t_ns
            if t_ns - self._deviation_since > p["following_error_s"] * 1e9:
                self._latch(
                    f"the spool does not follow: {100 * travel:.0f} % of the travel off "
                    f"for {p['following_error_s'] * 1e3:g} ms"
                )
                return
        else:
            self._deviation_since = None
        if p["oscillation_s"] > 0:
            force = self._areas[0] * cap - self._areas[1] * rod
            force_w, angle_w = self._watch
            n = max(force_w.counter.add(t_ns, force), angle_w.counter.add(t_ns, pend))
            if n >= SWINGS:
                self._latch(f"a sustained oscillation: {n} swings within {p['oscillation_s']:g} s")

    # --- arming: the CiA 408 state machine -----------------------------------------------
    def arm_blocker(self) -> str:
        """Why the valve may not be armed now (``""``: it may)."""
        lo, hi = self.params["arm_pressure_window_pa"]
        if self.finalized:
            return "the node was shut down (lifecycle finalized): restart it"
        if self.exposure and not self.params["arm_on_exposed_network"]:
            return (
                f"DDS is open to the network without DDS Security ({self.exposure}); use a "
                "loopback-only configuration (config/cyclonedds.xml) or set "
                "arm_on_exposed_network: true"
            )
        if self.bus is None or self._bus_error:
            return "no bus"
        if self.guard.latched:
            return f"latched: {self.guard.latched}"
        state = state_of(self._status)
        if state is not None and state.fault:
            return f"the valve reports {state.name}: reset it first (hydro estop --reset)"
        assert self.ctx is not None
        now = self.ctx.monotonic_ns()
        missing = [d for d in DEVICES if now - self._last_pdo.get(d, -(10**18)) > self.timeout_ns]
        if missing:
            return "devices not alive: " + ", ".join(missing)
        if self._pressures is None:
            return "no pressure sample yet"
        cap, rod = self._pressures
        if not (lo <= cap <= hi and lo <= rod <= hi):
            return f"pressures {cap:.3g} / {rod:.3g} Pa outside [{lo:g}, {hi:g}] Pa"
        return ""

    def request_arm(self, quiet: bool = False) -> bool:
        """One arm request: granted (the walk to ACTIVE starts; True) or refused (said,
        unless ``quiet``), never kept pending. Each answer goes on ``/diagnostics`` as the
        status :data:`~hydro_runtime.topics.ARM_ANSWER` (``hydro arm`` waits for it)."""
        assert self.ctx is not None
        with self._lock:
            if self.armed:
                self._answer_arm(m.OK, ARMED)
                return True
            if self.target == ValveState.ACTIVE:
                self._answer_arm(m.OK, ARM_GRANTED)
                return True
            self.arm_refused = self.arm_blocker()
            if self.arm_refused:
                if not quiet:  # arm_on_start asks every sample until it may: no answer each
                    self.ctx.log("warn", f"arm refused: {self.arm_refused}")
                    self._answer_arm(m.ERROR, f"refused: {self.arm_refused}")
                return False
            self.target = ValveState.ACTIVE
            self.ctx.log("info", "arming: the valve steps DISABLED -> HOLD -> ACTIVE")
            self._answer_arm(m.OK, ARM_GRANTED)
            return True

    def _answer_arm(self, level: int, text: str) -> None:
        assert self.ctx is not None
        self._pub_diag.publish(
            m.diagnostic_array(self.ctx.now_ns(), [(level, ARM_ANSWER, text, {})])
        )

    def on_guard_change(self) -> None:
        with self._lock:
            if self.guard.latched:
                self._disarm()

    def reset_cause(self) -> str:
        """What still stands in the way of a reset ("": nothing): no bus, a device silent
        or without a heartbeat (a latch released now would latch again at once)."""
        assert self.ctx is not None and self.master is not None
        if self.bus is None or self._bus_error:
            return f"no bus ({self._bus_error or 'closed'})"
        lost = self.master.silent(self.ctx.monotonic_ns(), self.hb_timeout_ns)
        if lost:
            return "heartbeat still lost: " + ", ".join(lost)
        if self._silent:
            return "still silent: " + ", ".join(sorted(self._silent))
        return ""

    def reset_requested(self) -> str:
        """A reset: refused while its cause is still reported (:meth:`reset_cause`); with
        the valve in a fault state, its own reset first (the control word's R rising); the
        latch is released once the valve reports it left the fault, and the reset refused
        if it stays there (its cause is still present). ``""``: released."""
        assert self.ctx is not None
        with self._lock:
            cause = self.reset_cause() if self.guard.latched else ""
            if cause:
                self.ctx.log("warn", f"reset refused: {cause}")
                self._report(m.ERROR, f"reset refused: {cause}")
                return f"refused: {cause}"
            state = state_of(self._status)
            if not self.guard.estop_held and state is not None and state.fault:
                self._reset_pending = True
                self._valve_reset_until = self.ctx.monotonic_ns() + 20 * self.period_ns
                return (
                    f"{UNDER_WAY}the valve resets its {state.name} first; the latch is "
                    "released once it leaves it (see /diagnostics)"
                )
        return super().reset_requested()

    # --- the managed-node interface (hydro_runtime.lifecycle) ----------------------------
    #: its bus and devices are configured at start: no configure or cleanup
    LIFECYCLE_TRANSITIONS = (ACTIVATE, DEACTIVATE, 6, 7)

    def lifecycle_state(self) -> int:
        """finalized after a shutdown; active while armed, activating while the valve walks
        to ACTIVE; inactive otherwise (disarmed, refused, latched)."""
        if self.finalized:
            return FINALIZED
        if self.armed:
            return ACTIVE
        return ACTIVATING if self.target == ValveState.ACTIVE else INACTIVE

    def lifecycle_transition(self, transition_id: int) -> str:
        """activate: one arm request (its refusal the answer); deactivate: disarm;
        shutdown: disarm for good."""
        assert self.ctx is not None
        if transition_id == ACTIVATE:
            return "" if self.request_arm() else self.arm_refused
        with self._lock:
            self._disarm()
            self.finalized = self.finalized or transition_id != DEACTIVATE
        what = "deactivated" if transition_id == DEACTIVATE else "shut down (finalized)"
        self.ctx.log("info", f"{what}: the valve is disabled")
        return ""

    def _valve_reset_done(self, now: int) -> None:
        """A valve reset under way: the valve left its fault (the latch is released), or it
        did not within 20 cycles (refused)."""
        assert self.ctx is not None
        state = state_of(self._status)
        if state is not None and not state.fault:
            self._valve_reset_until = None
            super().reset_requested()
        elif now > self._valve_reset_until:
            self._valve_reset_until = None
            name = state.name if state is not None else f"status 0x{self._status:04X}"
            self.ctx.log(
                "warn", f"reset refused: the valve still reports {name} (its cause is still there)"
            )
            self._report(m.ERROR, f"reset refused: the valve still reports {name}")

    def _control_word(self) -> int:
        """This cycle's control word: the next step towards the target state."""
        state = state_of(self._status)
        if self._reset_pending:
            self._reset_pending = False
            return control_word(ValveState.DISABLED, reset_fault=True)
        if self.target != ValveState.ACTIVE:
            return control_word(ValveState.DISABLED)
        if state == ValveState.ACTIVE:
            if not self.armed:
                self.armed = self.was_armed = True
                assert self.ctx is not None
                self.ctx.log("info", ARMED)
                self._answer_arm(m.OK, ARMED)
            return control_word(ValveState.ACTIVE)
        if state in (ValveState.HOLD, ValveState.ACTIVE):
            return control_word(ValveState.ACTIVE)
        return control_word(
            ValveState.HOLD if state == ValveState.DISABLED else ValveState.DISABLED
        )

    # --- the valve's setpoint PDO --------------------------------------------------------
    def on_command(self, taken: bool) -> None:
        assert self.ctx is not None
        with self._lock:
            if self._awaiting is not None:
                self._awaiting = None
            if not self._sent_this_cycle:
                self._send_setpoint()

    def on_stop(self) -> None:
        with self._lock:
            if not self._sent_this_cycle:
                self._send_setpoint()

    def _send_setpoint(self) -> None:
        assert self.ctx is not None and self.master is not None
        if self.bus is None:
            return
        link = self.master.links["valve"]
        assert link.rpdo is not None
        u = self.guard.output(self.ctx.monotonic_ns(), self.ctx.now_ns())
        ok = self.armed and not (self._silent or self._bus_error or self.guard.latched)
        if not ok:
            u = self.params["safe_spool_m"]
            if not self.armed:
                self.safe_cycles_disarmed += 1
        rate = self.params["max_spool_rate_m_s"]
        if rate > 0:
            step = rate / self.rate_hz
            u = min(max(u, self._setpoint_m - step), self._setpoint_m + step)
        self._setpoint_m = u
        if ok:  # in hydraulic terms: the servo's zero is the valve's null
            u += self.offsets.valve_null_m
        counts = spool_counts(u, self.limit_m)
        word = self._control_word()
        try:
            self.master.send(rpdo1_id(self.valve_id), link.rpdo.encode(word, counts))
            self.stats["frames_tx"] += 1
            self._sent_this_cycle = True
        except (can.CanError, OSError) as exc:
            self._fail(f"send failed: {exc}")

    # --- the cycle -----------------------------------------------------------------------
    def tick(self) -> None:
        assert self.ctx is not None
        now = self.ctx.monotonic_ns()
        if self._started_ns is None:
            self._started_ns = now
            self._next_heartbeat = now
        with self._lock:
            if self.bus is None:
                if self._bus_error and now >= self._next_reconnect:
                    self._reconnect()
                self._check(now)
                return
            assert self.master is not None
            if not self.master.listening:
                try:
                    while (frame := self.bus.recv(timeout=0.0)) is not None:
                        self.master.feed(frame, self._on_other)
                except (can.CanError, OSError) as exc:
                    self._fail(f"receive failed: {exc}")
                    return
            elif self.master.receive_error is not None:
                self._fail(f"receive failed: {self.master.receive_error}")
                return
            self._check(now)
            if now >= self._next_heartbeat:
                self._next_heartbeat += self.hb_period_ns
                try:
                    self.master.send_heartbeat()
                    self.stats["frames_tx"] += 1
                except (can.CanError, OSError) as exc:
                    self._fail(f"send failed: {exc}")
                    return
            if not self._sent_this_cycle:
                self._send_setpoint()  # the cycle's keep-alive, or the safe setpoint
            self._sent_this_cycle = False

    def _check(self, now: int) -> None:
        assert self.ctx is not None and self.master is not None
        self.watch_operator(now)
        grace = self._started_ns is not None and now - self._started_ns < 2 * self.timeout_ns
        silent = (
            set()
            if grace
            else {d for d in DEVICES if now - self._last_pdo.get(d, -(10**18)) > self.timeout_ns}
        )
        if now - getattr(self, "_last_error_frame", -(10**18)) <= self.timeout_ns:
            silent.add("bus (error frames)")
        self._silent = silent
        lost = [] if grace else self.master.silent(now, self.hb_timeout_ns)
        if lost and not self.guard.latched:
            self._latch("heartbeat lost: " + ", ".join(lost))
        rebooted = [k.name for k in self.master.links.values() if k.rebooted]
        if rebooted and not self.guard.latched:  # a power glitch: its SDO setup is gone
            self._latch(
                "rebooted (boot-up message), its configuration lost, restart the driver: "
                + ", ".join(rebooted)
            )
        if self.bus is not None:
            try:
                restarted = self.master.restart_preoperational(now, self.hb_period_ns)
            except (can.CanError, OSError) as exc:
                self._fail(f"send failed: {exc}")
                return
            if restarted:  # NMT start lost: its heartbeat says pre-operational
                self.stats["nmt_restarts"] += len(restarted)
                self.ctx.log("warn", "NMT start repeated: pre-operational " + ", ".join(restarted))
        while self.master.emcy[self.emcy_seen :]:
            ev = self.master.emcy[self.emcy_seen]
            self.emcy_seen += 1
            if ev.code & 0xFF00:  # not an error reset
                self._latch(str(ev))
                self._read_history(ev.role)
        if self._bus_error:
            why = f"bus error: {self._bus_error}"
        elif self._silent:
            why = "silent: " + ", ".join(sorted(self._silent)) + " -> valve safe"
        elif self.guard.latched:
            why = self.guard.latched
        elif not self.armed:
            why = (
                f"arming: {ValveState(state_of(self._status) or 0).name}"
                if self.target == ValveState.ACTIVE
                else f"disarmed ({self.arm_refused or 'waiting for `hydro arm`'})"
            )
        elif self.guard.last_rejected:
            why = self.guard.last_rejected
            self.guard.last_rejected = ""
        else:
            why = "ok"
        problem = bool(self._bus_error or self._silent or self.guard.latched)
        self._report(m.ERROR if problem else m.OK if why == "ok" else m.WARN, why)

    def _fail(self, why: str) -> None:
        assert self.ctx is not None
        why = _reason(why)
        if self._was_open:  # a bus that comes back resumes only after a reset
            self._latch(f"bus failed ({why})")
        self.stats["bus_errors"] += 1
        self._bus_error = why
        self._next_reconnect = self.ctx.monotonic_ns() + round(
            self.params["reconnect_period_s"] * 1e9
        )
        if self.master is not None:
            self.master.stop_listening()
        if self.bus is not None and not self._bus_given:
            try:
                self.bus.shutdown()
            except (can.CanError, OSError):
                pass
            self.bus = None

    def _open_bus(self) -> can.BusABC:
        """The bus the parameters name, recorded to the CAN log when there is one."""
        return self._recorded(open_bus(self.params))

    def _recorded(self, bus: can.BusABC) -> can.BusABC:
        """``bus`` with its frames recorded to the CAN log (``bus`` itself without one)."""
        if self.can_log is None:
            return bus
        assert self.ctx is not None
        return RecordedBus(bus, self.can_log, self.ctx.now_ns)

    def _reconnect(self) -> None:
        """Reopen the bus (the devices kept their configuration; the latch stays)."""
        assert self.master is not None
        self.stats["reconnects"] += 1
        try:
            self.bus = self._open_bus()
        except (can.CanError, OSError) as exc:
            self._fail(f"cannot open bus: {exc}")
            return
        self._bus_error = ""
        self.master.bus = self.bus
        self.master.network.bus = self.bus
        if self.params["rx_thread"]:
            self.master.listen(self._on_other, self._on_receive_error)

    def _report(self, level: int, why: str) -> None:
        with self._lock:  # the counters grow on the receive thread
            self._report_locked(level, why)

    def _report_locked(self, level: int, why: str) -> None:
        assert self.ctx is not None
        if why == self._last_diag:
            return
        self._last_diag = why
        if level == m.ERROR:
            self._last_problem = why
        values = {k: str(v) for k, v in self.stats.items()}
        values.update({f"rejected {k}": str(v) for k, v in self.rejected.items()})
        self._pub_diag.publish(
            m.diagnostic_array(self.ctx.now_ns(), [(level, "can_driver", why, values)])
        )

    def shutdown(self) -> None:
        """Every exit path: a last setpoint PDO with the valve DISABLED, then every device
        to pre-operational (its watchdogs rest), said on the console and /diagnostics."""
        with self._lock:
            self._disarm()
            if self.ctx is not None:
                if self.bus is not None and self.master is not None:
                    self._sent_this_cycle = False
                    self._send_setpoint()
                    try:
                        self.master.nmt(Nmt.ENTER_PREOPERATIONAL)
                    except (can.CanError, OSError):
                        pass
                    why = "stopped: valve disabled at its fail-safe spool"
                elif self._was_open:
                    why = (
                        f"stopped after the bus went away ({self._bus_error or 'closed'}): "
                        "the valve's own watchdogs hold it safe"
                    )
                else:
                    why = "stopped without a bus: the valve's own watchdogs hold it safe"
                self._report(m.WARN, why)
                self.ctx.log("info", why)
        if self.master is not None:
            self.master.stop_listening()
        if self.bus is not None and not self._bus_given:
            self.bus.shutdown()
        if self.can_log is not None:
            self.can_log.stop()  # every frame of the run, the last setpoint and NMT too

    def summary(self) -> dict[str, Any]:
        with self._lock:
            return self._summary()

    def _summary(self) -> dict[str, Any]:
        return {
            **dict(self.stats),
            "rejected_frames": dict(self.rejected),
            "dropped_commands": dict(self.guard.dropped),
            "malformed_commands": self.malformed,
            "valve_faults": self.valve_faults,
            "armed": self.was_armed,
            "last_problem": self._last_problem,
            "safe_cycles": self.guard.safe_cycles,
            "safe_cycles_disarmed": self.safe_cycles_disarmed,
            **self.side_summary(),
            "late_fraction": self.late / max(1, self.stats["samples"] - 1),
            "plant_ticks": self.stats["samples"],
            **(self.can_log.summary() if self.can_log is not None else {}),
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_can_driver can_driver`` / ``can_driver`` console script."""
    from hydro_runtime.entry import run_node

    return run_node(CanDriverNode, argv)
