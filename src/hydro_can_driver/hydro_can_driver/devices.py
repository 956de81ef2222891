"""The rig's CANopen devices and what the CAN driver writes into each at bring-up.

Three devices (node ids, object dictionaries and timings in config/rig.yaml): the servo
valve (CiA 408: RPDO1 control word 0x6040 + spool setpoint 0x6300, TPDO1 status word 0x6041
+ spool actual 0x6301), the pressure transmitters (CiA 404: TPDO1 cap and rod pressure
0x9130:1-2, 1 Pa per count) and the position sensors (CiA 404: TPDO1 piston 0x9130:1 in um,
joint and pendulum encoders 0x7130:2-3). Every device sends its TPDO every cycle on its own
event timer (transmission type 254) and a heartbeat; the valve watches the driver's
heartbeat (0x1016) and the setpoint PDO's deadline (0x1400:5) and takes its configured fault
reaction on its own when either stops: the valve owns the last safe state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_model.paramspec import ParamSpec
from hydro_runtime.config_paths import find_config

from .pdo import pack_mapping

__all__ = [
    "CANOPEN_SPECS",
    "DRIVER_CANOPEN_SPECS",
    "FAULT_REACTIONS",
    "DeviceSetup",
    "SdoWrite",
    "default_eds",
    "rig_devices",
]

#: the devices' roles, and the message that proves each alive
ROLES = ("valve", "pressure sensors", "position sensors")

#: CiA 408 manufacturer-specific fault reaction values (object 0x2830 of config/canopen)
FAULT_REACTIONS = {"disabled": 1, "hold": 2}

_EDS = {
    "valve": "canopen/valve_cia408.eds",
    "pressure sensors": "canopen/pressure_cia404.eds",
    "position sensors": "canopen/position_cia404.eds",
}

#: node ids of the devices and the driver: the driver and the emulated rig read these
CANOPEN_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("valve_node_id", "int", "", "CANopen node id of the servo valve", 1, 127),
    ParamSpec("pressure_node_id", "int", "", "node id of the pressure transmitters", 1, 127),
    ParamSpec("position_node_id", "int", "", "node id of the position sensors", 1, 127),
    ParamSpec(
        "master_node_id",
        "int",
        "",
        "node id of the CAN driver's heartbeat (the valve watches it)",
        1,
        127,
    ),
)

#: the driver's CANopen parameters (timings, object dictionaries, the valve's reaction)
DRIVER_CANOPEN_SPECS: tuple[ParamSpec, ...] = (
    *CANOPEN_SPECS,
    ParamSpec(
        "valve_eds",
        "str",
        "",
        "the valve's EDS (default config/canopen/valve_cia408.eds)",
        default="",
    ),
    ParamSpec(
        "pressure_eds",
        "str",
        "",
        "the pressure transmitters' EDS (default: config/canopen)",
        default="",
    ),
    ParamSpec(
        "position_eds",
        "str",
        "",
        "the position sensors' EDS (default: config/canopen)",
        default="",
    ),
    ParamSpec(
        "pdo_period_s", "float", "s", "every device's TPDO cycle (its event timer)", 1e-3, 1.0
    ),
    ParamSpec(
        "setpoint_timeout_s",
        "float",
        "s",
        "the valve's setpoint-PDO deadline: no setpoint for this long and the valve takes its "
        "fault reaction by itself",
        1e-3,
        1.0,
    ),
    ParamSpec(
        "heartbeat_period_s",
        "float",
        "s",
        "the driver's and every device's heartbeat cycle",
        1e-3,
        10.0,
    ),
    ParamSpec(
        "heartbeat_timeout_s",
        "float",
        "s",
        "a heartbeat missing this long is a lost node (the valve's consumer time for the "
        "driver, the driver's for each device)",
        1e-3,
        60.0,
    ),
    ParamSpec(
        "valve_fault_reaction",
        "str",
        "",
        "where the valve goes on a fault it detects itself: its fail-safe spool (disabled) or "
        "its hold setpoint (hold)",
        choices=tuple(FAULT_REACTIONS),
    ),
    ParamSpec(
        "valve_control_mode",
        "int",
        "",
        "CiA 408 device control mode (2: spool position closed loop)",
        1,
        14,
        default=2,
    ),
    ParamSpec(
        "valve_extra_sdo",
        "str_list",
        "",
        "more writes at bring-up, each 0xINDEX:SUB=VALUE (a vendor's manufacturer-specific "
        "objects), read back like the rest",
        default=[],
    ),
    ParamSpec(
        "bootup_timeout_s",
        "float",
        "s",
        "bring-up: wait this long for each device's boot-up",
        0.1,
        600.0,
        default=5.0,
    ),
    ParamSpec(
        "sdo_timeout_s",
        "float",
        "s",
        "bring-up: an SDO answer that takes longer is lost (a device answers within ms; "
        "the margin is for a PC that stalls, and the emulated rig, whose devices answer on a "
        "Python thread)",
        0.01,
        10.0,
        default=1.0,
    ),
)


@dataclass(frozen=True)
class SdoWrite:
    """One object written at bring-up (and read back): ``value`` is its raw value."""

    index: int
    subindex: int
    value: int
    why: str

    @property
    def where(self) -> str:
        """``0xIIII:SS``."""
        return f"0x{self.index:04X}:{self.subindex:02X}"


@dataclass(frozen=True)
class DeviceSetup:
    """A device of the rig: its role, node id, object dictionary and configuration."""

    role: str
    node_id: int
    eds: Path
    writes: tuple[SdoWrite, ...]
    rpdo: tuple[int, ...]  # the receive PDO's mapping (empty: none)
    tpdo: tuple[int, ...]  # the transmit PDO's mapping


def default_eds(role: str) -> Path:
    """The EDS of config/canopen for the device ``role``."""
    return find_config(_EDS[role])


def _ms(seconds: float) -> int:
    return max(1, round(seconds * 1e3))


def _pdo_writes(
    comm: int, mapping: int, cob_id: int, words: Sequence[int], timer_ms: int, transmit: bool
) -> list[SdoWrite]:
    """Disable the PDO, map it, set its type and timer, enable it (CiA 301's order)."""
    name = "TPDO1" if transmit else "RPDO1"
    out = [SdoWrite(comm, 1, cob_id | 0x8000_0000, f"{name} off while it is mapped")]
    out.append(SdoWrite(mapping, 0, 0, f"{name} mapping cleared"))
    out += [
        SdoWrite(mapping, i, w, f"{name} carries 0x{w >> 16:04X}") for i, w in enumerate(words, 1)
    ]
    out.append(SdoWrite(mapping, 0, len(words), f"{name}: {len(words)} objects"))
    out.append(SdoWrite(comm, 2, 254, f"{name}: event-driven"))
    out.append(
        SdoWrite(
            comm,
            5,
            timer_ms,
            f"{name} every {timer_ms} ms" if transmit else f"the setpoint deadline, {timer_ms} ms",
        )
    )
    out.append(SdoWrite(comm, 1, cob_id, f"{name} on at COB-ID 0x{cob_id:03X}"))
    return out


def parse_extra(text: str) -> SdoWrite:
    """``0xINDEX:SUB=VALUE`` (any base Python reads) as an SDO write."""
    try:
        where, value = text.split("=", 1)
        index, sub = where.split(":", 1)
        return SdoWrite(int(index, 0), int(sub, 0), int(value, 0), f"valve_extra_sdo {text}")
    except ValueError as exc:
        raise ValueError(f"valve_extra_sdo entry {text!r}: expected 0xINDEX:SUB=VALUE") from exc


def rig_devices(p: Mapping[str, Any]) -> list[DeviceSetup]:
    """The three devices with what the driver writes into each (from its parameters)."""
    period = _ms(p["pdo_period_s"])
    hb = _ms(p["heartbeat_period_s"])
    timeout = _ms(p["heartbeat_timeout_s"])
    valve = p["valve_node_id"]
    rpdo = (pack_mapping(0x6040, 0, 16), pack_mapping(0x6300, 0, 16))
    valve_tpdo = (pack_mapping(0x6041, 0, 16), pack_mapping(0x6301, 0, 16))
    valve_writes = [
        SdoWrite(0x6042, 0, 1, "device mode: setpoints from the bus"),
        SdoWrite(0x6043, 0, int(p["valve_control_mode"]), "device control mode"),
        SdoWrite(0x2830, 0, FAULT_REACTIONS[p["valve_fault_reaction"]], "fault reaction"),
        SdoWrite(0x1029, 1, 1, "a communication error: no NMT change (the fault reaction acts)"),
        *_pdo_writes(0x1400, 0x1600, 0x200 + valve, rpdo, _ms(p["setpoint_timeout_s"]), False),
        *_pdo_writes(0x1800, 0x1A00, 0x180 + valve, valve_tpdo, period, True),
        SdoWrite(
            0x1016,
            1,
            (p["master_node_id"] << 16) | timeout,
            f"watch node {p['master_node_id']}'s heartbeat, {timeout} ms",
        ),
        SdoWrite(0x1017, 0, hb, f"heartbeat every {hb} ms"),
        *(parse_extra(t) for t in p["valve_extra_sdo"]),
    ]
    sensors = {
        "pressure sensors": (
            p["pressure_node_id"],
            (pack_mapping(0x9130, 1, 32), pack_mapping(0x9130, 2, 32)),
        ),
        "position sensors": (
            p["position_node_id"],
            (pack_mapping(0x9130, 1, 32), pack_mapping(0x7130, 2, 16), pack_mapping(0x7130, 3, 16)),
        ),
    }
    out = [
        DeviceSetup(
            "valve",
            valve,
            Path(p["valve_eds"]) if p["valve_eds"] else default_eds("valve"),
            tuple(valve_writes),
            rpdo,
            valve_tpdo,
        )
    ]
    for role, (node_id, words) in sensors.items():
        eds_key = "pressure_eds" if role.startswith("pressure") else "position_eds"
        writes = [
            *_pdo_writes(0x1800, 0x1A00, 0x180 + node_id, words, period, True),
            SdoWrite(0x1017, 0, hb, f"heartbeat every {hb} ms"),
        ]
        eds = Path(p[eds_key]) if p[eds_key] else default_eds(role)
        out.append(DeviceSetup(role, node_id, eds, tuple(writes), (), words))
    ids = [d.node_id for d in out] + [p["master_node_id"]]
    if len(set(ids)) != len(ids):
        raise ValueError(f"node ids must differ: valve, sensors and the driver have {ids}")
    return out
