"""The operator's commands to a running graph, and the operator's resident link to it.

:func:`operator_messages` is what each command sends, in order (``hydro estop`` publishes
them once; ``hydro operator`` keeps a link). :class:`OperatorLink` is one DDS participant
whose writers of the operator's topics (e-stop, reset, arm, the dead-man heartbeat) stay
matched, so a command is one write (microseconds) instead of a process start, imports and
discovery (seconds on a busy rig PC)."""

from __future__ import annotations

import time
from typing import Any

from .. import messages as m
from .. import topics as T
from ..cdr import encoder_for
from .config import participant
from .transport import dds_writer, write_cdr

__all__ = ["OPERATOR_COMMANDS", "ORDER_GAP_S", "OperatorLink", "operator_messages"]

#: between two messages of one command, on different topics, so they arrive in order [s]
ORDER_GAP_S = 0.02
#: the commands :func:`operator_messages` knows
OPERATOR_COMMANDS = ("estop", "release", "reset", "arm", "beat")


def operator_messages(command: str) -> list[tuple[T.Topic, Any]]:
    """The messages of an operator command, in the order they go: ``estop`` presses the
    e-stop (every node that drives the valve latches safe), ``release`` releases it (still
    latched), ``reset`` releases it, then resets the latch (the valve stays disarmed),
    ``arm`` asks the CAN driver to arm, ``beat`` is one dead-man heartbeat."""
    if command == "estop":
        return [(T.ESTOP, m.bool_msg(True))]
    if command == "release":
        return [(T.ESTOP, m.bool_msg(False))]
    if command == "reset":
        return [(T.ESTOP, m.bool_msg(False)), (T.ESTOP_RESET, m.empty_msg())]
    if command == "arm":
        return [(T.ARM, m.empty_msg())]
    if command == "beat":
        return [(T.OPERATOR_HEARTBEAT, m.empty_msg())]
    raise ValueError(f"operator command {command!r}: one of {', '.join(OPERATOR_COMMANDS)}")


class OperatorLink:
    """Writers of :data:`~hydro_runtime.topics.OPERATOR_TOPICS` on ``domain_id``."""

    def __init__(self, domain_id: int = 0) -> None:
        self._dp = participant(domain_id)
        self._writers = {t.name: dds_writer(self._dp, t) for t in T.OPERATOR_TOPICS}
        self._encode = {t.name: encoder_for(t.msgtype) for t in T.OPERATOR_TOPICS}

    def matched(self) -> dict[str, int]:
        """Readers matched per topic now."""
        return {
            name: int(w.get_publication_matched_status().current_count)
            for name, w in self._writers.items()
        }

    def send(self, command: str) -> int:
        """Write ``command``'s messages (:func:`operator_messages`), in order; the first
        one's write instant (wall clock [ns])."""
        first = 0
        for i, (topic, msg) in enumerate(operator_messages(command)):
            if i:
                time.sleep(ORDER_GAP_S)
            data = self._encode[topic.name](msg)
            t_ns = time.time_ns()
            write_cdr(self._writers[topic.name], data)
            first = first or t_ns
        return first
