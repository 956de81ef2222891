"""One sample of a balancer law, written once for the node and for batched runs.

:class:`~hydro_pendulum.balancer.Balancer` calls :func:`balancer_step` interpreted; a
batched run compiles the same function with numba and calls it with one row of arrays per
run (``numba.extending.register_jitable``). Plain arithmetic on floats and float arrays,
so both give the same IEEE results.

``cfg`` (indices ``C_*``): the law (its index in ``BALANCER_LAWS``), ``K_theta`` [N/deg],
``K_theta_dot`` [N s/deg], ``|F^d|`` limit [N], give-up angle [deg], the rate estimates'
filter factor and sample time [s], the output filter's factor (1: none). ``gain``: the LQR
gain on ``(phi, theta, dphi, dtheta, F)``. ``state`` (indices ``S_*``): per angle whether a
sample came, the previous sample and the rate estimate; gave up; the output filter's.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["N_CFG", "N_STATE", "balancer_step", "rate_step"]

LAW_PAPER = 0.0
LAW_PAPER_PD = 1.0
LAW_LQR = 2.0

C_LAW = 0
C_K_THETA = 1
C_K_THETA_DOT = 2
C_FORCE_LIMIT = 3
C_ANGLE_LIMIT = 4
C_RATE_ALPHA = 5
C_DT = 6
C_OUT_ALPHA = 7
N_CFG = 8

S_PHI = 0  # seen, previous, rate: 0, 1, 2
S_THETA = 3  # seen, previous, rate: 3, 4, 5
S_GAVE_UP = 6
S_OUT_SEEN = 7
S_OUT = 8
N_STATE = 9


def rate_step(cfg: Any, state: Any, at: int, x: float) -> float:
    """Finite difference of a sampled angle, first-order low-passed; its state at
    ``state[at:at + 3]`` (seen, previous sample, estimate)."""
    if state[at] != 0.0:
        state[at + 2] += cfg[C_RATE_ALPHA] * ((x - state[at + 1]) / cfg[C_DT] - state[at + 2])
    state[at] = 1.0
    state[at + 1] = x
    return state[at + 2]


def balancer_step(
    cfg: Any, gain: Any, state: Any, phi_rad: float, theta_rad: float, force_n: float
) -> float:
    """Desired driving force ``F^d`` [N] for the sampled angles and the measured force
    (docs/theory.md sec. 8): the law, saturated; 0 for good once past the angle limit."""
    dphi = rate_step(cfg, state, S_PHI, phi_rad)
    dtheta = rate_step(cfg, state, S_THETA, theta_rad)
    if state[S_GAVE_UP] != 0.0 or abs(math.degrees(theta_rad)) > cfg[C_ANGLE_LIMIT]:
        state[S_GAVE_UP] = 1.0
        return 0.0
    law = cfg[C_LAW]
    if law == LAW_PAPER:
        f = cfg[C_K_THETA] * math.degrees(theta_rad)
    elif law == LAW_PAPER_PD:
        f = cfg[C_K_THETA] * math.degrees(theta_rad) + cfg[C_K_THETA_DOT] * math.degrees(dtheta)
    else:
        f = -(
            gain[0] * phi_rad
            + gain[1] * theta_rad
            + gain[2] * dphi
            + gain[3] * dtheta
            + gain[4] * force_n
        )
    lim = cfg[C_FORCE_LIMIT]
    f = max(-lim, min(lim, f))
    alpha = cfg[C_OUT_ALPHA]
    if alpha < 1.0:  # first-order low-pass: F_F would amplify this noise
        if state[S_OUT_SEEN] == 0.0:
            state[S_OUT_SEEN] = 1.0
            state[S_OUT] = f
        else:
            state[S_OUT] = state[S_OUT] + alpha * (f - state[S_OUT])
        f = state[S_OUT]
    return f
