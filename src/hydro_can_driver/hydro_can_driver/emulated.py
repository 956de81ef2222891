"""The emulated CANopen devices: NMT slaves with an SDO server on their EDS (``canopen``'s
LocalNode), heartbeats, TPDOs on their event timer, EMCY; the valve with the CiA 408 device
state machine, the setpoint PDO's deadline, the heartbeat consumer and the fault reaction.

Everything runs from the emulator's tick (:meth:`EmulatedDevice.tick`) on its clock, so
lockstep runs are deterministic; the devices act on what the driver wrote into their object
dictionaries over SDO, as real ones do, and on nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from .cia import (
    CW_ACTIVE,
    CW_DISABLED,
    CW_HOLD,
    CW_RESET_FAULT,
    EMCY_HEARTBEAT,
    EMCY_RESET,
    EMCY_RPDO_TIMEOUT,
    NMT_BOOTUP,
    NMT_OPERATIONAL,
    NMT_PREOPERATIONAL,
    NMT_STOPPED,
    SPOOL_FULL_SCALE,
    SW_CONTROL_DEVIATION,
    Nmt,
    ValveState,
    emcy_id,
    heartbeat_id,
)
from .pdo import PdoCodec

__all__ = ["EmulatedDevice", "EmulatedValve"]

MS = 1_000_000
#: the smallest consumer heartbeat time [ms] the emulated valve accepts (it checks once a
#: millisecond): a smaller one is stored as this, and the driver's read-back names it
MIN_CONSUMER_MS = 2
#: SDO abort: value of parameter written too high
_ABORT_TOO_HIGH = 0x06090031


class EmulatedDevice:
    """One CANopen slave on ``network``; ``send(cob_id, data)`` puts a frame on the bus."""

    def __init__(
        self,
        role: str,
        node_id: int,
        eds: Path,
        network: canopen.Network,
        send: Callable[[int, bytes], None],
    ) -> None:
        self.role = role
        self.node_id = node_id
        self.node = canopen.LocalNode(node_id, canopen.import_od(str(eds), node_id))
        network.add_node(self.node)
        # NMT and the heartbeat are this class's, on the emulator's clock: canopen's
        # LocalNode would send no boot-up on a reset and beat from a thread of its own
        network.unsubscribe(0, self.node.nmt.on_command)
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        store = self.node.set_data

        def set_data(index: int, subindex: int, data: bytes, check_writable: bool = False) -> None:
            self.check_write(index, subindex, int.from_bytes(data, "little"))  # may abort
            store(index, subindex, data, check_writable)
            self.written(index, subindex)

        self.node.set_data = set_data  # the SDO server's writes pass through it
        network.subscribe(0, self._on_nmt)
        self._send = send
        self.nmt_state = NMT_BOOTUP
        self._next_heartbeat = 0
        self._next_tpdo = 0
        self._tpdo: PdoCodec | None = None
        self.silent = False  # fault injection: sends nothing
        self.beating = True  # fault injection (False): no heartbeat, the rest goes on
        self.frames_tx = 0
        self.tpdo_tx = 0
        self._boot_due = True

    # --- the object dictionary -----------------------------------------------------------
    def _var(self, index: int, subindex: int = 0) -> ODVariable:
        obj = self.node.object_dictionary[index]
        var = obj if isinstance(obj, ODVariable) else obj[subindex]
        assert isinstance(var, ODVariable)
        return var

    def get(self, index: int, subindex: int = 0) -> int:
        """An object's raw value (what the driver wrote, else the EDS default)."""
        return int(self._var(index, subindex).decode_raw(self.node.get_data(index, subindex)))

    def set(self, index: int, subindex: int, value: int) -> None:
        """Set an object's raw value from the device's side (measurements, status)."""
        self.node.data_store.setdefault(index, {})[subindex] = self._var(
            index, subindex
        ).encode_raw(value)

    def check_write(self, index: int, subindex: int, value: int) -> None:
        """A device's own limits on a value about to be written (raise
        ``SdoAbortedError`` to refuse it)."""

    def written(self, index: int, subindex: int) -> None:
        """After an SDO write: a changed TPDO mapping or cycle takes effect at once."""
        if index in (0x1800, 0x1A00):
            self._tpdo = None

    # --- NMT -----------------------------------------------------------------------------
    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del can_id, timestamp
        if len(data) != 2 or data[1] not in (0, self.node_id):
            return
        cmd = data[0]
        if cmd == Nmt.START:
            self.nmt_state = NMT_OPERATIONAL
        elif cmd == Nmt.STOP:
            self.nmt_state = NMT_STOPPED
        elif cmd == Nmt.ENTER_PREOPERATIONAL:
            self.nmt_state = NMT_PREOPERATIONAL
        elif cmd in (Nmt.RESET_COMMUNICATION, Nmt.RESET_NODE):
            for index in list(self.node.data_store):
                if cmd == Nmt.RESET_NODE or 0x1000 <= index < 0x2000:
                    del self.node.data_store[index]  # back to the EDS defaults
            self._tpdo = None
            self.nmt_state = NMT_BOOTUP
            self._boot_due = True
            self.on_reset()

    def on_reset(self) -> None:
        """A device's own state after a reset."""

    @property
    def operational(self) -> bool:
        return self.nmt_state == NMT_OPERATIONAL

    def retime(self, now_ns: int) -> None:
        """Start the device's timers anew on another clock (lockstep after its bring-up)."""
        self._next_heartbeat = self._next_tpdo = now_ns

    # --- the cycle -----------------------------------------------------------------------
    def emit(self, cob_id: int, data: bytes) -> None:
        """Send a frame unless the device is silenced."""
        if not self.silent:
            self._send(cob_id, data)
            self.frames_tx += 1

    def tick(self, now_ns: int, pdo: bool = True) -> None:
        """Boot-up after a reset, the heartbeat, and (``pdo``) TPDO1 on its event timer."""
        if self._boot_due:
            self._boot_due = False
            self.emit(heartbeat_id(self.node_id), bytes([NMT_BOOTUP]))
            self.nmt_state = NMT_PREOPERATIONAL
            self._next_heartbeat = now_ns
        period_ms = self.get(0x1017)
        if period_ms and now_ns >= self._next_heartbeat:
            if self.beating:
                self.emit(heartbeat_id(self.node_id), bytes([self.nmt_state]))
            self._next_heartbeat = now_ns + period_ms * MS
        cob = self.get(0x1800, 1)
        timer_ms = self.get(0x1800, 5)
        # on the cycle's grid: a tick up to half a cycle early (after a late one) sends too
        half = timer_ms * MS // 2
        due = pdo and self.operational and timer_ms and now_ns >= self._next_tpdo - half
        if due and not cob & 0x8000_0000:
            if self._tpdo is None:
                n = self.get(0x1A00, 0)
                words = [self.get(0x1A00, i) for i in range(1, n + 1)]
                self._tpdo = PdoCodec.from_words(self.node.object_dictionary, words)
            values = [self.get(o.index, o.subindex) for o in self._tpdo.objects]
            self.emit(cob & 0x7FF, self._tpdo.encode(*values))
            self.tpdo_tx += 0 if self.silent else 1
            self._next_tpdo = max(self._next_tpdo + timer_ms * MS, now_ns - half)

    def emcy(self, code: int, register: int) -> None:
        """An emergency message, its code kept in the pre-defined error field 0x1003."""
        self.emit(emcy_id(self.node_id), code.to_bytes(2, "little") + bytes([register]) + bytes(5))
        if code == EMCY_RESET:
            return
        try:
            history = [self.get(0x1003, i) for i in range(1, self.get(0x1003, 0) + 1)]
            depth = len(self.node.object_dictionary[0x1003]) - 1
        except KeyError:
            return
        history = [code, *history][:depth]
        for i, c in enumerate(history, 1):
            self.set(0x1003, i, c)
        self.set(0x1003, 0, len(history))


class EmulatedValve(EmulatedDevice):
    """A CiA 408 servo valve: the device state machine driven by RPDO1's control word, the
    setpoint deadline (0x1400:5) and the heartbeat consumer (0x1016) with the configured
    fault reaction (0x2830), the spool setpoint the plant receives, TPDO1 status and spool."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.state = ValveState.INIT
        self._rpdo: PdoCodec | None = None
        self._control = 0
        self._setpoint = 0
        self._last_rpdo_ns: int | None = None
        self._producer_ns: int | None = None  # the watched heartbeat's last arrival
        self.fault = ""  # why the valve is in a fault state
        self.cause_active = False  # the fault's cause is still there
        self.faults = 0
        self.injected: int | None = None  # fault injection: an EMCY code held active
        self._subscribed: set[int] = set()
        self._rpdo_pending = False  # a setpoint PDO came since the last update
        self._deviation_since: int | None = None
        self.network = self.node.network

    def retime(self, now_ns: int) -> None:
        super().retime(now_ns)
        self._last_rpdo_ns = self._producer_ns = None  # watched anew on this clock

    def on_reset(self) -> None:
        self._rpdo = None
        self._last_rpdo_ns = None
        self._producer_ns = None
        for cob in self._subscribed:
            self.network.unsubscribe(cob, self._on_rpdo)
        self._subscribed.clear()
        if not self.state.fault:
            self.state = ValveState.INIT

    def check_write(self, index: int, subindex: int, value: int) -> None:
        if (index, subindex) == (0x1400, 5) and value > 60_000:
            raise SdoAbortedError(_ABORT_TOO_HIGH)

    def written(self, index: int, subindex: int) -> None:
        super().written(index, subindex)
        if (index, subindex) == (0x1016, 1):
            value = self.get(0x1016, 1)
            if 0 < value & 0xFFFF < MIN_CONSUMER_MS:  # it watches once a millisecond
                self.set(0x1016, 1, (value & 0xFFFF0000) | MIN_CONSUMER_MS)
        if index in (0x1400, 0x1600):
            self._rpdo = None

    # --- inputs --------------------------------------------------------------------------
    def _rpdo_codec(self) -> PdoCodec | None:
        cob = self.get(0x1400, 1)
        if cob & 0x8000_0000:
            return None
        if self._rpdo is None:
            n = self.get(0x1600, 0)
            words = [self.get(0x1600, i) for i in range(1, n + 1)]
            self._rpdo = PdoCodec.from_words(self.node.object_dictionary, words)
            if cob & 0x7FF not in self._subscribed:
                self.network.subscribe(cob & 0x7FF, self._on_rpdo)
                self._subscribed.add(cob & 0x7FF)
        return self._rpdo

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del timestamp
        codec = self._rpdo
        if not self.operational or codec is None or can_id != self.get(0x1400, 1) & 0x7FF:
            return
        try:
            values = codec.decode(bytes(data))
        except Exception:
            return  # a frame of the wrong length is not a setpoint
        for obj, raw in zip(codec.objects, values, strict=True):
            if (obj.index, obj.subindex) == (0x6040, 0):
                self._command(int(raw))
            elif (obj.index, obj.subindex) == (0x6300, 0):
                self._setpoint = int(raw)
        self._rpdo_pending = True

    def producer_heartbeat(self, node_id: int, now_ns: int) -> None:
        """A heartbeat of ``node_id`` arrived (the emulator feeds them in)."""
        watched = self.get(0x1016, 1)
        if watched and (watched >> 16) & 0x7F == node_id:
            self._producer_ns = now_ns

    def _command(self, word: int) -> None:
        """The DSM's control-word transitions (CiA 408)."""
        rising_reset = bool(word & CW_RESET_FAULT and not self._control & CW_RESET_FAULT)
        self._control = word
        if self.state.fault:
            if rising_reset and not self.cause_active and self.injected is None:
                self.state = (
                    ValveState.HOLD if self.state == ValveState.FAULT_HOLD else ValveState.DISABLED
                )
                self.fault = ""
                self.set(0x1001, 0, 0)
                self.emcy(EMCY_RESET, 0)
            return
        if word & CW_DISABLED and word & CW_HOLD and word & CW_ACTIVE:
            self.state = ValveState.ACTIVE
        elif word & CW_DISABLED and word & CW_HOLD:
            self.state = ValveState.HOLD
        elif word & CW_DISABLED:
            self.state = ValveState.DISABLED
        else:
            self.state = ValveState.INIT

    # --- faults --------------------------------------------------------------------------
    def trip(self, code: int, why: str, register: int = 0x11) -> None:
        """A fault the valve detects: EMCY, error history, then its fault reaction."""
        self.cause_active = True
        if self.state.fault:
            return
        self.faults += 1
        self.fault = why
        self.set(0x1001, 0, register)
        self.emcy(code, register)
        self.state = ValveState.FAULT_REACTION
        reaction = self.get(0x2830)
        if reaction == 2:
            self.state = ValveState.FAULT_HOLD
        else:  # 1, and what a valve does without a configured reaction
            self.state = ValveState.FAULT_DISABLED

    def _watch(self, now_ns: int) -> None:
        """The setpoint deadline and the heartbeat consumer, while operational."""
        if not self.operational:
            return
        causes = []
        deadline_ms = self.get(0x1400, 5)
        if deadline_ms and self._last_rpdo_ns is not None:
            if now_ns - self._last_rpdo_ns > deadline_ms * MS:
                causes.append((EMCY_RPDO_TIMEOUT, f"no setpoint PDO for {deadline_ms} ms"))
        watched = self.get(0x1016, 1)
        if watched & 0xFFFF and self._producer_ns is not None:
            if now_ns - self._producer_ns > (watched & 0xFFFF) * MS:
                node = (watched >> 16) & 0x7F
                causes.append((EMCY_HEARTBEAT, f"node {node}'s heartbeat lost"))
        if self.injected is not None:
            causes.append((self.injected, f"fault 0x{self.injected:04X} (injected)"))
        if causes:
            code, why = causes[0]
            self.trip(code, why, 0x11 if code != self.injected else 0x01)
        else:
            self.cause_active = False

    # --- the cycle -----------------------------------------------------------------------
    def spool_setpoint(self) -> int:
        """The spool setpoint [counts] the valve's electronics follow now."""
        if self.state == ValveState.ACTIVE:
            return self._setpoint
        if self.state in (ValveState.HOLD, ValveState.FAULT_HOLD):
            return self.get(0x6314)
        return self.get(0x2840)  # the hydraulic fail-safe position

    def update(self, now_ns: int) -> None:
        """The cycle's watchdogs (setpoint deadline, heartbeat consumer) and their faults."""
        self._rpdo_codec()
        if self._rpdo_pending:
            self._last_rpdo_ns = now_ns
            self._rpdo_pending = False
        self._watch(now_ns)
        self._now_ns = now_ns

    def report(self, spool_actual: int) -> None:
        """The measured spool [counts] and the status word for TPDO1; the control
        deviation bit after 50 ms more than 30 % of the travel off."""
        now = getattr(self, "_now_ns", 0)
        off = abs(self.spool_setpoint() - spool_actual) > 0.3 * SPOOL_FULL_SCALE
        if off and self.state == ValveState.ACTIVE:
            self._deviation_since = self._deviation_since if self._deviation_since else now
        else:
            self._deviation_since = None
        deviation = self._deviation_since is not None and now - self._deviation_since > 50 * MS
        self.set(0x6041, 0, int(self.state) | (SW_CONTROL_DEVIATION if deviation else 0))
        self.set(0x6301, 0, spool_actual)
        self.set(0x6351, 0, max(-32767, min(32767, self.spool_setpoint() - spool_actual)))
