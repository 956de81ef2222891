"""The operator's resident link to a running graph: one DDS participant whose writers of the
operator's topics (e-stop, reset, arm, the dead-man heartbeat) stay matched, so a command is
one write (microseconds) instead of a process start, imports and discovery (seconds on a
busy rig PC). ``hydro operator`` runs it."""

from __future__ import annotations

import time
from typing import Any

from cyclonedds.domain import DomainParticipant

from .. import messages as m
from .. import topics as T
from ..cdr import encoder_for
from .config import apply_default_config
from .transport import dds_writer, write_cdr

__all__ = ["OperatorLink"]


class OperatorLink:
    """Writers of :data:`~hydro_runtime.topics.OPERATOR_TOPICS` on ``domain_id``; each
    command returns its write instant (wall clock [ns])."""

    def __init__(self, domain_id: int = 0) -> None:
        apply_default_config()
        self._dp = DomainParticipant(domain_id)
        self._writers = {t.name: dds_writer(self._dp, t) for t in T.OPERATOR_TOPICS}
        self._encode = {t.name: encoder_for(t.msgtype) for t in T.OPERATOR_TOPICS}

    def matched(self) -> dict[str, int]:
        """Readers matched per topic now."""
        return {
            name: int(w.get_publication_matched_status().current_count)
            for name, w in self._writers.items()
        }

    def _write(self, topic: str, msg: Any) -> int:
        data = self._encode[topic](msg)
        t_ns = time.time_ns()
        write_cdr(self._writers[topic], data)
        return t_ns

    def estop(self) -> int:
        """Press the e-stop: every node that drives the valve latches its safe state."""
        return self._write(T.ESTOP.name, m.bool_msg(True))

    def reset(self) -> int:
        """Release the e-stop, then reset the latch (the valve stays disarmed)."""
        t_ns = self._write(T.ESTOP.name, m.bool_msg(False))
        time.sleep(0.02)  # in order: the released state before the reset
        self._write(T.ESTOP_RESET.name, m.empty_msg())
        return t_ns

    def arm(self) -> int:
        """Ask the CAN driver to arm (one request, granted or refused)."""
        return self._write(T.ARM.name, m.empty_msg())

    def beat(self) -> int:
        """One dead-man heartbeat."""
        return self._write(T.OPERATOR_HEARTBEAT.name, m.empty_msg())
