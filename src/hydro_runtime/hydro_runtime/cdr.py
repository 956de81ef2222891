"""Fast plain-CDR (XCDR1, little endian) encoders for the graph's fixed message shapes.

The recorder serializes every control message at 1 kHz; the generic ``rosbags`` serializer
costs about 3 us a message, these about 1 us. Each encoder is checked byte for byte against
``rosbags`` in ``test/hydro_runtime/test_cdr.py``, and :func:`encoder_for` falls back to
``rosbags`` for every other type; :func:`decoder_for` is the reverse (used by the DDS
transport, where every node decodes every sample it receives).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

from .messages import (
    JointState,
    Vector3,
    Wrench,
    WrenchStamped,
    deserialize,
    fluid_pressure,
    header,
    serialize,
    typestore,
)

__all__ = ["decoder_for", "delivering", "encoder_for", "opens_with_stamp", "stamp_of"]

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
    """A function ``msg -> CDR bytes`` for ``msgtype``; rosbags' code for other types is
    generated here, not at the first message (tens of ms: a real-time node's first tick)."""
    fast = _FAST.get(msgtype)
    if fast is not None:
        return fast
    typestore().get_msgdef(msgtype)
    return lambda msg: serialize(msg, msgtype)


# --- decoding -------------------------------------------------------------------------------
def _read_header(data: bytes) -> tuple[int, str, int]:
    """Stamp [ns], frame id and the offset after the header (offsets include the 4-byte
    encapsulation; CDR alignment is relative to the byte after it)."""
    sec, nsec, n = struct.unpack_from("<iII", data, 4)
    frame = data[16 : 16 + n - 1].decode()
    return sec * 1_000_000_000 + nsec, frame, 16 + n


def _align(pos: int, n: int) -> int:
    return pos + (-(pos - 4) % n)


def _fluid_pressure_from(data: bytes) -> Any:
    t, frame, pos = _read_header(data)
    p, var = _DD.unpack_from(data, _align(pos, 8))
    return fluid_pressure(t, frame, p, var)


def _wrench_stamped_from(data: bytes) -> Any:
    t, frame, pos = _read_header(data)
    fx, fy, fz, tx, ty, tz = _D6.unpack_from(data, _align(pos, 8))
    return WrenchStamped(
        header=header(t, frame),
        wrench=Wrench(force=Vector3(x=fx, y=fy, z=fz), torque=Vector3(x=tx, y=ty, z=tz)),
    )


def _joint_state_from(data: bytes) -> Any:
    t, frame, pos = _read_header(data)
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    pos += 4
    names = []
    for _ in range(count):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(data, pos)
        names.append(data[pos + 4 : pos + 3 + n].decode())
        pos += 4 + n
    seqs = []
    for _ in range(3):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(data, pos)
        pos += 4
        if n:
            pos = _align(pos, 8)
            seqs.append(np.frombuffer(data, dtype="<f8", count=n, offset=pos).copy())
            pos += 8 * n
        else:
            seqs.append(np.zeros(0))
    return JointState(
        header=header(t, frame), name=names, position=seqs[0], velocity=seqs[1], effort=seqs[2]
    )


_FAST_DECODE: dict[str, Callable[[bytes], Any]] = {
    "sensor_msgs/msg/FluidPressure": _fluid_pressure_from,
    "geometry_msgs/msg/WrenchStamped": _wrench_stamped_from,
    "sensor_msgs/msg/JointState": _joint_state_from,
}


def decoder_for(msgtype: str) -> Callable[[bytes], Any]:
    """A function ``CDR bytes -> message`` for ``msgtype`` (rosbags for other types)."""
    fast = _FAST_DECODE.get(msgtype)
    if fast is not None:
        return fast
    typestore().get_msgdef(msgtype)  # generated now, not at the first message
    return lambda data: deserialize(data, msgtype)


def delivering(
    msgtype: str, callback: Callable[[Any], None], on_malformed: Callable[[Exception], None]
) -> Callable[[bytes], None]:
    """``CDR bytes -> callback(message)``; bytes that do not decode as ``msgtype`` (a
    malformed or truncated sample) go to ``on_malformed`` instead, never raise. An error
    in ``callback`` itself is not a malformed sample and propagates."""
    decode = decoder_for(msgtype)

    def deliver(data: bytes) -> None:
        try:
            msg = decode(data)
        except Exception as exc:  # any decode failure: the bytes are not a msgtype
            on_malformed(exc)
            return
        callback(msg)

    return deliver


@lru_cache(maxsize=64)
def opens_with_stamp(msgtype: str) -> bool:
    """True when ``msgtype``'s first field is a header or a time: its CDR bytes then open
    with the stamp (:func:`stamp_of`)."""
    from .messages import msgdef

    fields = msgdef(msgtype).split()
    return bool(fields) and fields[0] in ("std_msgs/Header", "builtin_interfaces/Time")


def stamp_of(data: bytes | memoryview) -> int:
    """The stamp [ns] the CDR bytes of a message that :func:`opens_with_stamp` open with."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)
