"""The fast CDR encoders are byte-identical to rosbags' serializer, and both to an
independent implementation (Cyclone DDS's Python IDL serializer)."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.interfaces import Nodetype

from hydro_runtime import messages as m
from hydro_runtime.cdr import decoder_for, encoder_for
from hydro_runtime.dds.idl import idl_type

FULL_JOINT_STATE = m.JointState(
    header=m.header(1_700_000_000_123_456_789, "base_link"),
    name=["piston", "joint"],
    position=np.array([1e-3, -0.25]),
    velocity=np.array([0.5, 1.5]),
    effort=np.array([120.0, -3.0]),
)

CASES = [
    ("sensor_msgs/msg/FluidPressure", m.fluid_pressure(1_234_567_890_123, "cap", 3.1e6, 2.0)),
    ("sensor_msgs/msg/FluidPressure", m.fluid_pressure(5, "", -1.0)),
    ("geometry_msgs/msg/WrenchStamped", m.wrench_x(99, 12.5)),
    ("geometry_msgs/msg/WrenchStamped", m.wrench_x(10**12, -3.0, "a_longer_frame")),
    (
        "sensor_msgs/msg/JointState",
        m.joint_state(7, ["piston", "joint", "pendulum", "valve_spool"], [1e-3, 0.1, -0.2, 3e-5]),
    ),
    ("sensor_msgs/msg/JointState", m.joint_state(7, ["abc"], [1.0])),
    ("sensor_msgs/msg/JointState", m.joint_state(7, [], [])),
    ("sensor_msgs/msg/JointState", FULL_JOINT_STATE),
    ("diagnostic_msgs/msg/DiagnosticArray", m.diagnostic_array(3, [(1, "n", "msg", {"k": "v"})])),
]


@pytest.mark.parametrize(("msgtype", "msg"), CASES)
def test_identical_to_rosbags(msgtype, msg):
    data = encoder_for(msgtype)(msg)
    assert data == m.serialize(msg, msgtype)
    back = m.deserialize(data, msgtype)
    assert m.stamp_ns(back) == m.stamp_ns(msg)


@pytest.mark.parametrize(("msgtype", "msg"), CASES)
def test_fast_decoders_agree_with_rosbags(msgtype, msg):
    data = m.serialize(msg, msgtype)
    ours, theirs = decoder_for(msgtype)(data), m.deserialize(data, msgtype)
    assert m.serialize(ours, msgtype) == m.serialize(theirs, msgtype) == data


def _idl(msgtype: str, msg):
    """The rosbags message as a Cyclone DDS IDL object (recursively, by field)."""
    from hydro_runtime.messages import typestore

    _, fields = typestore().fielddefs[msgtype]
    values = {}
    for name, (kind, detail) in fields:
        value = getattr(msg, name)
        if kind == Nodetype.NAME:  # a nested message
            value = _idl(detail, value)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and detail[0][0] == Nodetype.NAME:
            value = [_idl(detail[0][1], v) for v in value]
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        values[name] = value
    return idl_type(msgtype)(**values)


@pytest.mark.parametrize(
    ("msgtype", "msg"),
    [
        ("sensor_msgs/msg/JointState", FULL_JOINT_STATE),
        (
            "diagnostic_msgs/msg/DiagnosticArray",
            m.diagnostic_array(3, [(2, "can_driver", "bus-off", {"k": "v", "n": "2"})]),
        ),
        ("sensor_msgs/msg/FluidPressure", m.fluid_pressure(1_234_567_890_123, "cap", 3.1e6, 2.0)),
    ],
)
def test_bytes_match_an_independent_serializer(msgtype, msg):
    assert encoder_for(msgtype)(msg) == _idl(msgtype, msg).serialize()
