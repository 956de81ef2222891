"""The rig's CAN database for CAN tools (``config/rig.dbc``), generated from the CANopen
configuration the driver writes: the PDOs of :func:`~hydro_can_driver.devices.rig_devices`
with their objects' data types from the EDS files, scaled to SI (or %), plus NMT,
heartbeats and EMCYs. The driver itself decodes with the mappings it read back from the
devices (:mod:`hydro_can_driver.pdo`); this file is for ``cantools monitor``, Vector or
PCAN tools, and for decoding CAN logs.

Regenerate after changing node ids or mappings::

    python -m hydro_can_driver.dbc --out config/rig.dbc
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from canopen.objectdictionary import ObjectDictionary, datatypes, import_od
from cantools.database.can import Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion

from .cia import ENCODER_RAD, SPOOL_FULL_SCALE, emcy_id, heartbeat_id, rpdo1_id, tpdo1_id
from .devices import DeviceSetup, rig_devices
from .pdo import od_variable

__all__ = ["SIGNALS", "main", "rig_database"]

_SPOOL_PCT = 100.0 / SPOOL_FULL_SCALE

#: (role, index, subindex) -> signal name, scale to the unit, unit
SIGNALS: dict[tuple[str, int, int], tuple[str, float, str]] = {
    ("valve", 0x6040, 0): ("ControlWord", 1.0, ""),
    ("valve", 0x6300, 0): ("SpoolSetpoint", _SPOOL_PCT, "%"),
    ("valve", 0x6041, 0): ("StatusWord", 1.0, ""),
    ("valve", 0x6301, 0): ("SpoolActual", _SPOOL_PCT, "%"),
    ("pressure sensors", 0x9130, 1): ("CapPressure", 1.0, "Pa"),
    ("pressure sensors", 0x9130, 2): ("RodPressure", 1.0, "Pa"),
    ("position sensors", 0x9130, 1): ("Piston", 1e-6, "m"),
    ("position sensors", 0x7130, 2): ("Joint", ENCODER_RAD, "rad"),
    ("position sensors", 0x7130, 3): ("Pendulum", ENCODER_RAD, "rad"),
}

_NODE = {"valve": "VALVE", "pressure sensors": "PSENS", "position sensors": "POS"}
_SIGNED = (datatypes.INTEGER8, datatypes.INTEGER16, datatypes.INTEGER32)


def _signals(
    dev: DeviceSetup, od: ObjectDictionary, words: Sequence[int], receiver: str
) -> list[Signal]:
    out, start = [], 0
    for w in words:
        index, sub, bits = w >> 16, (w >> 8) & 0xFF, w & 0xFF
        var = od_variable(od, index, sub)
        signed = var.data_type in _SIGNED
        name, scale, unit = SIGNALS.get(
            (dev.role, index, sub), (f"Obj{index:04X}sub{sub}", 1.0, "")
        )
        out.append(
            Signal(
                name,
                start,
                bits,
                is_signed=signed,
                conversion=BaseConversion.factory(scale=scale, offset=0),
                unit=unit or None,
                receivers=[receiver],
                comment=f"0x{index:04X}:{sub:02X} {var.name}",
            )
        )
        start += bits
    return out


def _byte(name: str, receivers: list[str]) -> Signal:
    return Signal(name, 0, 8, receivers=receivers)


def rig_database(p: Mapping[str, Any]) -> Database:
    """The database of the rig the driver parameters ``p`` configure."""
    devices = rig_devices(p)
    nodes = ["DRIVER", *(_NODE[d.role] for d in devices)]
    period_ms = max(1, round(float(p["pdo_period_s"]) * 1e3))
    hb_ms = max(1, round(float(p["heartbeat_period_s"]) * 1e3))
    msgs = [
        Message(
            0,
            "NMT",
            2,
            [
                Signal("Command", 0, 8, receivers=nodes[1:]),
                Signal("NodeId", 8, 8, receivers=nodes[1:]),
            ],
            senders=["DRIVER"],
            comment="NMT: 1 start, 2 stop, 128 pre-operational, 129 reset node, 130 reset "
            "communication; node id 0 addresses every node",
        ),
        Message(
            heartbeat_id(int(p["master_node_id"])),
            "DriverHeartbeat",
            1,
            [_byte("NmtState", nodes[1:])],
            senders=["DRIVER"],
            cycle_time=hb_ms,
            comment="the driver's heartbeat; the valve's consumer 0x1016 watches it",
        ),
    ]
    for dev in devices:
        node = _NODE[dev.role]
        od = import_od(str(dev.eds), dev.node_id)
        stem = "".join(w.capitalize() for w in dev.role.split())
        msgs.append(
            Message(
                tpdo1_id(dev.node_id),
                f"{stem}Tpdo1",
                sum(w & 0xFF for w in dev.tpdo) // 8,
                _signals(dev, od, dev.tpdo, "DRIVER"),
                senders=[node],
                cycle_time=period_ms,
                comment=f"TPDO1 of the {dev.role} (node {dev.node_id})",
            )
        )
        if dev.rpdo:
            msgs.append(
                Message(
                    rpdo1_id(dev.node_id),
                    f"{stem}Rpdo1",
                    sum(w & 0xFF for w in dev.rpdo) // 8,
                    _signals(dev, od, dev.rpdo, node),
                    senders=["DRIVER"],
                    cycle_time=period_ms,
                    comment=f"RPDO1 of the {dev.role}: the driver's control word and setpoint",
                )
            )
        msgs.append(
            Message(
                heartbeat_id(dev.node_id),
                f"{stem}Heartbeat",
                1,
                [_byte("NmtState", ["DRIVER"])],
                senders=[node],
                cycle_time=hb_ms,
                comment="0 boot-up, 4 stopped, 5 operational, 127 pre-operational",
            )
        )
        msgs.append(
            Message(
                emcy_id(dev.node_id),
                f"{stem}Emcy",
                8,
                [
                    Signal("ErrorCode", 0, 16, receivers=["DRIVER"]),
                    Signal("ErrorRegister", 16, 8, receivers=["DRIVER"]),
                    Signal("Vendor", 24, 40, receivers=["DRIVER"]),
                ],
                senders=[node],
                comment="EMCY (CiA 301): 0x0000 reset, 0x8130 heartbeat lost, 0x8250 RPDO timeout",
            )
        )
    msgs.sort(key=lambda msg: msg.frame_id)
    return Database(msgs, [Node(n) for n in nodes], version="hydro rig CANopen")


def _driver_params(params: Sequence[Path]) -> dict[str, Any]:
    from hydro_runtime.entry import parse_ros_args, resolve_params

    from .node import CanDriverNode

    argv = ["--ros-args", *(a for f in params for a in ("--params-file", str(f)))]
    return resolve_params(CanDriverNode, parse_ros_args(argv))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hydro_can_driver.dbc [--params FILE] [--out FILE]``."""
    ap = argparse.ArgumentParser(
        prog="python -m hydro_can_driver.dbc",
        description="Write the rig's CAN database (DBC) from the driver's CANopen "
        "configuration (default: config/rig.yaml) to --out, or print it.",
    )
    ap.add_argument("--params", type=Path, action="append", default=[], help="parameter file")
    ap.add_argument("--out", type=Path, help="DBC file to write (default: stdout)")
    a = ap.parse_args(argv)
    text = rig_database(_driver_params(a.params)).as_dbc_string()
    if a.out:
        a.out.write_text(text)
    else:
        print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
