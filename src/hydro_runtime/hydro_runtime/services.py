"""Every service a node offers: name, ROS 2 service type (the one place for them).

A node declares a service with :meth:`~hydro_runtime.node.Context.service`: its handler
takes the request and returns the response, message objects of the type store like every
topic's. The names are relative to the node (``/can_driver/get_state``), as rclcpp's
lifecycle node and ros2cli expect them. The request and response types of these services
are registered in :func:`~hydro_runtime.messages.typestore` from :data:`DEFINITIONS` (the
``.srv`` files of lifecycle_msgs and std_srvs, Jazzy), as ``pkg/srv/Name_Request`` and
``pkg/srv/Name_Response``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CHANGE_STATE",
    "DEFINITIONS",
    "ESTOP_RESET_SERVICE",
    "ESTOP_SERVICE",
    "GET_AVAILABLE_STATES",
    "GET_AVAILABLE_TRANSITIONS",
    "GET_STATE",
    "LIFECYCLE_SERVICES",
    "PARAMETER_SERVICES",
    "Service",
]

#: ROS 2 gives an empty message one member
_EMPTY = "uint8 structure_needs_at_least_one_member"

#: ``pkg/srv/Name``: (request, response) in ``.msg`` syntax
DEFINITIONS: dict[str, tuple[str, str]] = {
    "lifecycle_msgs/srv/GetState": (_EMPTY, "lifecycle_msgs/State current_state"),
    "lifecycle_msgs/srv/ChangeState": ("lifecycle_msgs/Transition transition", "bool success"),
    "lifecycle_msgs/srv/GetAvailableStates": (_EMPTY, "lifecycle_msgs/State[] available_states"),
    "lifecycle_msgs/srv/GetAvailableTransitions": (
        _EMPTY,
        "lifecycle_msgs/TransitionDescription[] available_transitions",
    ),
    "std_srvs/srv/Trigger": (_EMPTY, "bool success\nstring message"),
    "rcl_interfaces/srv/GetParameters": (
        "string[] names",
        "rcl_interfaces/ParameterValue[] values",
    ),
    "rcl_interfaces/srv/SetParameters": (
        "rcl_interfaces/Parameter[] parameters",
        "rcl_interfaces/SetParametersResult[] results",
    ),
    "rcl_interfaces/srv/SetParametersAtomically": (
        "rcl_interfaces/Parameter[] parameters",
        "rcl_interfaces/SetParametersResult result",
    ),
    "rcl_interfaces/srv/ListParameters": (
        "string[] prefixes\nuint64 depth",
        "rcl_interfaces/ListParametersResult result",
    ),
    "rcl_interfaces/srv/DescribeParameters": (
        "string[] names",
        "rcl_interfaces/ParameterDescriptor[] descriptors",
    ),
    "rcl_interfaces/srv/GetParameterTypes": ("string[] names", "uint8[] types"),
}


@dataclass(frozen=True)
class Service:
    """A service of a node: ``name`` relative to the node, its type ``pkg/srv/Name``."""

    name: str
    srvtype: str
    doc: str = ""

    @property
    def request_type(self) -> str:
        """The request's message type (``pkg/srv/Name_Request``)."""
        return self.srvtype + "_Request"

    @property
    def response_type(self) -> str:
        """The response's message type (``pkg/srv/Name_Response``)."""
        return self.srvtype + "_Response"


GET_STATE = Service("get_state", "lifecycle_msgs/srv/GetState", "the node's lifecycle state")
CHANGE_STATE = Service(
    "change_state",
    "lifecycle_msgs/srv/ChangeState",
    "a lifecycle transition: activate arms the valve (with its checks), deactivate disarms",
)
GET_AVAILABLE_STATES = Service(
    "get_available_states", "lifecycle_msgs/srv/GetAvailableStates", "every lifecycle state"
)
GET_AVAILABLE_TRANSITIONS = Service(
    "get_available_transitions",
    "lifecycle_msgs/srv/GetAvailableTransitions",
    "the transitions the node accepts in its present state",
)
LIFECYCLE_SERVICES = (GET_STATE, CHANGE_STATE, GET_AVAILABLE_STATES, GET_AVAILABLE_TRANSITIONS)

#: rclcpp's and rclpy's parameter services (``ros2 param``), for the DDS transport
PARAMETER_SERVICES = tuple(
    Service(name, f"rcl_interfaces/srv/{srv}", "the node's parameters (ros2 param)")
    for name, srv in (
        ("get_parameters", "GetParameters"),
        ("set_parameters", "SetParameters"),
        ("set_parameters_atomically", "SetParametersAtomically"),
        ("list_parameters", "ListParameters"),
        ("describe_parameters", "DescribeParameters"),
        ("get_parameter_types", "GetParameterTypes"),
    )
)

ESTOP_SERVICE = Service(
    "estop",
    "std_srvs/srv/Trigger",
    "latches the safe state (an e-stop source of its own); answers with the state reached",
)
ESTOP_RESET_SERVICE = Service(
    "estop_reset",
    "std_srvs/srv/Trigger",
    "releases the latch and leaves the valve disarmed; refused while its cause is reported",
)
