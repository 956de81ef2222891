"""A TCP front for the Foxglove SDK's WebSocket server that also admits clients of the
published protocol spec.

foxglove-sdk (0.30) accepts only clients that offer the subprotocol ``foxglove.sdk.v1``;
the spec's own name for the same protocol is ``foxglove.websocket.v1`` (offered by
``@foxglove/ws-protocol``'s ``FoxgloveClient``, by Lichtblick and by older Foxglove
builds), and those get HTTP 400. The two are the same protocol under two names, so the
front rewrites the name in the opening handshake only: a request that offers
``foxglove.websocket.v1`` and not ``foxglove.sdk.v1`` reaches the SDK offering
``foxglove.sdk.v1``, and the SDK's answer names ``foxglove.websocket.v1`` again, as the
client asked. After the handshake the front copies bytes both ways unchanged; a slow client
stops the copy from the SDK, which then drops for that client as it does for a direct one.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading

__all__ = ["SDK_SUBPROTOCOL", "SPEC_SUBPROTOCOL", "SubprotocolFront", "rewrite_protocol"]

SPEC_SUBPROTOCOL = "foxglove.websocket.v1"
SDK_SUBPROTOCOL = "foxglove.sdk.v1"
_HEADER = b"sec-websocket-protocol"
_CHUNK = 1 << 16


def _offered(head: bytes) -> list[str]:
    """The subprotocols a request's (or response's) header block names, in order."""
    names: list[str] = []
    for line in head.split(b"\r\n")[1:]:
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == _HEADER:
            names += [v.strip().decode("latin-1") for v in value.split(b",") if v.strip()]
    return names


def rewrite_protocol(head: bytes, name: str) -> bytes:
    """``head`` (a header block ending in a blank line) with every Sec-WebSocket-Protocol
    header replaced by one naming ``name``."""
    lines = head.rstrip(b"\r\n").split(b"\r\n")
    kept = [ln for ln in lines if ln.partition(b":")[0].strip().lower() != _HEADER]
    kept.insert(1, b"Sec-WebSocket-Protocol: " + name.encode("latin-1"))
    return b"\r\n".join(kept) + b"\r\n\r\n"


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(_CHUNK):
            writer.write(data)
            await writer.drain()
    except OSError:  # the peer went away (ConnectionError is one)
        pass
    finally:
        with contextlib.suppress(Exception):
            writer.close()


class SubprotocolFront:
    """Listen on ``host:port`` (0: any free port, see :attr:`port`) and hand every
    connection to the WebSocket server at ``127.0.0.1:backend_port``, renaming the spec's
    subprotocol to the SDK's in the handshake. Runs on its own thread; :meth:`stop` ends
    it and every connection."""

    def __init__(self, host: str, port: int, backend_port: int) -> None:
        self.backend_port = backend_port
        #: connections admitted under each subprotocol name the clients asked for
        self.admitted: dict[str, int] = {SPEC_SUBPROTOCOL: 0, SDK_SUBPROTOCOL: 0}
        self._loop = asyncio.new_event_loop()
        self._tasks: set[asyncio.Task[None]] = set()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="foxglove-front", daemon=True
        )
        self._thread.start()
        try:
            started = asyncio.run_coroutine_threadsafe(
                asyncio.start_server(self._serve, host, port), self._loop
            )
            self._server = started.result(timeout=10)
        except BaseException:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)
            self._loop.close()
            raise
        self.port = int(self._server.sockets[0].getsockname()[1])

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        try:
            await self._handshake(reader, writer)
        except asyncio.CancelledError:
            pass  # stop(): the connection ends with the front, a clean end of this task
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError):
            pass
        finally:
            with contextlib.suppress(Exception):
                writer.close()
            self._tasks.discard(task)

    async def _handshake(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        head = await reader.readuntil(b"\r\n\r\n")  # at most the reader's 64 KiB limit
        offered = _offered(head)
        renamed = SPEC_SUBPROTOCOL in offered and SDK_SUBPROTOCOL not in offered
        if renamed:
            head = rewrite_protocol(head, SDK_SUBPROTOCOL)
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.backend_port)
        try:
            up_writer.write(head)
            await up_writer.drain()
            answer = await up_reader.readuntil(b"\r\n\r\n")
        except BaseException:
            up_writer.close()
            raise
        if renamed and SDK_SUBPROTOCOL in _offered(answer):
            answer = rewrite_protocol(answer, SPEC_SUBPROTOCOL)
        if answer.startswith(b"HTTP/1.1 101"):
            self.admitted[SPEC_SUBPROTOCOL if renamed else SDK_SUBPROTOCOL] += 1
        writer.write(answer)
        await writer.drain()
        await asyncio.gather(_pipe(reader, up_writer), _pipe(up_reader, writer))

    def stop(self) -> None:
        """Close the listening socket and every open connection; join the thread."""

        async def close() -> None:
            self._server.close()
            tasks = list(self._tasks)
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        if self._thread.is_alive():
            with contextlib.suppress(Exception):
                asyncio.run_coroutine_threadsafe(close(), self._loop).result(timeout=5)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)
        if not self._thread.is_alive() and not self._loop.is_closed():
            self._loop.close()
