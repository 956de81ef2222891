"""The planar two-link chain: link 1 (hydraulic joint, angle phi) and the pendulum (theta).

Angles are absolute, from upright, positive in the same sense. The cylinder pushes link 1
through a triangular lever: base pivot at ``lo1`` from the joint axis, rod-end pivot on
link 1 at ``lo2``, angle ``gamma0`` between them at ``phi = 0``. The same equations, compiled,
drive the SIL plant (``hydro_plant_sim.dynamics``; a test keeps the two in step).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .nominal import NominalParams
from .paramspec import ParamSpec, fields_from

__all__ = ["MECHANISM_SPECS", "ChainParams", "cylinder_geometry", "linearized_chain"]

_F = "float"

MECHANISM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("link_length_m", _F, "m", "joint axis to pendulum pivot l1", 1e-3, 10.0),
    ParamSpec("link_com_m", _F, "m", "joint axis to link-1 centre of mass lc1", 0.0, 10.0),
    ParamSpec("link_mass_kg", _F, "kg", "link-1 mass m1", 0.0, 1e3),
    ParamSpec(
        "link_inertia_kgm2", _F, "kg*m^2", "link-1 inertia about the joint axis I1", 1e-6, 1e3
    ),
    ParamSpec("lever_base_m", _F, "m", "joint axis to cylinder base pivot lo1", 1e-3, 10.0),
    ParamSpec("lever_link_m", _F, "m", "joint axis to rod-end pivot on link 1 lo2", 1e-3, 10.0),
    ParamSpec("lever_angle_rad", _F, "rad", "angle between lo1 and lo2 at phi = 0", 0.1, 3.04),
    ParamSpec("piston_mass_kg", _F, "kg", "piston and rod mass", 1e-3, 100.0),
    ParamSpec("gravity_m_s2", _F, "m/s^2", "gravitational acceleration", 0.0, 20.0),
)


@dataclass(frozen=True)
class ChainParams:
    """Typed view of :data:`MECHANISM_SPECS`."""

    link_length_m: float
    link_com_m: float
    link_mass_kg: float
    link_inertia_kgm2: float
    lever_base_m: float
    lever_link_m: float
    lever_angle_rad: float
    piston_mass_kg: float
    gravity_m_s2: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> ChainParams:
        """Build from a validated parameter mapping (extra keys are ignored)."""
        return cls(**fields_from(cls, values))


def cylinder_geometry(c: ChainParams, phi_rad: float) -> tuple[float, float]:
    """Piston displacement ``s(phi)`` [m] (0 at ``phi = 0``) and lever arm ``ds/dphi`` [m]."""
    a, b = c.lever_base_m, c.lever_link_m
    ell0 = math.sqrt(a * a + b * b - 2 * a * b * math.cos(c.lever_angle_rad))
    gam = c.lever_angle_rad + phi_rad
    ell = math.sqrt(a * a + b * b - 2 * a * b * math.cos(gam))
    return ell - ell0, a * b * math.sin(gam) / ell


def linearized_chain(c: ChainParams, nom: NominalParams) -> tuple[np.ndarray, np.ndarray]:
    """``A, B`` of the chain linearised at upright, state ``(phi, theta, dphi, dtheta)``.

    The input is the cylinder force ``F`` [N]; friction and damping are left out.
    """
    _, r = cylinder_geometry(c, 0.0)
    m2, l1, l2, g = nom.pendulum_mass_kg, c.link_length_m, nom.pendulum_com_m, c.gravity_m_s2
    mass = np.array(
        [
            [c.link_inertia_kgm2 + m2 * l1 * l1 + c.piston_mass_kg * r * r, m2 * l1 * l2],
            [m2 * l1 * l2, nom.pendulum_inertia_kgm2 + m2 * l2 * l2],
        ]
    )
    grav = np.diag([(c.link_mass_kg * c.link_com_m + m2 * l1) * g, m2 * l2 * g])
    minv = np.linalg.inv(mass)
    a = np.zeros((4, 4))
    a[0:2, 2:4] = np.eye(2)
    a[2:4, 0:2] = minv @ grav
    b = np.zeros((4, 1))
    b[2:4, 0] = minv @ np.array([r, 0.0])
    return a, b
