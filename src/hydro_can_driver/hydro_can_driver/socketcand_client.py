"""python-can's socketcand client, with the server's closing of the connection seen.

python-can's :class:`~can.interfaces.socketcand.SocketCanDaemonBus` reads the empty read of
a closed TCP connection as "no complete frame yet" and selects again at once: a busy loop
until its timeout, and in a python-can Notifier (which asks again) for as long as the
process lives. A receive thread at SCHED_FIFO then holds a CPU, and the node's own loop on
the other starves (the emulated rig's end used to stall the driver's process for half a
second this way). Here the closed connection raises :class:`can.CanOperationError`, as a
reset connection already does, so the driver's bus-error path takes over.
"""

from __future__ import annotations

import select
import socket
from typing import Any

import can
from can.interfaces.socketcand import SocketCanDaemonBus

__all__ = ["SocketcandClientBus"]


class SocketcandClientBus(SocketCanDaemonBus):
    """A socketcand client whose receive raises once the server has closed the connection."""

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg, filtered = super()._recv_internal(timeout)
        if msg is None and self._closed_by_peer():
            raise can.CanOperationError(
                f"the socketcand server closed the connection ({self.channel_info})"
            )
        return msg, filtered

    def _closed_by_peer(self) -> bool:
        """The socket is readable and a peek reads nothing: the peer closed it."""
        sock: Any = self._SocketCanDaemonBus__socket  # type: ignore[attr-defined]
        try:
            readable, _, _ = select.select([sock], [], [], 0)
            if not readable:
                return False
            return sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except BlockingIOError:
            return False
        except (OSError, ValueError):  # reset, or already closed here
            return True
