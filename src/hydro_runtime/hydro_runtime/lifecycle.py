"""The managed-node (lifecycle) interface of a valve-side node, as ros2_control's hardware
components offer it: ``ros2 lifecycle get/set /can_driver`` on either transport.

The states and transitions are ROS 2's (lifecycle_msgs, design article "Managed nodes"); a
node maps them onto what it does (:class:`Managed`): the CAN driver configures its bus and
devices at start (so it is ``inactive`` once running), ``activate`` is an arm request with
its checks (refused with the reason, never kept pending; ``activating`` while the valve walks
to ACTIVE), ``deactivate`` disarms, ``shutdown`` disarms for good (``finalized``). A
transition the node does not offer in its state is refused, as rclcpp refuses it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from .messages import typestore
from .services import (
    CHANGE_STATE,
    GET_AVAILABLE_STATES,
    GET_AVAILABLE_TRANSITIONS,
    GET_STATE,
    Service,
)

__all__ = [
    "ACTIVATE",
    "ACTIVATING",
    "ACTIVE",
    "DEACTIVATE",
    "FINALIZED",
    "INACTIVE",
    "STATES",
    "TRANSITIONS",
    "UNCONFIGURED",
    "Managed",
    "available_transitions",
    "serve_lifecycle",
]

#: primary states and transition states (lifecycle_msgs/msg/State)
UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = 1, 2, 3, 4
CONFIGURING, CLEANINGUP, SHUTTINGDOWN, ACTIVATING, DEACTIVATING, ERRORPROCESSING = range(10, 16)
STATES = {
    UNCONFIGURED: "unconfigured",
    INACTIVE: "inactive",
    ACTIVE: "active",
    FINALIZED: "finalized",
    CONFIGURING: "configuring",
    CLEANINGUP: "cleaningup",
    SHUTTINGDOWN: "shuttingdown",
    ACTIVATING: "activating",
    DEACTIVATING: "deactivating",
    ERRORPROCESSING: "errorprocessing",
}
#: transition ids (lifecycle_msgs/msg/Transition)
CONFIGURE, CLEANUP, ACTIVATE, DEACTIVATE = 1, 2, 3, 4
#: id: (label, start state, goal state); the three shutdowns share their label
TRANSITIONS = {
    CONFIGURE: ("configure", UNCONFIGURED, INACTIVE),
    CLEANUP: ("cleanup", INACTIVE, UNCONFIGURED),
    ACTIVATE: ("activate", INACTIVE, ACTIVE),
    DEACTIVATE: ("deactivate", ACTIVE, INACTIVE),
    5: ("shutdown", UNCONFIGURED, FINALIZED),
    6: ("shutdown", INACTIVE, FINALIZED),
    7: ("shutdown", ACTIVE, FINALIZED),
}


class Managed(Protocol):
    """What a managed node tells and does."""

    #: transitions it offers at all (the CAN driver: no configure or cleanup, its bus is up
    #: from the start)
    LIFECYCLE_TRANSITIONS: tuple[int, ...]

    def lifecycle_state(self) -> int:
        """The state now (a primary state, or ACTIVATING while an arm walks on)."""

    def lifecycle_transition(self, transition_id: int) -> str:
        """Carry out a transition the state offers: ``""`` done (or under way), else why it
        was refused."""


def available_transitions(node: Managed) -> list[int]:
    """The transitions ``node`` accepts in its present state."""
    state = node.lifecycle_state()
    return [t for t in node.LIFECYCLE_TRANSITIONS if TRANSITIONS[t][1] == state]


def _pick(node: Managed, transition_id: int, label: str) -> int | None:
    """The transition a request names: by label when it has one (as rclcpp), else by id;
    None when the present state does not offer it."""
    offered = available_transitions(node)
    if label:
        return next((t for t in offered if TRANSITIONS[t][0] == label), None)
    return transition_id if transition_id in offered else None


def serve_lifecycle(
    service: Callable[[Service, Callable[[Any], Any]], None],
    node: Managed,
    log: Callable[[str, str], None],
) -> None:
    """Declare the lifecycle services of ``node`` through ``service`` (the context's)."""
    types = typestore().types
    state_t = types["lifecycle_msgs/msg/State"]
    transition_t = types["lifecycle_msgs/msg/Transition"]
    description_t = types["lifecycle_msgs/msg/TransitionDescription"]

    def state(sid: int) -> Any:
        return state_t(id=sid, label=STATES[sid])

    def describe(tid: int) -> Any:
        label, start, goal = TRANSITIONS[tid]
        return description_t(
            transition=transition_t(id=tid, label=label),
            start_state=state(start),
            goal_state=state(goal),
        )

    def get_state(_: Any) -> Any:
        return types[GET_STATE.response_type](current_state=state(node.lifecycle_state()))

    def get_available_states(_: Any) -> Any:
        return types[GET_AVAILABLE_STATES.response_type](
            available_states=[state(s) for s in STATES]
        )

    def get_available_transitions(_: Any) -> Any:
        return types[GET_AVAILABLE_TRANSITIONS.response_type](
            available_transitions=[describe(t) for t in available_transitions(node)]
        )

    def change_state(request: Any) -> Any:
        asked = request.transition
        tid = _pick(node, int(asked.id), str(asked.label))
        if tid is None:
            why = (
                f"transition {asked.label or asked.id} refused: not available in state "
                f"{STATES.get(node.lifecycle_state(), '?')}"
            )
        else:
            why = node.lifecycle_transition(tid)
            why = f"{TRANSITIONS[tid][0]} refused: {why}" if why else ""
        if why:
            log("warn", why)
        return types[CHANGE_STATE.response_type](success=not why)

    service(GET_STATE, get_state)
    service(CHANGE_STATE, change_state)
    service(GET_AVAILABLE_STATES, get_available_states)
    service(GET_AVAILABLE_TRANSITIONS, get_available_transitions)
