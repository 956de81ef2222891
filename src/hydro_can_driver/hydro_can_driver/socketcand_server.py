"""The server side of the socketcand protocol as a python-can bus: a CAN bus over loopback TCP.

Processes that share no kernel CAN device (no vcan here) meet on this bus: the emulated rig
owns it (``interface="socketcand_server"`` in :func:`hydro_can_driver.bus.open_bus`) and the
driver, ``cantools monitor`` or any python-can program connect with python-can's own
``socketcand`` client, exactly as they would to a socketcand daemon in front of ``can0``.

Only raw mode is served (``< open ch >``, ``< rawmode >``, ``< send id dlc b0 .. >``, and
``< frame id sec.usec hex >`` to the clients). A frame a client sends goes to the owner
(:meth:`recv`) and to every other client; a frame the owner sends goes to every client.
:meth:`batch` coalesces the frames of one cycle into one TCP write per client (one wake-up
of the reader instead of one per frame). The bus is non-blocking for the owner: a client
that cannot keep up (full socket buffer for :data:`STALL_S`) is dropped, never waited for.
"""

from __future__ import annotations

import contextlib
import select
import socket
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import can

__all__ = ["STALL_S", "SocketcandServerBus", "frame_text"]

#: a client whose socket stays full this long is disconnected
STALL_S = 1.0
#: frames a server-side bus keeps unread, as a controller's receive buffer (oldest dropped)
RX_QUEUE = 4096
#: a new raw-mode client gets frames this long after its ``< ok >`` (python-can's client
#: expects the ``< ok >`` alone in one read); those sent meanwhile are held for it, not lost
_JOIN_DELAY_S = 0.02


@dataclass
class _Client:
    sock: socket.socket
    peer: str
    rx: bytes = b""
    tx: bytearray = field(default_factory=bytearray)
    raw_from: float | None = None  # time from which it receives frames (raw mode)
    held: bytearray = field(default_factory=bytearray)  # frames sent before raw_from
    stalled_since: float | None = None


def frame_text(msg: can.Message, stamp_s: float) -> bytes:
    """``< frame ID SEC.USEC DATA >`` (``< error ID SEC.USEC >`` for an error frame) as a
    socketcand daemon sends it."""
    if msg.is_error_frame:
        return f"< error {msg.arbitration_id & 0x1FFFFFFF:08X} {stamp_s:.6f} >".encode("ascii")
    can_id = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"< frame {can_id} {stamp_s:.6f} {bytes(msg.data).hex().upper()} >".encode("ascii")


class SocketcandServerBus(can.BusABC):
    """A python-can bus that serves the socketcand raw-mode protocol on ``host:port``."""

    def __init__(
        self,
        channel: str = "vcan0",
        host: str = "127.0.0.1",
        port: int = 29536,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ) -> None:
        self.channel_info = f"socketcand server {host}:{port} ({channel})"
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listen.bind((host, port))
        except OSError as exc:
            self._listen.close()
            raise can.CanInitializationError(f"cannot serve on {host}:{port}: {exc}") from exc
        self._listen.listen(8)
        self._listen.setblocking(False)
        self.address: tuple[str, int] = self._listen.getsockname()
        self._clients: list[_Client] = []
        self._rx: deque[can.Message] = deque(maxlen=RX_QUEUE)  # a bounded receive buffer
        self._batch: list[bytes] | None = None
        self._own = receive_own_messages
        self.dropped_clients = 0
        self.bad_commands = 0
        super().__init__(channel=channel, **kwargs)

    # --- owner side -----------------------------------------------------------------------
    @property
    def clients(self) -> int:
        """Connected clients in raw mode."""
        return sum(c.raw_from is not None for c in self._clients)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` to every raw-mode client (stamped now, as the bus would)."""
        line = frame_text(msg, time.time())
        if self._own:
            self._rx.append(_copy(msg))
        if self._batch is not None:
            self._batch.append(line)
        else:
            self._broadcast(line, None)

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Frames sent inside go out in one write per client when the block ends."""
        outer = self._batch is not None
        if not outer:
            self._batch = []
        try:
            yield
        finally:
            if not outer:
                lines, self._batch = self._batch or [], None
                if lines:
                    self._broadcast(b"".join(lines), None)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            now = self._release_held()
            if self._rx:
                return self._rx.popleft(), False
            wait = None if deadline is None else max(0.0, deadline - now)
            joining = [c.raw_from - now for c in self._clients if c.held and c.raw_from]
            if joining:
                wait = min(joining) if wait is None else min(wait, *joining)
            socks = [self._listen, *(c.sock for c in self._clients)]
            wsocks = [c.sock for c in self._clients if c.tx]
            readable, writable, _ = select.select(socks, wsocks, [], wait)
            if self._listen in readable:
                self._accept()
            for c in list(self._clients):
                if c.sock in writable:
                    self._flush(c)
                if c.sock in readable:
                    self._read(c)
            if not self._rx and (deadline is not None and time.monotonic() >= deadline):
                return None, False

    def fileno(self) -> int:
        return self._listen.fileno()

    def shutdown(self) -> None:
        for c in self._clients:
            c.sock.close()
        self._clients.clear()
        self._listen.close()
        super().shutdown()

    # --- clients --------------------------------------------------------------------------
    def _accept(self) -> None:
        while True:
            try:
                sock, addr = self._listen.accept()
            except (BlockingIOError, InterruptedError):
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            c = _Client(sock, f"{addr[0]}:{addr[1]}")
            self._clients.append(c)
            self._write(c, b"< hi >")

    def _drop(self, c: _Client) -> None:
        with contextlib.suppress(ValueError):
            self._clients.remove(c)
        c.sock.close()
        self.dropped_clients += 1

    def _read(self, c: _Client) -> None:
        try:
            chunk = c.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(c)
            return
        c.rx += chunk
        while (end := c.rx.find(b">")) >= 0:
            raw, c.rx = c.rx[: end + 1], c.rx[end + 1 :]
            self._command(c, raw)
        if len(c.rx) > 4096:  # no '>' in 4 KiB: not the protocol
            self.bad_commands += 1
            self._drop(c)

    def _command(self, c: _Client, raw: bytes) -> None:
        start = raw.find(b"<")
        parts = raw[start + 1 : -1].split() if start >= 0 else []
        if not parts:
            self.bad_commands += 1
            return
        cmd = parts[0]
        if cmd == b"open":
            self._write(c, b"< ok >")
        elif cmd == b"rawmode":
            self._write(c, b"< ok >")
            c.raw_from = time.monotonic() + _JOIN_DELAY_S
        elif cmd == b"send" and c.raw_from is not None:
            msg = _parse_send(parts)
            if msg is None:
                self.bad_commands += 1
                return
            self._rx.append(msg)
            self._broadcast(frame_text(msg, msg.timestamp), c)
        else:
            self.bad_commands += 1

    def _broadcast(self, data: bytes, sender: _Client | None) -> None:
        now = time.monotonic()
        for c in list(self._clients):
            if c is sender or c.raw_from is None:
                continue
            if now >= c.raw_from and not c.held:
                self._write(c, data)
            else:
                c.held += data

    def _release_held(self) -> float:
        """Frames held for a joining client go out once its join delay has passed."""
        now = time.monotonic()
        for c in list(self._clients):
            if c.held and c.raw_from is not None and now >= c.raw_from:
                data, c.held = bytes(c.held), bytearray()
                self._write(c, data)
        return now

    def _write(self, c: _Client, data: bytes) -> None:
        c.tx += data
        self._flush(c)

    def _flush(self, c: _Client) -> None:
        try:
            n = c.sock.send(c.tx)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._drop(c)
            return
        del c.tx[:n]
        now = time.monotonic()
        if not c.tx:
            c.stalled_since = None
        elif c.stalled_since is None:
            c.stalled_since = now
        elif now - c.stalled_since > STALL_S:
            self._drop(c)


def _parse_send(parts: list[bytes]) -> can.Message | None:
    """``send ID DLC B0 B1 ..`` (hex) -> a message, or ``None`` if malformed."""
    try:
        can_id, dlc = int(parts[1], 16), int(parts[2], 16)
        data = bytes(int(b, 16) for b in parts[3 : 3 + dlc])
    except (IndexError, ValueError):
        return None
    if len(data) != dlc or dlc > 8 or can_id > 0x1FFFFFFF:
        return None
    return can.Message(
        arbitration_id=can_id,
        data=data,
        is_extended_id=len(parts[1]) > 3,
        timestamp=time.time(),
    )


def _copy(msg: can.Message) -> can.Message:
    return can.Message(
        arbitration_id=msg.arbitration_id,
        data=bytes(msg.data),
        is_extended_id=msg.is_extended_id,
        timestamp=time.time(),
        is_rx=False,
    )
