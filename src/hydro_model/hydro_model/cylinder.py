"""The nominal cylinder model, eqs. (1)-(7), as plain functions of typed parameters.

Conventions (docs/theory.md sec. 1-2): piston displacement ``s_m`` from mid-stroke, cap pressure
``p_cap_pa`` (p+), rod pressure ``p_rod_pa`` (p-), spool displacement ``u_m`` (the input),
driving force ``F = A+ p+ - A- p-`` [N].
"""

from __future__ import annotations

import math

from . import packed as pk
from .nominal import NominalParams

__all__ = [
    "EDGES",
    "casimir",
    "casimir_potential",
    "driving_force",
    "edge_gains",
    "edge_sources",
    "flows",
    "input_gain",
    "nominal_rhs",
    "orifice_gains",
    "stiffness",
    "volumes",
]


def volumes(p: NominalParams, s_m: float) -> tuple[float, float]:
    """Chamber volumes ``V+(s), V-(s)`` [m^3], eq. (1)."""
    return pk.volumes_nv(p.packed, s_m)


#: the metering edges, in the order :func:`edge_gains` returns them
EDGES = ("cap_supply", "cap_tank", "rod_supply", "rod_tank")


def edge_sources(reading: str) -> tuple[str, str, str, str]:
    """Which gain, ``"Cc+"`` or ``"Cc-"``, each of :data:`EDGES` carries in a reading."""
    if reading == "eq3":  # Cc+ on supply edges, Cc- on tank edges
        return "Cc+", "Cc-", "Cc+", "Cc-"
    return "Cc+", "Cc+", "Cc-", "Cc-"  # "table2": Cc+ for the cap side, Cc- for the rod side


def edge_gains(p: NominalParams) -> tuple[float, float, float, float]:
    """Flow gains (cap supply, cap tank, rod supply, rod tank) for the chosen reading."""
    gain = {"Cc+": p.cap_flow_gain, "Cc-": p.rod_flow_gain}
    a, b, c, d = (gain[src] for src in edge_sources(p.flow_gain_reading))
    return a, b, c, d


def orifice_gains(
    p: NominalParams, p_cap_pa: float, p_rod_pa: float, direction: float, guard_pa: float = 0.0
) -> tuple[float, float]:
    """``B+ = Q+/u`` and ``B- = Q-/u`` of eqs. (2)-(3) for a spool moving in ``direction``.

    ``direction > 0`` connects supply to cap and rod to tank, ``< 0`` the reverse, ``0``
    gives zero. Pressure drops below ``guard_pa`` are raised to it, so the gains stay
    positive when a pressure reaches ``P`` or 0 (the guard of docs/theory.md sec. 2).
    """
    return pk.orifice_gains_nv(p.packed, p_cap_pa, p_rod_pa, direction, guard_pa)


def flows(p: NominalParams, p_cap_pa: float, p_rod_pa: float, u_m: float) -> tuple[float, float]:
    """Valve flows ``Q+`` (into the cap) and ``Q-`` (out of the rod) [m^3/s], eqs. (2)-(3)."""
    b_cap, b_rod = orifice_gains(p, p_cap_pa, p_rod_pa, math.copysign(1.0, u_m) if u_m else 0.0)
    return b_cap * u_m, b_rod * u_m


def driving_force(p: NominalParams, p_cap_pa: float, p_rod_pa: float) -> float:
    """Driving force ``F = A+ p+ - A- p-`` [N]."""
    return pk.driving_force_nv(p.packed, p_cap_pa, p_rod_pa)


def stiffness(p: NominalParams, s_m: float) -> float:
    """Hydraulic stiffness ``k(s) = b+ A+^2/V+ + b- A-^2/V-`` [N/m] (below eq. 6)."""
    vc, vr = volumes(p, s_m)
    return (
        p.cap_bulk_modulus_pa * p.cap_area_m2**2 / vc
        + p.rod_bulk_modulus_pa * p.rod_area_m2**2 / vr
    )


def casimir_potential(p: NominalParams, s_m: float) -> float:
    """``K(s)`` with ``K' = k`` and ``K(0) = 0`` [N], closed form of docs/theory.md sec. 2."""
    return pk.casimir_potential_nv(p.packed, s_m)


def casimir(p: NominalParams, s_m: float, p_cap_pa: float, p_rod_pa: float) -> float:
    """The Casimir ``C_f = K(s) + F`` [N], eq. (5)."""
    return casimir_potential(p, s_m) + driving_force(p, p_cap_pa, p_rod_pa)


def input_gain(
    p: NominalParams,
    s_m: float,
    p_cap_pa: float,
    p_rod_pa: float,
    direction: float,
    guard_pa: float = 0.0,
) -> float:
    """``g_f = b+ A+ B+/V+ + b- A- B-/V-`` [N/(m*s)], eq. (6); ``dC_f/dt = g_f u``."""
    return pk.input_gain_nv(p.packed, s_m, p_cap_pa, p_rod_pa, direction, guard_pa)


def nominal_rhs(
    p: NominalParams,
    state: tuple[float, float, float, float],
    u_m: float,
    mass_kg: float,
    damping_ns_m: float,
    external_force_n: float = 0.0,
) -> tuple[float, float, float, float]:
    """Right-hand side of eq. (1) for ``state = (s, ds, p+, p-)``."""
    s, ds, pc, pr = state
    q_cap, q_rod = flows(p, pc, pr, u_m)
    vc, vr = volumes(p, s)
    dds = (-damping_ns_m * ds + driving_force(p, pc, pr) + external_force_n) / mass_kg
    dpc = p.cap_bulk_modulus_pa / vc * (-p.cap_area_m2 * ds + q_cap)
    dpr = p.rod_bulk_modulus_pa / vr * (p.rod_area_m2 * ds - q_rod)
    return ds, dds, dpc, dpr
