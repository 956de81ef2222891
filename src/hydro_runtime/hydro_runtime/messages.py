"""Standard ROS 2 messages (rosbags' Jazzy type store) and small constructors for them."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    "bool_msg",
    "deserialize",
    "diagnostic_array",
    "empty_msg",
    "fluid_pressure",
    "joint_state",
    "msgdef",
    "parameter_event",
    "parameter_value",
    "parameters_of_event",
    "serialize",
    "stamp_ns",
    "typestore",
    "value_of",
    "wrench_x",
]

OK, WARN, ERROR, STALE = 0, 1, 2, 3


@cache
def typestore() -> Typestore:
    """The ROS 2 Jazzy type store (common_interfaces definitions), with the request and
    response types of the nodes' services (:data:`hydro_runtime.services.DEFINITIONS`)."""
    from .services import DEFINITIONS

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for srvtype, parts in DEFINITIONS.items():
        for suffix, text in zip(("_Request", "_Response"), parts, strict=True):
            # rosbags reads a .msg text as pkg/msg/Name: the fields, named as a service's
            ((_, fields),) = get_types_from_msg(text, srvtype + suffix).items()
            types[srvtype + suffix] = fields
    store.register(types)
    return store


_T = typestore().types
Time = _T["builtin_interfaces/msg/Time"]
Header = _T["std_msgs/msg/Header"]
FluidPressure = _T["sensor_msgs/msg/FluidPressure"]
JointState = _T["sensor_msgs/msg/JointState"]
WrenchStamped = _T["geometry_msgs/msg/WrenchStamped"]
Wrench = _T["geometry_msgs/msg/Wrench"]
Vector3 = _T["geometry_msgs/msg/Vector3"]
DiagnosticArray = _T["diagnostic_msgs/msg/DiagnosticArray"]
DiagnosticStatus = _T["diagnostic_msgs/msg/DiagnosticStatus"]
KeyValue = _T["diagnostic_msgs/msg/KeyValue"]
Bool = _T["std_msgs/msg/Bool"]
Empty = _T["std_msgs/msg/Empty"]
ParameterEvent = _T["rcl_interfaces/msg/ParameterEvent"]
Parameter = _T["rcl_interfaces/msg/Parameter"]
ParameterValue = _T["rcl_interfaces/msg/ParameterValue"]
#: rcl_interfaces/msg/ParameterType
_NOT_SET, _BOOL, _INT, _DOUBLE, _STRING, _DOUBLE_ARRAY, _STRING_ARRAY = 0, 1, 2, 3, 4, 8, 9
_EMPTY = np.zeros(0)
_ZERO3 = Vector3(x=0.0, y=0.0, z=0.0)


def header(t_ns: int, frame_id: str = "") -> Any:
    """A header stamped ``t_ns`` nanoseconds."""
    return Header(
        stamp=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame_id
    )


def stamp_ns(msg: Any) -> int:
    """The header stamp of ``msg`` in nanoseconds."""
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def fluid_pressure(t_ns: int, frame_id: str, pressure_pa: float, variance: float = 0.0) -> Any:
    """``sensor_msgs/FluidPressure`` [Pa]."""
    return FluidPressure(
        header=header(t_ns, frame_id), fluid_pressure=float(pressure_pa), variance=float(variance)
    )


def joint_state(
    t_ns: int, names: Sequence[str], positions: Sequence[float], frame_id: str = ""
) -> Any:
    """``sensor_msgs/JointState`` with positions only."""
    return JointState(
        header=header(t_ns, frame_id),
        name=list(names),
        position=np.asarray(positions, dtype=np.float64),
        velocity=_EMPTY,
        effort=_EMPTY,
    )


def wrench_x(t_ns: int, force_x_n: float, frame_id: str = "cylinder") -> Any:
    """``geometry_msgs/WrenchStamped`` carrying a force along the cylinder axis [N]."""
    return WrenchStamped(
        header=header(t_ns, frame_id),
        wrench=Wrench(force=Vector3(x=float(force_x_n), y=0.0, z=0.0), torque=_ZERO3),
    )


def bool_msg(value: bool) -> Any:
    """``std_msgs/Bool``."""
    return Bool(data=bool(value))


def empty_msg() -> Any:
    """``std_msgs/Empty``."""
    return Empty(structure_needs_at_least_one_member=0)


def diagnostic_array(t_ns: int, statuses: Sequence[tuple[int, str, str, dict[str, str]]]) -> Any:
    """``diagnostic_msgs/DiagnosticArray`` from ``(level, name, message, values)`` tuples."""
    return DiagnosticArray(
        header=header(t_ns),
        status=[
            DiagnosticStatus(
                level=level,
                name=name,
                message=msg,
                hardware_id="hydro_rig",
                values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
            )
            for level, name, msg, values in statuses
        ],
    )


def parameter_value(value: Any) -> Any:
    """``rcl_interfaces/ParameterValue`` of a parameter's value (None: not set)."""
    fields: dict[str, Any] = {
        "type": _NOT_SET,
        "bool_value": False,
        "integer_value": 0,
        "double_value": 0.0,
        "string_value": "",
        "byte_array_value": np.zeros(0, dtype=np.uint8),
        "bool_array_value": np.zeros(0, dtype=np.bool_),
        "integer_array_value": np.zeros(0, dtype=np.int64),
        "double_array_value": np.zeros(0, dtype=np.float64),
        "string_array_value": [],
    }
    if isinstance(value, bool):
        fields.update(type=_BOOL, bool_value=value)
    elif isinstance(value, int):
        fields.update(type=_INT, integer_value=value)
    elif isinstance(value, float):
        fields.update(type=_DOUBLE, double_value=value)
    elif isinstance(value, str):
        fields.update(type=_STRING, string_value=value)
    elif isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
        fields.update(type=_STRING_ARRAY, string_array_value=list(value))  # or empty
    elif isinstance(value, list | tuple):
        fields.update(type=_DOUBLE_ARRAY, double_array_value=np.asarray(value, dtype=np.float64))
    elif value is not None:
        raise TypeError(f"parameter value {value!r} has no ROS 2 parameter type here")
    return ParameterValue(**fields)


def parameter_event(t_ns: int, node: str, params: Mapping[str, Any], changed: bool = False) -> Any:
    """``rcl_interfaces/ParameterEvent`` listing every parameter ``node`` runs with (as its
    new parameters), or, ``changed``, the values just changed."""
    listed = [Parameter(name=k, value=parameter_value(v)) for k, v in sorted(params.items())]
    return ParameterEvent(
        stamp=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000),
        node=node,
        new_parameters=[] if changed else listed,
        changed_parameters=listed if changed else [],
        deleted_parameters=[],
    )


def value_of(v: Any) -> Any:
    """Inverse of :func:`parameter_value`."""
    kind = int(v.type)
    if kind == _BOOL:
        return bool(v.bool_value)
    if kind == _INT:
        return int(v.integer_value)
    if kind == _DOUBLE:
        return float(v.double_value)
    if kind == _STRING:
        return str(v.string_value)
    if kind == _DOUBLE_ARRAY:
        return [float(x) for x in v.double_array_value]
    if kind == _STRING_ARRAY:
        return [str(x) for x in v.string_array_value]
    return None


def parameters_of_event(msg: Any) -> dict[str, Any]:
    """Inverse of :func:`parameter_event`: ``{name: value}``."""
    return {p.name: value_of(p.value) for p in msg.new_parameters}


def serialize(msg: Any, msgtype: str) -> bytes:
    """Plain little-endian CDR bytes (with the 4-byte encapsulation header)."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    """Inverse of :func:`serialize`."""
    return typestore().deserialize_cdr(data, msgtype)


@cache
def msgdef(msgtype: str) -> str:
    """The ``ros2msg`` schema text of ``msgtype`` (for MCAP and rosbag2)."""
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text


def is_finite(*values: float) -> bool:
    """True when every value is a finite number."""
    return all(math.isfinite(v) for v in values)
