"""The valve command helper: what the servo builds is what the valve side parses, through
CDR as the transports carry it; a stop keeps its reason; a malformed message raises."""

from __future__ import annotations

import pytest

from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.valve_command import (
    SPOOL_JOINT,
    parse_valve_command,
    valve_command,
    valve_stop,
)


def _wire(msg):
    return m.deserialize(m.serialize(msg, T.VALVE_COMMAND.msgtype), T.VALVE_COMMAND.msgtype)


def test_a_command_round_trips_with_its_stamp_and_setpoint():
    cmd = parse_valve_command(_wire(valve_command(1_234_567_891_000, -3.5e-4)))
    assert cmd.stamp_ns == 1_234_567_891_000 and cmd.spool_m == -3.5e-4
    assert not cmd.is_stop and cmd.why == ""
    assert list(_wire(valve_command(0, 1e-5)).name) == [SPOOL_JOINT] == ["valve_spool"]


def test_a_stop_carries_no_setpoint_and_its_reason():
    cmd = parse_valve_command(_wire(valve_stop(42, "non-finite input")))
    assert cmd.is_stop and cmd.spool_m is None and cmd.why == "non-finite input"
    assert cmd.stamp_ns == 42


def test_a_message_that_is_no_command_raises_for_the_caller_to_go_safe():
    bad = m.joint_state(0, ["valve_spool"], [0.0])
    bad.position = ["x"]  # what a garbled sender could put there
    with pytest.raises(ValueError):
        parse_valve_command(bad)
    with pytest.raises(AttributeError):
        parse_valve_command(m.bool_msg(True))
