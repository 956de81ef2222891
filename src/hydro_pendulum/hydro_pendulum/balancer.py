"""Balancer laws for the inverted pendulum (Sec. IV and docs/theory.md sec. 8).

* ``paper``:    ``F^d = K_theta * theta`` with theta in degrees (the paper's law)
* ``paper_pd``: ``F^d = K_theta * theta + K_theta_dot * theta_dot`` (degrees, deg/s): the
  smallest extension, a damping term on the pendulum
* ``lqr``:      state feedback on ``(phi, theta, phi_dot, theta_dot, F)`` from LQR on the
  chain linearised at upright with the force servo as the inner loop (docs/theory.md sec. 8). The
  inner loop is the proposed servo's design intent, ``C_f -> C_f^d`` through
  ``1/(Tr s + 1)``, which in force terms reads ``dF/dt = (F^d - F)/Tr - k(0) ds/dt``: the
  servo lags the ``K(s)`` part of its reference, so a moving piston costs force.

All laws saturate ``|F^d|`` to ``force_limit_n`` and give up (``F^d = 0`` from then on)
once ``|theta|`` exceeds ``angle_limit_deg``. ``F^d`` can be low-passed (``output_cutoff_hz``):
the proposed servo's feedforward has a high-frequency gain of 1/(u2 u3 Tr), so encoder
quantisation in ``F^d`` would reach the spool amplified.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from hydro_model import ChainParams, NominalParams, cylinder_geometry, linearized_chain, stiffness

from . import law_step as S
from .laws import BALANCER_LAWS

__all__ = ["BALANCER_LAWS", "Balancer", "BalancerSettings", "lqr_gain", "servo_chain_model"]


@dataclass(frozen=True)
class BalancerSettings:
    """Law, gains and limits."""

    law: str
    k_theta_n_deg: float
    k_theta_dot_n_s_deg: float
    lqr_q: tuple[float, ...]
    lqr_r: float
    force_limit_n: float
    angle_limit_deg: float
    velocity_cutoff_hz: float
    rate_hz: float
    tr_s: float
    output_cutoff_hz: float = 0.0


def servo_chain_model(
    chain: ChainParams, nom: NominalParams, tr_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """``A, B`` of chain plus force-servo inner loop; state ``(phi, theta, dphi, dtheta, F)``,
    input ``F^d`` [N]."""
    a4, b4 = linearized_chain(chain, nom)
    _, r = cylinder_geometry(chain, 0.0)
    a = np.zeros((5, 5))
    a[:4, :4] = a4
    a[:4, 4] = b4[:, 0]
    a[4, 2] = -stiffness(nom, 0.0) * r
    a[4, 4] = -1.0 / tr_s
    b = np.zeros((5, 1))
    b[4, 0] = 1.0 / tr_s
    return a, b


def lqr_gain(
    chain: ChainParams, nom: NominalParams, q: tuple[float, ...], r: float, tr_s: float
) -> np.ndarray:
    """LQR gain ``K`` (1x5) for ``F^d = -K x`` on :func:`servo_chain_model`."""
    a, b = servo_chain_model(chain, nom, tr_s)
    p = la.solve_continuous_are(a, b, np.diag(q), np.array([[r]]))
    return (b.T @ p) / r


class Balancer:
    """One balancer law with its limits and rate estimates."""

    def __init__(self, settings: BalancerSettings, chain: ChainParams, nom: NominalParams) -> None:
        if settings.law not in BALANCER_LAWS:
            raise ValueError(f"balancer law {settings.law!r}; expected one of {BALANCER_LAWS}")
        self._chain, self._nom = chain, nom
        dt = 1.0 / settings.rate_hz
        tau = 1.0 / (2 * math.pi * settings.velocity_cutoff_hz)
        fc = settings.output_cutoff_hz
        # the rate estimates and the output filter: built once, kept across retunes
        self._rate_alpha = dt / (tau + dt)
        self._out_alpha = dt / (1.0 / (2 * math.pi * fc) + dt) if fc > 0 else 1.0
        self.state = [0.0] * S.N_STATE  # floats: a numpy element at a time is slow
        self.retune(settings)

    @property
    def gave_up(self) -> bool:
        """The pendulum went past the angle limit once: ``F^d = 0`` from then on."""
        return bool(self.state[S.S_GAVE_UP])

    def retune(self, settings: BalancerSettings) -> None:
        """Take ``settings``' gains, weights and limits (the LQR gain designed for them);
        the rate estimates and the output filter keep their state."""
        self.s = settings
        k = (
            lqr_gain(self._chain, self._nom, settings.lqr_q, settings.lqr_r, settings.tr_s)[0]
            if settings.law == "lqr"
            else np.zeros(5)
        )
        #: the LQR state-feedback gain as floats (zeros for the paper's laws)
        self.gain = [float(g) for g in k]
        cfg = [0.0] * S.N_CFG  # floats: a numpy element at a time is slow
        cfg[S.C_LAW] = float(BALANCER_LAWS.index(settings.law))
        cfg[S.C_K_THETA] = float(settings.k_theta_n_deg)
        cfg[S.C_K_THETA_DOT] = float(settings.k_theta_dot_n_s_deg)
        cfg[S.C_FORCE_LIMIT] = float(settings.force_limit_n)
        cfg[S.C_ANGLE_LIMIT] = float(settings.angle_limit_deg)
        cfg[S.C_RATE_ALPHA] = self._rate_alpha
        cfg[S.C_DT] = 1.0 / settings.rate_hz
        cfg[S.C_OUT_ALPHA] = self._out_alpha
        self.cfg = cfg

    @property
    def k(self) -> np.ndarray:
        """The LQR state-feedback gain (:attr:`gain` as an array)."""
        return np.asarray(self.gain)

    def update(self, phi_rad: float, theta_rad: float, force_n: float = 0.0) -> float:
        """Desired driving force ``F^d`` [N] for the sampled angles and measured force
        (:func:`hydro_pendulum.law_step.balancer_step`)."""
        return float(S.balancer_step(self.cfg, self.gain, self.state, phi_rad, theta_rad, force_n))
