"""python-can buses from parameters: ``socketcan``/``can0`` on the rig, ``virtual`` in one
process; across processes over loopback TCP, ``socketcand`` (python-can's client, which
:mod:`hydro_can_driver.socketcand_client` makes see the server's close) and
``socketcand_server`` (the serving end, :mod:`hydro_can_driver.socketcand_server`)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import can

from hydro_model.paramspec import ParamSpec

from .socketcand_client import SocketcandClientBus
from .socketcand_server import SocketcandServerBus

__all__ = [
    "BUS_SPECS",
    "CAN_ERR_BUSOFF",
    "CAN_ERR_CRTL",
    "CAN_ERR_CRTL_RX_PASSIVE",
    "CAN_ERR_CRTL_TX_PASSIVE",
    "error_frame",
    "open_bus",
]

#: SocketCAN error-frame classes (linux/can/error.h)
CAN_ERR_CRTL, CAN_ERR_BUSOFF = 0x04, 0x40
CAN_ERR_CRTL_RX_PASSIVE, CAN_ERR_CRTL_TX_PASSIVE = 0x10, 0x20


def error_frame(error_class: int, ctrl: int = CAN_ERR_CRTL_TX_PASSIVE) -> can.Message:
    """A SocketCAN error frame: its class in the id, the controller's state in byte 1."""
    return can.Message(
        arbitration_id=error_class, is_error_frame=True, data=bytes([0, ctrl, 0, 0, 0, 0, 0, 0])
    )


# python-can's socketcand client warns on every TCP read that ends mid-frame (normal at 1 kHz)
# and logs a traceback when its peer goes away; that error also reaches the node as an
# exception, which the driver reports on /diagnostics (safe state, reconnect)
logging.getLogger("can.interfaces.socketcand").setLevel(logging.CRITICAL)

BUS_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "can_interface",
        "str",
        "",
        "python-can interface",
        choices=(
            "socketcan",
            "virtual",
            "socketcand",
            "socketcand_server",
            "pcan",
            "kvaser",
            "vector",
            "slcan",
        ),
    ),
    ParamSpec("can_channel", "str", "", "python-can channel (can0, vcan0, ...)"),
    ParamSpec("can_host", "str", "", "socketcand(_server): host", default="127.0.0.1"),
    ParamSpec(
        "can_port", "int", "", "socketcand(_server): TCP port (0: any)", 0, 65535, default=29536
    ),
    ParamSpec(
        "can_bitrate",
        "int",
        "bit/s",
        "bus bitrate (interfaces that set it)",
        10_000,
        8_000_000,
        default=1_000_000,
    ),
)


def open_bus(p: Mapping[str, Any]) -> can.BusABC:
    """Open the bus the parameters name."""
    iface = p["can_interface"]
    if iface == "socketcand_server":
        return SocketcandServerBus(p["can_channel"], p["can_host"], int(p["can_port"]))
    kw: dict[str, Any] = {}
    if iface == "virtual":
        kw = {"preserve_timestamps": True, "receive_own_messages": False}
    elif iface == "socketcand":
        _probe_tcp(p["can_host"], int(p["can_port"]))
        return SocketcandClientBus(
            p["can_channel"], p["can_host"], int(p["can_port"]), tcp_tune=True
        )
    elif iface in ("pcan", "kvaser", "vector", "slcan"):
        kw = {"bitrate": int(p["can_bitrate"])}
    return can.Bus(interface=iface, channel=p["can_channel"], **kw)


def _probe_tcp(host: str, port: int, timeout_s: float = 0.2) -> None:
    """Fail at once when no socketcand server listens at ``host:port``: python-can's
    client retries the connection for 10 s, which would stall the node's loop (and in a
    container the servo's) on every reconnect attempt."""
    import socket

    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        raise can.CanError(f"no socketcand server at {host}:{port}: {exc}") from exc
