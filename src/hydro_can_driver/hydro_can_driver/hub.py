"""``can_hub``: a CAN bus over loopback TCP with no device on it, for python-can programs.

The emulated rig serves its own bus (:mod:`hydro_can_driver.socketcand_server`); this
command serves the same protocol with nothing attached, so two or more programs using
python-can's ``socketcand`` client (``interface=socketcand, host=127.0.0.1, port=P,
channel=vcan0``) exchange frames as on one CAN bus: every frame a client sends reaches every
other client.
"""

from __future__ import annotations

import argparse
import signal
from collections.abc import Sequence
from typing import Any

from .socketcand_server import SocketcandServerBus

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """``can_hub [--host H] [--port P] [--channel C]``: serve until SIGINT/SIGTERM."""
    p = argparse.ArgumentParser(prog="can_hub", description=__doc__)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on")
    p.add_argument("--port", type=int, default=29536, help="TCP port (0: any free port)")
    p.add_argument("--channel", default="vcan0", help="channel name the clients open")
    a = p.parse_args(argv)
    bus = SocketcandServerBus(channel=a.channel, host=a.host, port=a.port)
    stop = {"flag": False}

    def on_signal(*_: Any) -> None:
        stop["flag"] = True

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    host, port = bus.address
    print(f"can_hub: listening on {host}:{port}", flush=True)
    try:
        while not stop["flag"]:
            bus.recv(timeout=0.2)  # forwarding happens inside; the hub keeps nothing
    finally:
        bus.shutdown()
    return 0
