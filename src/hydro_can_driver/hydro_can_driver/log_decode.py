"""CAN frames told in the rig's terms: the CANopen service of each COB-ID (CiA 301 NMT,
SYNC, EMCY, PDO, SDO, heartbeat) and the signals of the rig's database (``config/rig.dbc``,
decoded by cantools), for ``hydro can decode`` and for anyone reading a CAN log of a run.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from canopen.emcy import EmcyError
from canopen.nmt import NMT_STATES
from canopen.sdo import constants as sdo
from canopen.sdo.exceptions import SdoAbortedError

from .cia import Nmt, ValveState, control_word, state_of

__all__ = ["DecodedFrame", "decode_frame", "decode_log", "service_of"]

_NMT_NAMES = {int(c): c.name.replace("_", " ").lower() for c in Nmt}
#: the states a control word asks for (INIT: none of D, H, M)
_ASKED = (ValveState.INIT, ValveState.DISABLED, ValveState.HOLD, ValveState.ACTIVE)
#: the CiA 301 pre-defined connection set: function code (bits 7-10) -> service
_FUNCTIONS = {
    0x1: "EMCY",  # 0x080 alone is SYNC
    0x3: "TPDO1", 0x4: "RPDO1", 0x5: "TPDO2", 0x6: "RPDO2",
    0x7: "TPDO3", 0x8: "RPDO3", 0x9: "TPDO4", 0xA: "RPDO4",
    0xB: "SDO response", 0xC: "SDO request", 0xE: "heartbeat",
}  # fmt: skip


@dataclass(frozen=True)
class DecodedFrame:
    """One frame: when [s, the log's clock], which way, what it is, what it says."""

    t_s: float
    rx: bool
    can_id: int
    service: str
    node_id: int | None
    text: str
    message: str = ""  # the database's message name, when it has the frame
    signals: dict[str, Any] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)

    def line(self, t0_s: float = 0.0) -> str:
        """The frame as one line of text, its time from ``t0_s``."""
        node = f"node {self.node_id}" if self.node_id is not None else ""
        sig = " ".join(
            f"{k}={_fmt(v)}" + (f" {self.units[k]}" if self.units.get(k) else "")
            for k, v in self.signals.items()
        )
        return (
            f"{self.t_s - t0_s:12.6f}  {'Rx' if self.rx else 'Tx'}  0x{self.can_id:03X}  "
            f"{self.service:<12} {node:<7}  {self.text}" + (f"  [{sig}]" if sig else "")
        ).rstrip()


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def service_of(can_id: int) -> tuple[str, int | None]:
    """The CANopen service of a standard COB-ID and the node it names (None: broadcast)."""
    if can_id == 0x000:
        return "NMT", None
    if can_id == 0x080:
        return "SYNC", None
    if can_id == 0x100:
        return "TIME", None
    function, node = can_id >> 7, can_id & 0x7F
    name = _FUNCTIONS.get(function)
    if name is None or node == 0:
        return "other", None
    return name, node


def _sdo_text(service: str, data: bytes) -> str:
    if len(data) < 4:
        return f"SDO frame of {len(data)} bytes"
    cmd, index, sub = data[0], int.from_bytes(data[1:3], "little"), data[3]
    where = f"0x{index:04X}:{sub:02X}"
    spec = cmd & 0xE0
    if spec == sdo.REQUEST_ABORTED:  # the same specifier both ways
        code = int.from_bytes(data[4:8], "little")
        why = SdoAbortedError.CODES.get(code, "unknown abort code")
        return f"abort {where}: 0x{code:08X} {why}"
    expedited = cmd & sdo.EXPEDITED and cmd & sdo.SIZE_SPECIFIED
    size = 4 - ((cmd >> 2) & 0x3) if expedited else None
    value = f" = 0x{int.from_bytes(data[4 : 4 + size], 'little'):0{2 * size}X}" if size else ""
    if service == "SDO request":
        if spec == sdo.REQUEST_DOWNLOAD:
            return f"write {where}{value}"
        if spec == sdo.REQUEST_UPLOAD:
            return f"read {where}"
    else:
        if spec == sdo.RESPONSE_DOWNLOAD:
            return f"write {where} done"
        if spec == sdo.RESPONSE_UPLOAD:
            return f"read {where}{value}"
    return f"segment or block transfer (command 0x{cmd:02X})"


def _text(service: str, node: int | None, data: bytes, signals: dict[str, Any]) -> str:
    if service == "NMT" and len(data) == 2:
        target = f"node {data[1]}" if data[1] else "all nodes"
        return f"{_NMT_NAMES.get(data[0], f'command 0x{data[0]:02X}')} {target}"
    if service == "heartbeat" and data:
        state = data[0] & 0x7F
        return "boot-up" if state == 0 else NMT_STATES.get(state, f"state 0x{state:02X}")
    if service == "EMCY" and len(data) == 8:
        err = EmcyError(int.from_bytes(data[0:2], "little"), data[2], bytes(data[3:8]), 0.0)
        return f"0x{err.code:04X} {err.get_desc() or 'device specific'} (register 0x{data[2]:02X})"
    if service.startswith("SDO"):
        return _sdo_text(service, data)
    if "StatusWord" in signals:
        state = state_of(int(signals["StatusWord"]))
        return f"valve {state.name if state is not None else 'in no DSM state'}"
    if "ControlWord" in signals:
        word = int(signals["ControlWord"]) & 0x7  # D H M, without the fault reset R
        target = next((s.name for s in _ASKED if control_word(s) == word), "")
        return f"control word asks {target or f'0x{word:X}'}"
    return "" if signals else data.hex(" ")


def decode_frame(frame: can.Message, db: Any = None) -> DecodedFrame:
    """``frame`` told as its CANopen service, with the signals of ``db`` (a cantools
    database) where it has the frame."""
    data = bytes(frame.data)
    if frame.is_error_frame:
        return DecodedFrame(frame.timestamp, frame.is_rx, frame.arbitration_id, "error frame",
                            None, data.hex(" "))  # fmt: skip
    if frame.is_extended_id or frame.is_remote_frame:
        kind = "extended" if frame.is_extended_id else "remote"
        return DecodedFrame(frame.timestamp, frame.is_rx, frame.arbitration_id, f"{kind} frame",
                            None, data.hex(" "))  # fmt: skip
    service, node = service_of(frame.arbitration_id)
    name, signals, units = "", {}, {}
    if db is not None:
        try:
            msg = db.get_message_by_frame_id(frame.arbitration_id)
        except KeyError:
            msg = None
        if msg is not None:
            name = msg.name
            try:
                signals = dict(msg.decode(data, decode_choices=False))
            except Exception:  # a frame the database does not fit (wrong length)
                signals = {}
            units = {sig.name: sig.unit or "" for sig in msg.signals}
    text = _text(service, node, data, signals) or name
    return DecodedFrame(frame.timestamp, frame.is_rx, frame.arbitration_id, service, node, text,
                        name, signals, units)  # fmt: skip


def decode_log(path: str | Path, db: Any = None) -> Iterator[DecodedFrame]:
    """Every frame of a CAN log (any format python-can reads, by suffix), decoded."""
    with can.LogReader(str(path)) as reader:
        for frame in reader:
            yield decode_frame(frame, db)
