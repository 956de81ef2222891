"""CANopen as the rig uses it: CiA 301 COB-IDs, NMT, EMCY codes, and the CiA 408 device
state machine of a fluid-power valve. Plain numbers and functions, no bus: the CAN driver
(the master) and the emulated devices (the slaves) share them.

CiA 408's device state machine (DSM), as a valve reports it in bits 0-3 of its status word
0x6041 (D disabled, H hold, M device mode active, R ready) and is driven through bits 0-3 of
its control word 0x6040 (D, H, M, and R: reset fault on a rising edge):

    INIT 1000 -> DISABLED 1001 (control D) -> HOLD 1011 (D H) -> ACTIVE 1111 (D H M)
    a fault: FAULT_REACTION 0111, then FAULT_DISABLED 0001 or FAULT_HOLD 0011 (the
    configured reaction); a rising R with the fault gone returns to DISABLED or HOLD.

In DISABLED, INIT and FAULT_DISABLED the spool sits at its hydraulic fail-safe position; in
HOLD and FAULT_HOLD it follows the hold setpoint 0x6314; only in ACTIVE the setpoint 0x6300.
"""

from __future__ import annotations

import math
from enum import IntEnum

__all__ = [
    "EMCY_HEARTBEAT",
    "EMCY_RESET",
    "EMCY_RPDO_TIMEOUT",
    "ENCODER_RAD",
    "NMT_OPERATIONAL",
    "NMT_PREOPERATIONAL",
    "NMT_STOPPED",
    "SPOOL_FULL_SCALE",
    "Nmt",
    "ValveState",
    "control_word",
    "emcy_id",
    "heartbeat_id",
    "rpdo1_id",
    "sdo_rx_id",
    "sdo_tx_id",
    "spool_counts",
    "spool_m_of",
    "state_of",
    "tpdo1_id",
]

#: CiA 408: +-16384 counts = +-100 % of the spool travel
SPOOL_FULL_SCALE = 16384
#: a 14-bit angle encoder (CiA 404 integer process value): 2 pi / 16384 rad per count
ENCODER_RAD = 2.0 * math.pi / 16384.0


def spool_counts(spool_m: float, limit_m: float) -> int:
    """A spool position [m] in CiA 408 counts (+-:data:`SPOOL_FULL_SCALE` = +-``limit_m``),
    rounded and clamped to the full scale."""
    return max(
        -SPOOL_FULL_SCALE, min(SPOOL_FULL_SCALE, round(spool_m / limit_m * SPOOL_FULL_SCALE))
    )


def spool_m_of(counts: int, limit_m: float) -> float:
    """CiA 408 spool counts as a position [m] (+-:data:`SPOOL_FULL_SCALE` = +-``limit_m``)."""
    return counts / SPOOL_FULL_SCALE * limit_m


def tpdo1_id(node_id: int) -> int:
    """COB-ID of a device's first transmit PDO (CiA 301 pre-defined connection set)."""
    return 0x180 + node_id


def rpdo1_id(node_id: int) -> int:
    """COB-ID of a device's first receive PDO."""
    return 0x200 + node_id


def heartbeat_id(node_id: int) -> int:
    """COB-ID of a node's heartbeat (and boot-up) message."""
    return 0x700 + node_id


def emcy_id(node_id: int) -> int:
    """COB-ID of a device's emergency message."""
    return 0x80 + node_id


def sdo_rx_id(node_id: int) -> int:
    """COB-ID the device's SDO server receives on."""
    return 0x600 + node_id


def sdo_tx_id(node_id: int) -> int:
    """COB-ID the device's SDO server answers on."""
    return 0x580 + node_id


class Nmt(IntEnum):
    """NMT command specifiers (the first byte of a COB-ID 0 frame)."""

    START = 0x01
    STOP = 0x02
    ENTER_PREOPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


#: NMT states as a heartbeat reports them (0 is the boot-up message)
NMT_BOOTUP, NMT_STOPPED, NMT_OPERATIONAL, NMT_PREOPERATIONAL = 0x00, 0x04, 0x05, 0x7F

#: EMCY error codes (CiA 301): reset / no error, heartbeat or life-guard error (a consumer
#: saw its producer stop), RPDO timeout (the setpoint PDO's deadline passed)
EMCY_RESET, EMCY_HEARTBEAT, EMCY_RPDO_TIMEOUT = 0x0000, 0x8130, 0x8250
#: device-specific: the spool does not follow its setpoint (control deviation)
EMCY_CONTROL_DEVIATION = 0xFF01


class ValveState(IntEnum):
    """CiA 408 DSM states, valued by the status word's R M H D bits."""

    NOT_READY = 0b0000
    INIT = 0b1000
    DISABLED = 0b1001
    HOLD = 0b1011
    ACTIVE = 0b1111
    FAULT_DISABLED = 0b0001
    FAULT_HOLD = 0b0011
    FAULT_REACTION = 0b0111

    @property
    def fault(self) -> bool:
        """A fault state: the ready bit is clear."""
        return self in (ValveState.FAULT_DISABLED, ValveState.FAULT_HOLD, ValveState.FAULT_REACTION)


#: control word bits (CiA 408): D, H, M, R
CW_DISABLED, CW_HOLD, CW_ACTIVE, CW_RESET_FAULT = 0x1, 0x2, 0x4, 0x8
#: status word bit 11: the control deviation is outside its window
SW_CONTROL_DEVIATION = 1 << 11


def control_word(target: ValveState, reset_fault: bool = False) -> int:
    """The control word that asks for ``target`` (DISABLED, HOLD or ACTIVE; anything else:
    0, the device's INIT); ``reset_fault`` sets R (a reset needs it to rise)."""
    bits = {
        ValveState.DISABLED: CW_DISABLED,
        ValveState.HOLD: CW_DISABLED | CW_HOLD,
        ValveState.ACTIVE: CW_DISABLED | CW_HOLD | CW_ACTIVE,
    }.get(target, 0)
    return bits | (CW_RESET_FAULT if reset_fault else 0)


def state_of(status_word: int) -> ValveState | None:
    """The DSM state a status word reports (None: bits 0-3 name no state)."""
    try:
        return ValveState(status_word & 0xF)
    except ValueError:
        return None
