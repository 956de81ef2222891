"""Every topic of the graph: name, ROS 2 message type and QoS (the one place for them)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ARM",
    "ARMED",
    "ARM_ANSWER",
    "ARM_GRANTED",
    "CAP_PRESSURE",
    "CONTROL_TOPICS",
    "DIAGNOSTICS",
    "ESTOP",
    "ESTOP_RESET",
    "FORCE_REF",
    "JOINT_NAMES",
    "JOINT_STATES",
    "OPERATOR_HEARTBEAT",
    "OPERATOR_TOPICS",
    "PARAMETERS",
    "PARAMETER_EVENTS",
    "ROD_PRESSURE",
    "SENSOR_TOPICS",
    "TOPICS",
    "VALVE_COMMAND",
    "VIEW_CASIMIR",
    "VIEW_DRIVING_FORCE",
    "VIEW_FORCE_ERROR",
    "VIEW_TOPICS",
    "Qos",
    "Topic",
    "replay_held",
]


@dataclass(frozen=True)
class Qos:
    """ROS 2 QoS, mapped one to one onto DDS (docs/ros2.md)."""

    reliable: bool = True
    depth: int = 50
    transient_local: bool = False

    def for_reader(self, depth: int | None = None, best_effort: bool = False) -> Qos:
        """This QoS for one reader: its own history ``depth``; ``best_effort`` for an
        observer that writers need not resend to (latched topics stay reliable: their
        late joiners need the history)."""
        return Qos(
            self.reliable and not (best_effort and not self.transient_local),
            self.depth if depth is None else depth,
            self.transient_local,
        )


@dataclass(frozen=True)
class Topic:
    """A named topic with its standard message type (``pkg/msg/Name``) and QoS."""

    name: str
    msgtype: str
    qos: Qos = Qos()
    doc: str = ""


CONTROL = Qos(reliable=True, depth=50)

CAP_PRESSURE = Topic(
    "/rig/pressure/cap", "sensor_msgs/msg/FluidPressure", CONTROL, "cap pressure p+ [Pa]"
)
ROD_PRESSURE = Topic(
    "/rig/pressure/rod", "sensor_msgs/msg/FluidPressure", CONTROL, "rod pressure p- [Pa]"
)
JOINT_STATES = Topic(
    "/rig/joint_states",
    "sensor_msgs/msg/JointState",
    CONTROL,
    "positions of piston [m], joint [rad], pendulum [rad], valve spool [m]",
)
VALVE_COMMAND = Topic(
    "/valve/command",
    "sensor_msgs/msg/JointState",
    CONTROL,
    "spool setpoint [m] (name 'valve_spool'); stamp = the measurement it was computed from",
)
FORCE_REF = Topic(
    "/servo/force_ref",
    "geometry_msgs/msg/WrenchStamped",
    CONTROL,
    "desired driving force F^d [N] in force.x; stamp = the measurement it came from",
)
DIAGNOSTICS = Topic(
    "/diagnostics",
    "diagnostic_msgs/msg/DiagnosticArray",
    Qos(True, 20, True),
    "node health; transient local, so a recorder that matches late still gets the reasons "
    "a node gave at start-up",
)
ESTOP = Topic(
    "/rig/estop",
    "std_msgs/msg/Bool",
    Qos(True, 1, True),
    "emergency stop: true latches the safe state in every node that drives the valve",
)
ESTOP_RESET = Topic(
    "/rig/estop_reset",
    "std_msgs/msg/Empty",
    Qos(True, 10),
    "releases a latched e-stop or fault, only while the newest /rig/estop is false",
)

ARM = Topic(
    "/rig/arm",
    "std_msgs/msg/Empty",
    Qos(True, 10),
    "the operator arms the rig: the CAN driver enables the valve once every device is alive "
    "and the pressures are in their window",
)
OPERATOR_HEARTBEAT = Topic(
    "/rig/operator_heartbeat",
    "std_msgs/msg/Empty",
    Qos(True, 1),
    "the operator's dead-man: with operator_heartbeat_timeout_s > 0, once it has come, the "
    "valve side latches the e-stop when it stops for longer than that",
)
PARAMETERS = Topic(
    "/hydro/parameters",
    "rcl_interfaces/msg/ParameterEvent",
    Qos(True, 1, True),
    "every parameter each node runs with (one latched message per node, node = its name)",
)
#: ROS 2's own parameter events (rclpy nodes publish theirs; hydro's DDS transport publishes
#: each change a node takes, so ``ros2 param`` tools and rqt see live tuning on either)
PARAMETER_EVENTS = Topic(
    "/parameter_events",
    "rcl_interfaces/msg/ParameterEvent",
    Qos(True, 1000),
    "ROS 2 parameter events: each parameter change a node takes",
)

JOINT_NAMES = ("piston", "joint", "pendulum", "valve_spool")

#: one sensor sample: the valve side publishes these three per tick, with one stamp
SENSOR_TOPICS = (CAP_PRESSURE, ROD_PRESSURE, JOINT_STATES)
CONTROL_TOPICS = (*SENSOR_TOPICS, FORCE_REF, VALVE_COMMAND)
#: what operators and their tools write into a running graph (no node of it need write them)
OPERATOR_TOPICS = (ESTOP, ESTOP_RESET, ARM, OPERATOR_HEARTBEAT)
TOPICS = (
    *CONTROL_TOPICS,
    DIAGNOSTICS,
    ESTOP,
    ESTOP_RESET,
    ARM,
    OPERATOR_HEARTBEAT,
    PARAMETERS,
)


#: the ``/diagnostics`` status that answers an arm request (the CAN driver); its texts: the
#: request granted (the walk to ACTIVE starts), then the valve following the servo, or
#: "refused: REASON"
ARM_ANSWER = "can_driver/arm"
ARM_GRANTED = "granted: the valve steps DISABLED -> HOLD -> ACTIVE"
ARMED = "armed: the valve follows the servo"


def replay_held(name: str) -> bool:
    """Whether a replay keeps ``name`` back unless it is named: the rig's sensor samples and
    operator topics, the valve's command and the servo's reference (a live graph would act
    on them), and the diagnostics (a live recorder would keep another run's as its own)."""
    return name.startswith(("/rig/", "/valve/")) or name in (FORCE_REF.name, DIAGNOSTICS.name)


# derived signals the viewer computes and serves to Foxglove only (not published on DDS)
VIEW_DRIVING_FORCE = Topic(
    "/view/driving_force",
    "geometry_msgs/msg/WrenchStamped",
    CONTROL,
    "F = A+ p+ - A- p- [N] in force.x, stamp of the sample",
)
VIEW_CASIMIR = Topic(
    "/view/casimir",
    "geometry_msgs/msg/WrenchStamped",
    CONTROL,
    "C_f = K(s) + F [N] (eq. 5) in force.x",
)
VIEW_FORCE_ERROR = Topic(
    "/view/force_error",
    "geometry_msgs/msg/WrenchStamped",
    CONTROL,
    "F^d - F [N] in force.x, for the samples that have an F^d",
)
VIEW_TOPICS = (VIEW_DRIVING_FORCE, VIEW_CASIMIR, VIEW_FORCE_ERROR)
