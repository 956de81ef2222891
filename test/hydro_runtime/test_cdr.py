"""The fast CDR encoders are byte-identical to rosbags' serializer."""

from __future__ import annotations

import pytest

from hydro_runtime import messages as m
from hydro_runtime.cdr import decoder_for, encoder_for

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
