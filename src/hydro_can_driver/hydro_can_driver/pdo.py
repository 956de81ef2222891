"""PDO codecs compiled from a PDO mapping: one ``struct`` per PDO, for the 1 kHz path.

A mapping entry (CiA 301: ``0xIIIISSLL``, object index, sub-index and length in bits) names
an object of the device's object dictionary; its data type there gives the field's format.
The same codec serves the CAN driver (built from the mapping it wrote and read back over
SDO) and the emulated devices (built from what the driver wrote into their dictionary).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from canopen.objectdictionary import ObjectDictionary, ODVariable, datatypes

__all__ = ["MappedObject", "PdoCodec", "mapping_words", "od_variable", "pack_mapping"]

#: CANopen data type -> struct format character (little endian)
_FORMATS = {
    datatypes.INTEGER8: "b",
    datatypes.INTEGER16: "h",
    datatypes.INTEGER32: "i",
    datatypes.UNSIGNED8: "B",
    datatypes.UNSIGNED16: "H",
    datatypes.UNSIGNED32: "I",
    datatypes.REAL32: "f",
}


def pack_mapping(index: int, subindex: int, bits: int) -> int:
    """The mapping entry ``0xIIIISSLL`` of one object."""
    return (index << 16) | (subindex << 8) | bits


@dataclass(frozen=True)
class MappedObject:
    """One object a PDO carries."""

    index: int
    subindex: int
    bits: int
    fmt: str
    name: str


def od_variable(od: ObjectDictionary, index: int, subindex: int) -> ODVariable:
    """The variable ``index:subindex`` of ``od`` (a plain variable ignores ``subindex``)."""
    obj = od[index]
    var = obj if isinstance(obj, ODVariable) else obj[subindex]
    assert isinstance(var, ODVariable)
    return var


class PdoCodec:
    """Encode and decode one PDO's data bytes as its mapped objects' raw values."""

    def __init__(self, objects: Sequence[MappedObject]) -> None:
        self.objects = tuple(objects)
        self._struct = struct.Struct("<" + "".join(o.fmt for o in self.objects))
        self.size = self._struct.size

    @classmethod
    def from_words(cls, od: ObjectDictionary, words: Sequence[int]) -> PdoCodec:
        """The codec of the mapping ``words`` against the object dictionary ``od``; raises
        ``ValueError`` naming an entry whose object is missing, not mappable, of another
        length or of a type without a fixed format."""
        objects = []
        for w in words:
            index, subindex, bits = w >> 16, (w >> 8) & 0xFF, w & 0xFF
            where = f"mapping entry 0x{w:08X} (0x{index:04X}:{subindex:02X}, {bits} bit)"
            try:
                var = od_variable(od, index, subindex)
            except KeyError as exc:
                raise ValueError(f"{where}: no such object in the dictionary") from exc
            if var.data_type not in _FORMATS:
                raise ValueError(f"{where}: data type 0x{var.data_type:04X} has no fixed size")
            fmt = _FORMATS[var.data_type]
            if struct.calcsize(fmt) * 8 != bits:
                raise ValueError(f"{where}: the object is {struct.calcsize(fmt) * 8} bit")
            if not var.pdo_mappable:
                raise ValueError(f"{where}: {var.name!r} is not PDO-mappable")
            objects.append(MappedObject(index, subindex, bits, fmt, var.name))
        codec = cls(objects)
        if codec.size > 8:
            raise ValueError(f"mapping of {codec.size} bytes does not fit one CAN frame")
        return codec

    def encode(self, *raw: Any) -> bytes:
        """The data bytes of the mapped objects' raw values (in mapping order)."""
        return self._struct.pack(*raw)

    def decode(self, data: bytes | bytearray | memoryview) -> tuple[Any, ...]:
        """The raw values of a PDO's data; ``struct.error`` for a frame of another length."""
        return self._struct.unpack(data)


def mapping_words(od: ObjectDictionary, map_index: int) -> list[int]:
    """The mapping entries an object dictionary holds by default at ``map_index`` (0x1600+
    for RPDOs, 0x1A00+ for TPDOs)."""
    rec = od[map_index]
    count = int(rec[0].default)
    return [int(rec[i].default) for i in range(1, count + 1)]
