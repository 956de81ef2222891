"""The valve command of ``/valve/command`` (:data:`~hydro_runtime.topics.VALVE_COMMAND`) in
one place: a ``sensor_msgs/JointState`` with one joint, ``valve_spool``, whose position is
the spool setpoint [m], stamped with the sensor sample it was computed from; the servo's
explicit stop is the same message with no joint and its reason in ``header.frame_id``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from . import messages as m
from .topics import JOINT_NAMES

__all__ = ["SPOOL_JOINT", "ValveCommand", "parse_valve_command", "valve_command", "valve_stop"]

#: the joint the command names (the spool's name in /rig/joint_states too)
SPOOL_JOINT = JOINT_NAMES[3]


@dataclass(frozen=True)
class ValveCommand:
    """A command read back: its stamp [ns], the setpoint [m] (None: a stop) and why."""

    stamp_ns: int
    spool_m: float | None
    why: str = ""

    @property
    def is_stop(self) -> bool:
        """The servo's explicit stop: no setpoint for this sample."""
        return self.spool_m is None


def valve_command(t_ns: int, spool_m: float) -> Any:
    """The command to hold the spool at ``spool_m`` [m], for the sample stamped ``t_ns``."""
    return m.joint_state(t_ns, (SPOOL_JOINT,), (float(spool_m),))


def valve_stop(t_ns: int, why: str) -> Any:
    """The explicit stop for the sample stamped ``t_ns``: the valve side goes safe, ``why``."""
    return m.joint_state(t_ns, (), (), frame_id=why)


def parse_valve_command(msg: Any) -> ValveCommand:
    """``msg`` (a decoded JointState) as a command; AttributeError, TypeError or ValueError
    when it is not one (a malformed message: the caller goes safe)."""
    stamp = m.stamp_ns(msg)
    position = [float(x) for x in msg.position]
    why = str(msg.header.frame_id)
    return ValveCommand(stamp, position[0] if position else None, why)
