"""A CAN bus over loopback TCP for processes that share no kernel CAN device.

It speaks the socketcand protocol (raw mode), so the client is python-can's own
``socketcand`` interface (``interface=socketcand, host=127.0.0.1, port=..., channel=vcan0``)
and on a rig PC the same client talks to a real socketcand daemon in front of ``can0``. Every
frame a client sends is delivered to every other client, stamped by the hub.
"""

from __future__ import annotations

import asyncio
import time

__all__ = ["CanHub", "serve"]


class CanHub:
    """Broadcast hub: one asyncio server, one writer per client."""

    def __init__(self) -> None:
        self.clients: set[asyncio.StreamWriter] = set()
        self.frames = 0

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writer.write(b"< hi >")
        await writer.drain()
        buf = b""
        joined = False
        try:
            while True:
                chunk = await reader.read(4096)
                if not chunk:
                    break
                buf += chunk
                while b">" in buf:
                    raw, _, buf = buf.partition(b">")
                    cmd = raw[raw.find(b"<") + 1 :].strip().decode("ascii", "replace")
                    if cmd.startswith("open") or cmd == "rawmode":
                        writer.write(b"< ok >")
                        if cmd == "rawmode":
                            joined = True
                            self.clients.add(writer)
                    elif cmd.startswith("send") and joined:
                        self._broadcast(cmd, writer)
                await writer.drain()
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            self.clients.discard(writer)
            writer.close()

    def _broadcast(self, cmd: str, sender: asyncio.StreamWriter) -> None:
        parts = cmd.split()
        if len(parts) < 3:
            return
        can_id, dlc = parts[1], int(parts[2], 16)
        data = "".join(f"{int(b, 16):02X}" for b in parts[3 : 3 + dlc])
        frame = f"< frame {can_id} {time.time():.6f} {data} >".encode("ascii")
        self.frames += 1
        for w in list(self.clients):
            if w is not sender:
                w.write(frame)


async def serve(host: str = "127.0.0.1", port: int = 29536) -> None:
    """Run the hub until cancelled."""
    hub = CanHub()
    server = await asyncio.start_server(hub.handle, host, port)
    async with server:
        await server.serve_forever()


def main(argv: list[str] | None = None) -> int:
    """``can_hub [--host H] [--port P]``: run the loopback CAN hub."""
    import argparse

    p = argparse.ArgumentParser(prog="can_hub", description=__doc__)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=29536)
    a = p.parse_args(argv)
    print(f"can_hub: listening on {a.host}:{a.port}", flush=True)
    try:
        asyncio.run(serve(a.host, a.port))
    except KeyboardInterrupt:
        pass
    return 0
