"""The rig's CAN database (``config/rig.dbc``, read with cantools) and frame validation.

Every received frame is checked before anything is published: known id, the length the DBC
gives, every signal inside its DBC range. Frames that fail are counted by reason.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database

from hydro_runtime.config_paths import find_config

__all__ = ["SPOOL_FULL_SCALE", "FrameCodec", "default_dbc_path"]

SPOOL_FULL_SCALE = 16384  # CiA 408: +-16384 counts = +-100 % of the spool travel


def default_dbc_path() -> Path:
    """``config/rig.dbc`` of the repo, or of the installed ``hydro_bringup`` share."""
    return find_config("rig.dbc")


@cache
def _load(path: str) -> Database:
    return cantools.database.load_file(path)


@dataclass
class Decoded:
    """A valid frame: message name and physical signal values."""

    name: str
    values: dict[str, float]


class FrameCodec:
    """Encode the driver's frames and validate and decode the devices' frames."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        self.path = Path(dbc_path) if dbc_path else default_dbc_path()
        self.db = _load(str(self.path))
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._ranges = {
            m.frame_id: {s.name: (s.minimum, s.maximum) for s in m.signals}
            for m in self.db.messages
        }
        self.rejected: Counter[str] = Counter()

    def frame_id(self, name: str) -> int:
        """Arbitration id of message ``name``."""
        return int(self.db.get_message_by_name(name).frame_id)

    def encode(self, name: str, values: dict[str, Any]) -> bytes:
        """Data bytes of message ``name`` (cantools checks the ranges)."""
        return bytes(self.db.encode_message(name, values))

    def encode_setpoint(
        self, spool_m: float, limit_m: float, counter: int, enable: bool = True
    ) -> bytes:
        """CiA 408 setpoint for a spool position [m] (+-limit = +-100 %); ``enable`` false
        disables the valve's control (the valve electronics hold it at their safe spool)."""
        pct = max(-100.0, min(100.0, 100.0 * spool_m / limit_m))
        return self.encode(
            "ValveSetpoint",
            {"Setpoint": pct, "Enable": int(enable), "Counter": counter % 256},
        )

    def decode(self, frame_id: int, data: bytes | bytearray) -> Decoded | None:
        """Validated physical values, or ``None`` (and a count in :attr:`rejected`)."""
        msg = self._by_id.get(frame_id)
        if msg is None:
            self.rejected["unknown id"] += 1
            return None
        if len(data) != msg.length:
            self.rejected[f"{msg.name}: wrong length {len(data)} (DBC {msg.length})"] += 1
            return None
        values = msg.decode(bytes(data), decode_choices=False)
        for sig, value in values.items():
            lo, hi = self._ranges[frame_id][sig]
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                self.rejected[f"{msg.name}.{sig}: {value:g} outside [{lo:g}, {hi:g}]"] += 1
                return None
        return Decoded(msg.name, {k: float(v) for k, v in values.items()})
