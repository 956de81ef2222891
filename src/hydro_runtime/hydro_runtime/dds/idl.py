"""IDL types for ROS 2 messages, built from the rosbags type store (one source of truth).

ROS 2 mapping: ``pkg/msg/Name`` is the DDS type ``pkg::msg::dds_::Name_``, every struct
``@final`` (plain CDR, XCDR1), field order and types as in the ``.msg`` definition.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from cyclonedds.idl import IdlStruct, make_idl_struct
from cyclonedds.idl import types as t
from cyclonedds.idl.annotations import final
from rosbags.interfaces import Nodetype

from ..messages import typestore

__all__ = ["dds_topic_name", "dds_type_name", "idl_service_type", "idl_type", "type_hash"]

_BASE: dict[str, Any] = {
    "bool": bool,
    "byte": t.byte,
    "char": t.uint8,
    "int8": t.int8,
    "uint8": t.uint8,
    "int16": t.int16,
    "uint16": t.uint16,
    "int32": t.int32,
    "uint32": t.uint32,
    "int64": t.int64,
    "uint64": t.uint64,
    "float32": t.float32,
    "float64": t.float64,
    "string": str,
}


def dds_type_name(msgtype: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def dds_topic_name(ros_topic: str) -> str:
    """``/a/b`` -> ``rt/a/b``."""
    return "rt" + ros_topic if ros_topic.startswith("/") else "rt/" + ros_topic


def _field_type(node: tuple[Any, Any]) -> Any:
    kind, detail = node
    if kind == Nodetype.BASE:
        name, bound = detail
        if name == "string" and bound:
            return t.bounded_str[bound]
        return _BASE[name]
    if kind == Nodetype.NAME:
        return idl_type(detail)
    if kind == Nodetype.SEQUENCE:
        sub, bound = detail
        return t.sequence[_field_type(sub), bound] if bound else t.sequence[_field_type(sub)]
    if kind == Nodetype.ARRAY:
        sub, length = detail
        return t.array[_field_type(sub), length]
    raise TypeError(f"unsupported field kind {kind}")


@cache
def idl_type(msgtype: str) -> type[IdlStruct]:
    """The ``@final`` IdlStruct class of a ROS 2 message type (recursively built)."""
    _, fields = typestore().fielddefs[msgtype]
    spec = {name: _field_type(node) for name, node in fields}
    if not spec:  # ROS 2 gives empty messages one uint8 member
        spec = {"structure_needs_at_least_one_member": t.uint8}
    cls = make_idl_struct(msgtype.split("/")[-1] + "_", dds_type_name(msgtype), spec)
    return final(cls)


@cache
def idl_service_type(msgtype: str) -> type[IdlStruct]:
    """The IdlStruct of a service's request or response as rmw_cyclonedds puts it on the
    wire: the 16-byte request header (client id, sequence number) before the fields, under
    the message's own DDS type name (Cyclone checks a sample's bytes against it)."""
    _, fields = typestore().fielddefs[msgtype]
    spec = {"request_client_id": t.uint64, "request_sequence_number": t.int64}
    spec.update({name: _field_type(node) for name, node in fields})
    cls = make_idl_struct(msgtype.split("/")[-1] + "_wire_", dds_type_name(msgtype), spec)
    return final(cls)


@cache
def type_hash(msgtype: str) -> str:
    """ROS 2's type hash ``RIHS01_<sha256>`` of a message type (REP 2011, as rosidl makes it)."""
    return str(typestore().hash_rihs01(msgtype))
