"""A node process and the process that started it (``hydro launch``, ``ros2 launch``,
``ros2 run``, a shell).

A node whose supervisor is gone (killed, or ended without stopping its children: SIGTERM to
``ros2 launch``) would run on unsupervised at 1 kHz, re-parented to init, nobody to stop it
or read its log. The real-time loops ask :meth:`ParentWatch.gone` between ticks and stop as
on SIGTERM (the valve side goes safe as at every stop). A process started by init itself
(PID 1: a container's entry point, a system service) has no parent to lose.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["CHECK_EVERY_NS", "ParentWatch"]

#: how often the loops look at the parent [ns]
CHECK_EVERY_NS = 100_000_000
#: the parent when the process started (imported by the transports, before the middleware
#: and the peer wait: a supervisor gone meanwhile is still seen as gone)
_STARTED_BY = os.getppid()


class ParentWatch:
    """Whether the process that started this one has gone (checked at most every
    :data:`CHECK_EVERY_NS`)."""

    def __init__(self, every_ns: int = CHECK_EVERY_NS) -> None:
        self.parent = _STARTED_BY
        self._every_ns = every_ns
        self._next_ns = 0

    def gone(self, now_ns: int) -> bool:
        """True once the parent has gone (this process was re-parented)."""
        if now_ns < self._next_ns:
            return False
        self._next_ns = now_ns + self._every_ns
        return os.getppid() != self.parent

    def orphaned(self, name: str) -> None:
        """Say why the node stops (where its output still goes), then point stdout and
        stderr at /dev/null: the supervisor that read them is gone, and a write to its
        pipe would fail every log line of the stop that follows."""
        text = f"[warn] [{name}] its supervisor (pid {self.parent}) is gone: stopping"
        with contextlib.suppress(OSError):
            print(text, flush=True)
        devnull = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            with contextlib.suppress(OSError):
                os.dup2(devnull, fd)
        os.close(devnull)
