"""Fast plain-CDR (XCDR1, little endian) encoders for the graph's fixed message shapes.

The recorder serializes every control message at 1 kHz; the generic ``rosbags`` serializer
costs about 3 us a message, these about 1 us. Each encoder is checked byte for byte against
``rosbags`` in ``test/hydro_runtime/test_cdr.py``, and :func:`encoder_for` falls back to
``rosbags`` for every other type.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

from .messages import serialize

__all__ = ["encoder_for"]

_ENCAP = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_DD = struct.Struct("<dd")
_D6 = struct.Struct("<6d")


def _pad_to(n: int, align: int) -> int:
    return -n % align


@lru_cache(maxsize=256)
def _frame(frame_id: str, align: int) -> bytes:
    """``frame_id`` as a CDR string after the 8-byte stamp, padded to ``align``."""
    raw = frame_id.encode()
    out = _U32.pack(len(raw) + 1) + raw + b"\0"
    return out + b"\0" * _pad_to(8 + len(out), align)


def _fluid_pressure(msg: Any) -> bytes:
    h = msg.header
    return b"".join(
        (
            _ENCAP,
            _STAMP.pack(h.stamp.sec, h.stamp.nanosec),
            _frame(h.frame_id, 8),
            _DD.pack(msg.fluid_pressure, msg.variance),
        )
    )


def _wrench_stamped(msg: Any) -> bytes:
    h = msg.header
    f, t = msg.wrench.force, msg.wrench.torque
    return b"".join(
        (
            _ENCAP,
            _STAMP.pack(h.stamp.sec, h.stamp.nanosec),
            _frame(h.frame_id, 8),
            _D6.pack(f.x, f.y, f.z, t.x, t.y, t.z),
        )
    )


@lru_cache(maxsize=256)
def _js_prefix(frame_id: str, names: tuple[str, ...]) -> bytes:
    """Frame id and the name sequence of a JointState, after the stamp."""
    out = bytearray(_frame(frame_id, 4))
    out += _U32.pack(len(names))
    for name in names:
        out += b"\0" * _pad_to(8 + len(out), 4)
        raw = name.encode()
        out += _U32.pack(len(raw) + 1) + raw + b"\0"
    return bytes(out)


def _doubles(pos: int, values: Any) -> bytes:
    """A float64 sequence starting at offset ``pos`` (after the encapsulation)."""
    out = b"\0" * _pad_to(pos, 4) + _U32.pack(len(values))
    n = len(values)
    if n:
        data = np.asarray(values, dtype="<f8").tobytes()
        out += b"\0" * _pad_to(pos + len(out), 8) + data
    return out


def _joint_state(msg: Any) -> bytes:
    h = msg.header
    parts = [_STAMP.pack(h.stamp.sec, h.stamp.nanosec), _js_prefix(h.frame_id, tuple(msg.name))]
    pos = 8 + len(parts[1])
    for seq in (msg.position, msg.velocity, msg.effort):
        block = _doubles(pos, seq)
        parts.append(block)
        pos += len(block)
    return _ENCAP + b"".join(parts)


_FAST: dict[str, Callable[[Any], bytes]] = {
    "sensor_msgs/msg/FluidPressure": _fluid_pressure,
    "geometry_msgs/msg/WrenchStamped": _wrench_stamped,
    "sensor_msgs/msg/JointState": _joint_state,
}


def encoder_for(msgtype: str) -> Callable[[Any], bytes]:
    """A function ``msg -> CDR bytes`` for ``msgtype``."""
    fast = _FAST.get(msgtype)
    if fast is not None:
        return fast
    return lambda msg: serialize(msg, msgtype)
