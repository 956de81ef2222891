"""The nominal cylinder model's formulas over a packed parameter vector, written once.

:mod:`hydro_model.cylinder` calls these with :attr:`NominalParams.packed` (interpreted, as
the nodes run); a batched run compiles the same functions with numba
(``numba.extending.register_jitable``) and calls them with one packed row per run. Plain
arithmetic and ``math`` only, so both give the same IEEE results.

The vector (``PACKED``: index -> field): areas, pipe volumes, half stroke, bulk moduli,
supply pressure and the four metering-edge gains of the chosen reading (eq. 3 or Table II).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = [
    "N_NOMINAL",
    "PACKED",
    "casimir_potential_nv",
    "driving_force_nv",
    "input_gain_nv",
    "orifice_gains_nv",
    "volumes_nv",
]

I_AC = 0  # cap area A+ [m^2]
I_AR = 1  # rod area A- [m^2]
I_VPC = 2  # cap pipe volume [m^3]
I_VPR = 3  # rod pipe volume [m^3]
I_HALF = 4  # half stroke L/2 [m]
I_BC = 5  # cap bulk modulus [Pa]
I_BR = 6  # rod bulk modulus [Pa]
I_PS = 7  # supply pressure P [Pa]
I_K_CS = 8  # metering-edge gains: cap supply, cap tank, rod supply, rod tank
I_K_CT = 9
I_K_RS = 10
I_K_RT = 11
N_NOMINAL = 12
#: what each index of the packed vector holds
PACKED = (
    "cap_area_m2",
    "rod_area_m2",
    "cap_pipe_volume_m3",
    "rod_pipe_volume_m3",
    "half_stroke_m",
    "cap_bulk_modulus_pa",
    "rod_bulk_modulus_pa",
    "supply_pressure_pa",
    "cap_supply_gain",
    "cap_tank_gain",
    "rod_supply_gain",
    "rod_tank_gain",
)


def volumes_nv(nv: Sequence[float], s_m: float) -> tuple[float, float]:
    """Chamber volumes ``V+(s), V-(s)`` [m^3], eq. (1)."""
    half = nv[I_HALF]
    return nv[I_VPC] + nv[I_AC] * (half + s_m), nv[I_VPR] + nv[I_AR] * (half - s_m)


def driving_force_nv(nv: Sequence[float], p_cap_pa: float, p_rod_pa: float) -> float:
    """Driving force ``F = A+ p+ - A- p-`` [N]."""
    return nv[I_AC] * p_cap_pa - nv[I_AR] * p_rod_pa


def casimir_potential_nv(nv: Sequence[float], s_m: float) -> float:
    """``K(s)`` with ``K' = k`` and ``K(0) = 0`` [N], closed form of docs/theory.md sec. 2."""
    vc, vr = volumes_nv(nv, s_m)
    vc0, vr0 = volumes_nv(nv, 0.0)
    return nv[I_BC] * nv[I_AC] * math.log(vc / vc0) - nv[I_BR] * nv[I_AR] * math.log(vr / vr0)


def orifice_gains_nv(
    nv: Sequence[float], p_cap_pa: float, p_rod_pa: float, direction: float, guard_pa: float
) -> tuple[float, float]:
    """``B+ = Q+/u`` and ``B- = Q-/u`` of eqs. (2)-(3) for a spool moving in ``direction``
    (see :func:`hydro_model.cylinder.orifice_gains`)."""
    if direction == 0.0:
        return 0.0, 0.0
    ps = nv[I_PS]
    if direction > 0.0:
        return (
            nv[I_K_CS] * math.sqrt(max(ps - p_cap_pa, guard_pa)),
            nv[I_K_RT] * math.sqrt(max(p_rod_pa, guard_pa)),
        )
    return (
        nv[I_K_CT] * math.sqrt(max(p_cap_pa, guard_pa)),
        nv[I_K_RS] * math.sqrt(max(ps - p_rod_pa, guard_pa)),
    )


def input_gain_nv(
    nv: Sequence[float],
    s_m: float,
    p_cap_pa: float,
    p_rod_pa: float,
    direction: float,
    guard_pa: float,
) -> float:
    """``g_f = b+ A+ B+/V+ + b- A- B-/V-`` [N/(m*s)], eq. (6); ``dC_f/dt = g_f u``."""
    b_cap, b_rod = orifice_gains_nv(nv, p_cap_pa, p_rod_pa, direction, guard_pa)
    vc, vr = volumes_nv(nv, s_m)
    return nv[I_BC] * nv[I_AC] * b_cap / vc + nv[I_BR] * nv[I_AR] * b_rod / vr
