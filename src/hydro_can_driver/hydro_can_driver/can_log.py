"""CAN logs of a run in the files CAN tools open: every frame the driver sends and receives,
written by python-can's writers (chosen by the file's suffix) with the direction and a
timestamp on the graph's clock (the bag's), on a writer thread so the control loop never
waits on the disk.

:class:`RecordedBus` wraps the driver's bus (python-can, CANopen and the receive thread all
see a plain bus) and hands each frame to one :class:`CanLog`, which outlives reconnects.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

__all__ = ["CAN_LOG_SUFFIXES", "CanLog", "RecordedBus", "check_can_log_path"]

#: suffix -> the format python-can writes for it
CAN_LOG_SUFFIXES = {
    ".blf": "Vector binary logging format (BLF)",
    ".asc": "Vector ASCII (ASC)",
    ".trc": "PEAK trace (TRC)",
    ".log": "candump -l log (can-utils)",
}


def check_can_log_path(path: str | Path) -> Path:
    """``path`` as a CAN log file, or ValueError saying which suffixes there are."""
    p = Path(path)
    if p.suffix.lower() not in CAN_LOG_SUFFIXES:
        kinds = ", ".join(f"{s} ({k})" for s, k in CAN_LOG_SUFFIXES.items())
        raise ValueError(f"CAN log {p}: the suffix chooses the format, one of {kinds}")
    if not p.parent.is_dir():
        raise ValueError(f"CAN log {p}: no folder {p.parent}")
    return p


class CanLog:
    """A CAN log file being written: :meth:`record` queues a copy of a frame (never
    blocks), the writer thread writes it; :meth:`stop` writes what is queued and closes
    the file. ``written`` counts the frames in the file by direction."""

    def __init__(self, path: str | Path, channel: str = "can0") -> None:
        self.path = check_can_log_path(path)
        # candump logs name the interface; the other formats number channels (their own
        # default: a name such as "can0" or "vcan-x1" is no number)
        self.channel = channel if self.path.suffix.lower() == ".log" else None
        self._writer = can.Logger(str(self.path))
        self._queue: queue.SimpleQueue[can.Message | None] = queue.SimpleQueue()
        self.written = {"rx": 0, "tx": 0}
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._write, name="can-log", daemon=True)
        self._thread.start()

    def record(self, frame: can.Message, rx: bool, t_ns: int) -> None:
        """``frame`` as sent (``rx`` False) or received, at ``t_ns`` on the graph's clock."""
        self._queue.put(
            can.Message(
                timestamp=t_ns / 1e9,
                arbitration_id=frame.arbitration_id,
                is_extended_id=frame.is_extended_id,
                is_remote_frame=frame.is_remote_frame,
                is_error_frame=frame.is_error_frame,
                dlc=frame.dlc,
                data=bytes(frame.data),
                is_rx=rx,
                channel=self.channel,
                check=False,
            )
        )

    def _write(self) -> None:
        while (frame := self._queue.get()) is not None:
            if self.error is not None:
                continue  # the file failed: drain, the run goes on
            try:
                self._writer.on_message_received(frame)
                self.written["rx" if frame.is_rx else "tx"] += 1
            except Exception as exc:  # a full disk, a closed file: said in the summary
                self.error = exc

    def stop(self) -> None:
        """Write every queued frame and close the file (idempotent)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
            try:
                self._writer.stop()
            except Exception as exc:
                self.error = self.error or exc

    def summary(self) -> dict[str, Any]:
        """What went into the file, for the driver's summary."""
        return {
            "can_log": str(self.path),
            "can_log_frames_rx": self.written["rx"],
            "can_log_frames_tx": self.written["tx"],
            "can_log_error": ""
            if self.error is None
            else f"{type(self.error).__name__}: {self.error}",
        }


class RecordedBus(can.BusABC):
    """``inner`` with every frame it sends or receives recorded in ``log`` at
    ``clock()`` [ns]. Shutting it down shuts ``inner`` down; the log stays open."""

    def __init__(self, inner: can.BusABC, log: CanLog, clock: Callable[[], int]) -> None:
        self.inner = inner
        self.log = log
        self.clock = clock
        super().__init__(channel=getattr(inner, "channel_info", "recorded"))
        self.channel_info = f"{inner.channel_info} (recorded to {log.path.name})"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.log.record(msg, False, self.clock())

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout)
        if msg is not None:
            self.log.record(msg, True, self.clock())
        return msg, True  # the inner bus filtered already

    def shutdown(self) -> None:
        try:
            self.inner.shutdown()
        finally:
            super().shutdown()
