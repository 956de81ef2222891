"""Table II of the paper: the nominal (identified) cylinder, uncertainty factor and pendulum.

These are the values the servo believes. The SIL plant starts from the same geometry but
has its own "true" hose, valve and flow-gain parameters (see ``hydro_plant_sim.params``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from .paramspec import ParamSpec, fields_from

__all__ = ["NOMINAL_SPECS", "SPOOL_LIMIT_SPEC", "TR_SPEC", "NominalParams", "UncertaintyFactor"]

_T2 = "Table II"

NOMINAL_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("cap_stroke_m", "float", "m", f"cap-side stroke L+ ({_T2})", 1e-3, 1.0),
    ParamSpec("rod_stroke_m", "float", "m", f"rod-side stroke L- ({_T2})", 1e-3, 1.0),
    ParamSpec("cap_area_m2", "float", "m^2", f"cap area A+ ({_T2})", 1e-6, 1e-1),
    ParamSpec("rod_area_m2", "float", "m^2", f"rod area A- ({_T2})", 1e-6, 1e-1),
    ParamSpec("cap_pipe_volume_m3", "float", "m^3", f"cap pipe volume V+min ({_T2})", 1e-7, 1e-2),
    ParamSpec("rod_pipe_volume_m3", "float", "m^3", f"rod pipe volume V-min ({_T2})", 1e-7, 1e-2),
    ParamSpec("cap_bulk_modulus_pa", "float", "Pa", f"cap bulk modulus b+ ({_T2})", 1e6, 3e9),
    ParamSpec("rod_bulk_modulus_pa", "float", "Pa", f"rod bulk modulus b- ({_T2})", 1e6, 3e9),
    ParamSpec("cap_flow_gain", "float", "m^2/(s*sqrt(Pa))", f"flow gain Cc+ ({_T2})", 1e-7, 1e-1),
    ParamSpec("rod_flow_gain", "float", "m^2/(s*sqrt(Pa))", f"flow gain Cc- ({_T2})", 1e-7, 1e-1),
    ParamSpec("supply_pressure_pa", "float", "Pa", f"source pressure P ({_T2})", 1e5, 1e8),
    ParamSpec(
        "flow_gain_reading",
        "str",
        "",
        "which edges Cc+/Cc- belong to: 'eq3' = supply/tank edges as eq. (3) is printed, "
        "'table2' = cap/rod side as Table II labels them (docs/theory.md sec. 1)",
        choices=("eq3", "table2"),
    ),
    ParamSpec("u1_s", "float", "s", f"uncertainty factor time constant u1 ({_T2})", 1e-6, 10.0),
    ParamSpec("u2", "float", "", f"uncertainty factor ratio u2 in (0, 1) ({_T2})", 1e-6, 0.999),
    ParamSpec("u3", "float", "", f"uncertainty factor DC gain u3 ({_T2})", 1e-3, 1e3),
    ParamSpec("pendulum_mass_kg", "float", "kg", f"pendulum mass m2 ({_T2})", 1e-3, 100.0),
    ParamSpec(
        "pendulum_com_m", "float", "m", f"pivot to pendulum centre of mass l2 ({_T2})", 1e-3, 10.0
    ),
    ParamSpec(
        "pendulum_inertia_kgm2",
        "float",
        "kg*m^2",
        f"pendulum moment of inertia about its centre of mass I2 ({_T2})",
        0.0,
        100.0,
    ),
)

SPOOL_LIMIT_SPEC = ParamSpec(
    "spool_limit_m", "float", "m", "valve spool travel limit (+-): plant and servo", 1e-6, 1e-1
)

TR_SPEC = ParamSpec(
    "tr_s",
    "float",
    "s",
    "reference time constant Tr of the proposed servo, C_f/C_f^d = "
    "1/(Tr s + 1): servo design and the balancer's inner-loop model",
    1e-4,
    10.0,
    tunable=True,
)


@dataclass(frozen=True)
class UncertaintyFactor:
    """The uncertainty factor of eq. (8): ``(u1 u2 u3 s + u3) / (u1 s + 1)``."""

    u1_s: float
    u2: float
    u3: float

    @property
    def pole_rad_s(self) -> float:
        """Pole ``1/u1`` [rad/s]."""
        return 1.0 / self.u1_s

    @property
    def zero_rad_s(self) -> float:
        """Zero ``1/(u1 u2)`` [rad/s]."""
        return 1.0 / (self.u1_s * self.u2)

    def num_den(self) -> tuple[list[float], list[float]]:
        """Numerator and denominator coefficients in descending powers of ``s``."""
        return [self.u1_s * self.u2 * self.u3, self.u3], [self.u1_s, 1.0]


@dataclass(frozen=True)
class NominalParams:
    """Typed view of :data:`NOMINAL_SPECS` (SI units throughout)."""

    cap_stroke_m: float
    rod_stroke_m: float
    cap_area_m2: float
    rod_area_m2: float
    cap_pipe_volume_m3: float
    rod_pipe_volume_m3: float
    cap_bulk_modulus_pa: float
    rod_bulk_modulus_pa: float
    cap_flow_gain: float
    rod_flow_gain: float
    supply_pressure_pa: float
    flow_gain_reading: str
    u1_s: float
    u2: float
    u3: float
    pendulum_mass_kg: float
    pendulum_com_m: float
    pendulum_inertia_kgm2: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> NominalParams:
        """Build from a validated parameter mapping (extra keys are ignored)."""
        return cls(**fields_from(cls, values))

    @property
    def stroke_m(self) -> float:
        """Total stroke ``L = L+ + L-`` [m]."""
        return self.cap_stroke_m + self.rod_stroke_m

    @property
    def uncertainty(self) -> UncertaintyFactor:
        """The identified uncertainty factor (u1, u2, u3)."""
        return UncertaintyFactor(self.u1_s, self.u2, self.u3)

    @cached_property
    def packed(self) -> tuple[float, ...]:
        """The cylinder's values as the formulas of :mod:`hydro_model.packed` read them."""
        from .cylinder import edge_gains

        return (
            self.cap_area_m2,
            self.rod_area_m2,
            self.cap_pipe_volume_m3,
            self.rod_pipe_volume_m3,
            0.5 * self.stroke_m,
            self.cap_bulk_modulus_pa,
            self.rod_bulk_modulus_pa,
            self.supply_pressure_pa,
            *edge_gains(self),
        )
