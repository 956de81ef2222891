"""One sample of a force servo, written once for the node and for batched runs.

:class:`~hydro_servo.servo.ForceServo` calls :func:`servo_step` interpreted, with its
filters' arrays; a batched run compiles the same functions with numba and calls them with
one row of arrays per run (``numba.extending.register_jitable``). Plain arithmetic on
floats and float arrays only, so both give the same IEEE results.

``cfg`` (a float array, indices ``C_*``): Kp [1/s], Ki [1/s^2], rate [Hz], spool limit
[m], the g_f pressure guard [Pa], and 1.0 where a reference model runs (``proposed_i``).
``state``: ``[Ki int e]`` [N/s].
"""

from __future__ import annotations

from typing import Any

from hydro_model.packed import casimir_potential_nv, driving_force_nv, input_gain_nv

__all__ = ["N_CFG", "filter_step", "integrate_step", "law_step", "servo_step"]

C_KP = 0
C_KI = 1
C_RATE = 2
C_LIMIT = 3
C_GUARD = 4
C_REF_MODEL = 5
N_CFG = 6


def filter_step(b: Any, a: Any, z: Any, x: float) -> float:
    """``y = B(z)/A(z) x`` for one sample, direct form II transposed (``z`` updated in
    place; ``a[0] = 1``)."""
    y = b[0] * x + (z[0] if z.size else 0.0)
    for i in range(z.size - 1):
        z[i] = b[i + 1] * x + z[i + 1] - a[i + 1] * y
    if z.size:
        z[-1] = b[-1] * x - a[-1] * y
    return y


def integrate_step(cfg: Any, state: Any, e_n: float, saturated: bool, u_m: float) -> None:
    """``proposed_i``: advance ``Ki int e``, except while the spool saturates in the
    direction the error pushes (conditional integration: no windup)."""
    if cfg[C_REF_MODEL] != 0.0 and not (saturated and e_n * u_m > 0.0):
        state[0] += cfg[C_KI] * e_n / cfg[C_RATE]


def law_step(
    cfg: Any, ff_b: Any, ff_a: Any, ff_z: Any, rm_b: Any, rm_a: Any, rm_z: Any, state: Any,
    r_n: float, y_n: float,
) -> tuple[float, float]:  # fmt: skip
    """The control law in Casimir coordinates: ``v`` [N/s] from ``r`` and ``y``, and the
    reference model's error ``e`` [N] (0 without one)."""
    if cfg[C_REF_MODEL] == 0.0:
        return filter_step(ff_b, ff_a, ff_z, r_n) - cfg[C_KP] * y_n, 0.0
    e = filter_step(rm_b, rm_a, rm_z, r_n) - y_n
    return filter_step(ff_b, ff_a, ff_z, r_n) + cfg[C_KP] * e + state[0], e


def servo_step(
    cfg: Any,
    nv: Any,
    ff_b: Any,
    ff_a: Any,
    ff_z: Any,
    rm_b: Any,
    rm_a: Any,
    rm_z: Any,
    state: Any,
    f_ref_n: float,
    s_m: float,
    p_cap_pa: float,
    p_rod_pa: float,
) -> tuple[float, float, float, float, float, bool]:
    """One sample: ``(u [m], v [N/s], r [N], y [N], F [N], saturated)`` from ``F^d``, the
    measured ``s``, ``p+`` and ``p-``. Casimir coordinates ``r = F^d + K(s)``,
    ``y = C_f = K(s) + F`` (eq. 5); the law ``v = F_F r - Kp y`` (eqs. 10, 15) or, with a
    reference model, ``v = F_F r + Kp e + Ki int e`` with ``e = r/(Tr s + 1) - y``; then
    ``u = v / g_f`` (eq. 6), saturated to the spool travel."""
    k = casimir_potential_nv(nv, s_m)
    force = driving_force_nv(nv, p_cap_pa, p_rod_pa)
    r = f_ref_n + k
    y = k + force
    v, e = law_step(cfg, ff_b, ff_a, ff_z, rm_b, rm_a, rm_z, state, r, y)
    g = input_gain_nv(nv, s_m, p_cap_pa, p_rod_pa, 1.0 if v >= 0 else -1.0, cfg[C_GUARD])
    u = v / g
    lim = cfg[C_LIMIT]
    sat = abs(u) > lim
    if sat:
        u = lim if u > 0 else -lim
    integrate_step(cfg, state, e, sat, u)
    return u, v, r, y, force, sat
