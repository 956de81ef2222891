"""Equations of the SIL plant and their fixed-step RK4 integrator (numba-compiled).

State vector ``x`` (SI units)::

    0 spool_m   1 spool_rate_m_s   2 phi_rad   3 theta_rad   4 phi_rate   5 theta_rate
    then, per side (cap first, rod second): N+1 node pressures [Pa] from the valve end
    to the cylinder port, N line flows [m^3/s] (positive from valve towards cylinder) and
    N unsteady-friction flows [m^3/s] (see below).

Hydraulics: each hose is N lumped segments (compressibility, fluid inertia, laminar wall
friction); the last node includes the cylinder chamber, whose volume follows eq. (1).
Node pressures obey ``dp/dt = b/V (sum q - dV/dt)`` as in eq. (1); line momentum is
``I dq/dt = pi(p_a) - pi(p_b) - R q - R_u (q - q_u)`` with ``pi(p) = b (exp(p/b) - 1)``
(= p within 2.5 % at P), the choice for which the model is exactly passive with the storage
``sum V (b (exp(p/b) - 1) - p)`` (see :func:`energy`). ``R`` is steady laminar friction;
``R_u`` in parallel with an inertance ``R_u tau_u`` (``dq_u/dt = (q - q_u)/tau_u``) is the
frequency-dependent wall friction: steady flow sees ``R`` only, flow oscillating faster than
``1/tau_u`` sees ``R + R_u`` (a one-term approximation of unsteady laminar friction).
Valve flows are eqs. (2)-(3) with the square root smoothed below
``orifice_transition_pa`` (laminar region).

Mechanics: planar vertical two-link chain with absolute angles from upright, link 1 driven
by the cylinder through a triangular lever, the pendulum on its tip; full nonlinear
rigid-body equations (gravity, centrifugal and Coriolis terms).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "N_PRM",
    "cylinder_geometry",
    "derivative",
    "energy",
    "rk4_tick",
    "side_offset",
    "state_size",
]

# indices into the packed parameter vector
P_SUPPLY = 0
P_BC = 1  # cap bulk modulus
P_BR = 2
P_AC = 3
P_AR = 4
P_SMAX = 5  # L+ : upper end of travel of s
P_HALF = 6  # L/2
P_SMIN = 7  # L- : lower end of travel is -L-
P_K_CS = 8  # cap supply-edge gain (true)
P_K_CT = 9
P_K_RS = 10
P_K_RT = 11
P_LEAK = 12  # laminar leakage per edge [m^3/(s Pa)]
P_DPT = 13  # orifice transition [Pa]
P_UMAX = 14
P_WV = 15  # valve natural frequency [rad/s]
P_ZV = 16
P_NSEG = 17
P_VSEG_C = 18
P_VSEG_R = 19
P_INERT = 20  # line inertance per segment [Pa s^2/m^3]
P_RES = 21  # line resistance per segment [Pa s/m^3]
P_MP = 22
P_DV = 23
P_FC = 24
P_VC = 25
P_KST = 26
P_CST = 27
P_L1 = 28
P_LC1 = 29
P_M1 = 30
P_I1 = 31
P_LO1 = 32
P_LO2 = 33
P_GAM0 = 34
P_CJ = 35
P_CP = 36
P_G = 37
P_M2 = 38
P_L2 = 39
P_I2 = 40
P_ELL0 = 41
P_RES_U = 42  # unsteady wall-friction resistance per segment [Pa s/m^3]
P_TAU_U = 43  # its time constant [s]
N_PRM = 44


@njit(cache=True)
def side_offset(side: int, n: int) -> int:
    """Index of the first node pressure of a side (0 cap, 1 rod) with ``n`` segments."""
    return 6 + side * (3 * n + 1)


def state_size(n: int) -> int:
    """Length of the state vector for ``n`` segments per hose."""
    return 6 + 2 * (3 * n + 1)


@njit(cache=True)
def cylinder_geometry(prm: np.ndarray, phi: float) -> tuple[float, float, float]:
    """Piston displacement ``s`` [m], lever arm ``ds/dphi`` [m] and its derivative [m]."""
    a = prm[P_LO1] * prm[P_LO2]
    gam = prm[P_GAM0] + phi
    ell = math.sqrt(prm[P_LO1] ** 2 + prm[P_LO2] ** 2 - 2.0 * a * math.cos(gam))
    r = a * math.sin(gam) / ell
    rp = a * math.cos(gam) / ell - r * r / ell
    return ell - prm[P_ELL0], r, rp


@njit(cache=True)
def _ssqrt(dp: float, dpt: float) -> float:
    """Signed square root, linear below the transition ``dpt`` (smooth everywhere)."""
    return dp / (dp * dp + dpt * dpt) ** 0.25


@njit(cache=True)
def derivative(x: np.ndarray, u_cmd: float, prm: np.ndarray, locked: bool, dx: np.ndarray) -> None:
    """Write ``dx/dt`` for state ``x`` and spool command ``u_cmd`` [m] into ``dx``."""
    n = int(prm[P_NSEG])
    ps = prm[P_SUPPLY]
    umax = prm[P_UMAX]
    # valve spool: second order towards the saturated command
    uc = min(max(u_cmd, -umax), umax)
    xv = x[0]
    wv = prm[P_WV]
    dx[0] = x[1]
    dx[1] = wv * wv * (uc - xv) - 2.0 * prm[P_ZV] * wv * x[1]
    # mechanism kinematics
    phi, th, dphi, dth = x[2], x[3], x[4], x[5]
    s, r, rp = cylinder_geometry(prm, phi)
    sd = 0.0 if locked else r * dphi
    # offsets
    oc = side_offset(0, n)
    orr = side_offset(1, n)
    pc0 = x[oc]
    pr0 = x[orr]
    dpt = prm[P_DPT]
    # valve flows into each line, eqs. (2)-(3)
    if xv >= 0.0:
        qc = prm[P_K_CS] * xv * _ssqrt(ps - pc0, dpt)
        qr = -prm[P_K_RT] * xv * _ssqrt(pr0, dpt)
    else:
        qc = prm[P_K_CT] * xv * _ssqrt(pc0, dpt)
        qr = -prm[P_K_RS] * xv * _ssqrt(ps - pr0, dpt)
    leak = prm[P_LEAK]
    qc += leak * (ps - 2.0 * pc0)
    qr += leak * (ps - 2.0 * pr0)
    inert = prm[P_INERT]
    res = prm[P_RES]
    res_u = prm[P_RES_U]
    tau_u = prm[P_TAU_U]
    for side in range(2):
        if side == 0:
            op, b, vseg, qin = oc, prm[P_BC], prm[P_VSEG_C], qc
            vch = prm[P_AC] * (prm[P_HALF] + s)
            dvch = prm[P_AC] * sd
        else:
            op, b, vseg, qin = orr, prm[P_BR], prm[P_VSEG_R], qr
            vch = prm[P_AR] * (prm[P_HALF] - s)
            dvch = -prm[P_AR] * sd
        oq = op + n + 1
        ou = oq + n
        # line momentum, with steady and unsteady wall friction (pi of each node once)
        pa = b * (math.exp(x[op] / b) - 1.0)
        for i in range(n):
            pb = b * (math.exp(x[op + i + 1] / b) - 1.0)
            q = x[oq + i]
            dq_u = q - x[ou + i]
            dx[oq + i] = (pa - pb - res * q - res_u * dq_u) / inert
            dx[ou + i] = dq_u / tau_u
            pa = pb
        # node continuity
        dx[op] = b / (0.5 * vseg) * (qin - x[oq])
        for i in range(1, n):
            dx[op + i] = b / vseg * (x[oq + i - 1] - x[oq + i])
        vlast = 0.5 * vseg + max(vch, 1e-9)
        dx[op + n] = b / vlast * (x[oq + n - 1] - dvch)
    if locked:
        dx[2] = 0.0
        dx[3] = 0.0
        dx[4] = 0.0
        dx[5] = 0.0
        return
    # cylinder force along its axis
    f_hyd = prm[P_AC] * x[oc + n] - prm[P_AR] * x[orr + n]
    f_fric = -prm[P_DV] * sd - prm[P_FC] * math.tanh(sd / prm[P_VC])
    f_stop = 0.0
    if s > prm[P_SMAX]:
        f_stop = -prm[P_KST] * (s - prm[P_SMAX]) - prm[P_CST] * sd
    elif s < -prm[P_SMIN]:
        f_stop = prm[P_KST] * (-prm[P_SMIN] - s) - prm[P_CST] * sd
    f_cyl = f_hyd + f_fric + f_stop
    m2, l1, l2, g = prm[P_M2], prm[P_L1], prm[P_L2], prm[P_G]
    mp = prm[P_MP]
    c12 = math.cos(phi - th)
    s12 = math.sin(phi - th)
    m11 = prm[P_I1] + m2 * l1 * l1 + mp * r * r
    m12 = m2 * l1 * l2 * c12
    m22 = prm[P_I2] + m2 * l2 * l2
    rel = prm[P_CP] * (dth - dphi)
    tau1 = r * f_cyl + (prm[P_M1] * prm[P_LC1] + m2 * l1) * g * math.sin(phi)
    tau1 += -prm[P_CJ] * dphi + rel
    tau2 = m2 * l2 * g * math.sin(th) - rel
    rhs1 = tau1 - m2 * l1 * l2 * s12 * dth * dth - mp * r * rp * dphi * dphi
    rhs2 = tau2 + m2 * l1 * l2 * s12 * dphi * dphi
    det = m11 * m22 - m12 * m12
    dx[2] = dphi
    dx[3] = dth
    dx[4] = (m22 * rhs1 - m12 * rhs2) / det
    dx[5] = (m11 * rhs2 - m12 * rhs1) / det


@njit(cache=True)
def _limit(x: np.ndarray, prm: np.ndarray) -> None:
    """Hard limits after each substep: spool travel, pressures in [0, P]."""
    umax = prm[P_UMAX]
    if x[0] > umax:
        x[0] = umax
        x[1] = min(x[1], 0.0)
    elif x[0] < -umax:
        x[0] = -umax
        x[1] = max(x[1], 0.0)
    n = int(prm[P_NSEG])
    ps = prm[P_SUPPLY]
    for side in range(2):
        op = side_offset(side, n)
        for i in range(n + 1):
            p = x[op + i]
            if p < 0.0:
                x[op + i] = 0.0
            elif p > ps:
                x[op + i] = ps


@njit(cache=True)
def rk4_tick(
    x: np.ndarray, u_cmd: float, prm: np.ndarray, locked: bool, dt: float, substeps: int
) -> None:
    """Advance ``x`` in place by ``dt`` [s] with ``substeps`` classic RK4 steps."""
    h = dt / substeps
    k1 = np.empty_like(x)
    k2 = np.empty_like(x)
    k3 = np.empty_like(x)
    k4 = np.empty_like(x)
    tmp = np.empty_like(x)
    for _ in range(substeps):
        derivative(x, u_cmd, prm, locked, k1)
        for i in range(x.size):
            tmp[i] = x[i] + 0.5 * h * k1[i]
        derivative(tmp, u_cmd, prm, locked, k2)
        for i in range(x.size):
            tmp[i] = x[i] + 0.5 * h * k2[i]
        derivative(tmp, u_cmd, prm, locked, k3)
        for i in range(x.size):
            tmp[i] = x[i] + h * k3[i]
        derivative(tmp, u_cmd, prm, locked, k4)
        for i in range(x.size):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        _limit(x, prm)


def energy(x: np.ndarray, prm: np.ndarray) -> float:
    """Mechanical plus hydraulic energy [J]: the storage function the model is passive in.

    Kinetic and potential energy of the chain and piston, end-stop springs, fluid kinetic
    energy ``I q^2/2`` and compression energy ``V (b (exp(p/b) - 1) - p)`` per node.
    """
    n = int(prm[P_NSEG])
    phi, th, dphi, dth = x[2], x[3], x[4], x[5]
    s, r, _ = cylinder_geometry(prm, phi)
    m2, l1, l2, g = prm[P_M2], prm[P_L1], prm[P_L2], prm[P_G]
    m11 = prm[P_I1] + m2 * l1 * l1 + prm[P_MP] * r * r
    m12 = m2 * l1 * l2 * math.cos(phi - th)
    m22 = prm[P_I2] + m2 * l2 * l2
    e = 0.5 * (m11 * dphi * dphi + 2.0 * m12 * dphi * dth + m22 * dth * dth)
    e += (prm[P_M1] * prm[P_LC1] + m2 * l1) * g * math.cos(phi) + m2 * l2 * g * math.cos(th)
    if s > prm[P_SMAX]:
        e += 0.5 * prm[P_KST] * (s - prm[P_SMAX]) ** 2
    elif s < -prm[P_SMIN]:
        e += 0.5 * prm[P_KST] * (-prm[P_SMIN] - s) ** 2
    for side in range(2):
        op = side_offset(side, n)
        b = prm[P_BC] if side == 0 else prm[P_BR]
        vseg = prm[P_VSEG_C] if side == 0 else prm[P_VSEG_R]
        area = prm[P_AC] if side == 0 else prm[P_AR]
        vch = area * (prm[P_HALF] + (s if side == 0 else -s))
        for i in range(n + 1):
            v = vseg if 0 < i < n else 0.5 * vseg
            if i == n:
                v += vch
            p = x[op + i]
            e += v * (b * math.expm1(p / b) - p)
        for i in range(n):
            e += 0.5 * prm[P_INERT] * x[op + n + 1 + i] ** 2
            # the inertance of the unsteady-friction branch, R_u tau_u
            e += 0.5 * prm[P_RES_U] * prm[P_TAU_U] * x[op + 2 * n + 1 + i] ** 2
    return float(e)
