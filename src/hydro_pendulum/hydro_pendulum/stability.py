"""Why the paper's balancer law ``F^d = K_theta theta`` cannot balance this chain.

Linearised at upright (:func:`hydro_model.linearized_chain`), with joint damping ``c_j``
on ``dphi`` and the force servo as its reference model ``F = F^d/(Tr s + 1)`` (what the
proposed servo achieves, docs/theory.md sec. 5), the closed loop of the paper's law has the
state ``(phi, theta, dphi, dtheta, F)``. Feeding back ``theta`` alone leaves the chain's
two modes undamped by the law: below ~5 N/deg a real or complex pole pair in the right
half-plane, above it a pair on the imaginary axis that the servo's lag pushes to the right
and joint damping only partly pulls back.
"""

from __future__ import annotations

import math

import numpy as np

from hydro_model import ChainParams, NominalParams, cylinder_geometry, linearized_chain

__all__ = ["paper_law_growth_rate", "paper_law_poles"]


def paper_law_poles(
    chain: ChainParams,
    nom: NominalParams,
    k_theta_n_deg: float,
    joint_damping_nms_rad: float,
    tr_s: float,
) -> np.ndarray:
    """Closed-loop poles [1/s] of ``F^d = K_theta theta`` on the linearised chain."""
    a, b = linearized_chain(chain, nom)
    _, r = cylinder_geometry(chain, 0.0)
    m2, l1, l2 = nom.pendulum_mass_kg, chain.link_length_m, nom.pendulum_com_m
    mass = np.array(
        [
            [chain.link_inertia_kgm2 + m2 * l1 * l1 + chain.piston_mass_kg * r * r, m2 * l1 * l2],
            [m2 * l1 * l2, nom.pendulum_inertia_kgm2 + m2 * l2 * l2],
        ]
    )
    cl = np.zeros((5, 5))
    cl[:4, :4] = a
    cl[:4, 4:5] = b
    cl[2:4, 2:4] -= np.linalg.inv(mass) @ np.diag([joint_damping_nms_rad, 0.0])
    cl[4, 1] = k_theta_n_deg * 180.0 / math.pi / tr_s  # K_theta is per degree
    cl[4, 4] = -1.0 / tr_s
    return np.linalg.eigvals(cl)


def paper_law_growth_rate(
    chain: ChainParams,
    nom: NominalParams,
    k_theta_n_deg: float,
    joint_damping_nms_rad: float,
    tr_s: float,
) -> float:
    """The largest real part of the poles [1/s]: > 0 means it falls (or rings up)."""
    return float(np.max(paper_law_poles(chain, nom, k_theta_n_deg, joint_damping_nms_rad,
                                        tr_s).real))  # fmt: skip
