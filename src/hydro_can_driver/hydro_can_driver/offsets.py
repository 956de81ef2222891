"""What the rig's sensors read beside the truth, and where the valve's hydraulic null lies.

One set of names for both sides of the bus: the CAN driver subtracts each offset from the
reading (and adds ``valve_null_m`` to every spool setpoint and subtracts it from the spool
actual, so the servo works in hydraulic terms), the emulated rig adds them (an uncalibrated
rig, for ``hydro calibrate`` and its tests). ``hydro calibrate`` measures them and writes
them as a parameter overlay for the driver (docs/rig-pc.md, first power-up).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hydro_model.paramspec import ParamSpec

__all__ = ["OFFSET_SPECS", "Offsets"]

_F = "float"

#: a reading is the true value plus its offset; the valve passes no flow at ``valve_null_m``
OFFSET_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "cap_pressure_offset_pa", _F, "Pa", "p+ sensor reading at zero gauge pressure", -1e6, 1e6,
        default=0.0,
    ),
    ParamSpec(
        "rod_pressure_offset_pa", _F, "Pa", "p- sensor reading at zero gauge pressure", -1e6, 1e6,
        default=0.0,
    ),
    ParamSpec(
        "piston_offset_m", _F, "m", "piston sensor reading in the pinned reference pose", -0.05,
        0.05, default=0.0,
    ),
    ParamSpec(
        "joint_offset_rad", _F, "rad", "joint encoder reading in the pinned reference pose",
        -3.2, 3.2, default=0.0,
    ),
    ParamSpec(
        "pendulum_offset_rad", _F, "rad", "pendulum encoder reading held upright in its jig",
        -3.2, 3.2, default=0.0,
    ),
    ParamSpec(
        "valve_null_m", _F, "m", "spool setpoint at which the valve passes no flow", -1e-3, 1e-3,
        default=0.0,
    ),
)  # fmt: skip


@dataclass(frozen=True)
class Offsets:
    """The six values of :data:`OFFSET_SPECS` (SI units)."""

    cap_pressure_offset_pa: float = 0.0
    rod_pressure_offset_pa: float = 0.0
    piston_offset_m: float = 0.0
    joint_offset_rad: float = 0.0
    pendulum_offset_rad: float = 0.0
    valve_null_m: float = 0.0

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> Offsets:
        return cls(**{s.name: float(values.get(s.name, 0.0)) for s in OFFSET_SPECS})

    def reading(
        self, cap_pa: float, rod_pa: float, piston_m: float, joint_rad: float, pendulum_rad: float
    ) -> tuple[float, float, float, float, float]:
        """What the sensors read for these true values."""
        return (
            cap_pa + self.cap_pressure_offset_pa,
            rod_pa + self.rod_pressure_offset_pa,
            piston_m + self.piston_offset_m,
            joint_rad + self.joint_offset_rad,
            pendulum_rad + self.pendulum_offset_rad,
        )
