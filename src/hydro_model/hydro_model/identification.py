"""Identification of the uncertainty factor of eq. (8) from a sampled ``v -> C_f`` record.

The record is ``v_k`` (the nominal-integrator input, held over each sample) and ``y_k = C_f``
sampled at ``rate_hz``. The empirical transfer function of ``v_k -> y_{k+1} - y_k`` is
compared with the exact zero-order-hold image of the model

    P(s) = unc(s) / (s + lam),   unc(s) = (u1 u2 u3 s + u3) / (u1 s + 1)      (eq. 8)

where ``lam`` [1/s] absorbs valve leakage (``lam = 0`` is eq. 8 itself). Fitting the ZOH
image, not the continuous model, keeps the half-sample hold delay out of ``u1``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.optimize as so
import scipy.signal as sg

__all__ = [
    "VALID_MAG_DB",
    "VALID_PHASE_DEG",
    "FactorFit",
    "empirical_response",
    "factor_response",
    "fit_uncertainty_factor",
    "valid_up_to_hz",
]


@dataclass(frozen=True)
class FactorFit:
    """Fitted uncertainty factor and how it was obtained."""

    u1: float
    u2: float
    u3: float
    leak_rate_1_s: float
    rate_hz: float
    band_hz: tuple[float, float]
    points: int
    rms_log_error: float
    #: 95 % intervals of u1, u2, u3 from the fit's Jacobian (log parameters, Gauss-Newton
    #: covariance scaled by the residual variance; Welch bins are treated as independent)
    ci95: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None = None

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping."""
        d = asdict(self)
        d["band_hz"] = list(self.band_hz)
        if self.ci95 is not None:
            d["ci95"] = {k: list(v) for k, v in zip(("u1", "u2", "u3"), self.ci95, strict=True)}
        return d


def empirical_response(
    v: np.ndarray, y: np.ndarray, rate_hz: float, nperseg: int = 4096
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Welch estimate of ``v_k -> y_{k+1} - y_k``: frequencies [Hz], response, coherence."""
    dy = np.diff(y)
    vv = v[: dy.size]
    f, pvy = sg.csd(vv, dy, fs=rate_hz, nperseg=nperseg)
    _, pvv = sg.welch(vv, fs=rate_hz, nperseg=nperseg)
    _, coh = sg.coherence(vv, dy, fs=rate_hz, nperseg=nperseg)
    return f, pvy / pvv, coh


def factor_response(
    f_hz: np.ndarray, u1: float, u2: float, u3: float, lam: float, rate_hz: float
) -> np.ndarray:
    """ZOH image of ``unc(s)/(s+lam)`` times ``(z - 1)``, at ``f_hz`` (matches the estimate)."""
    t = 1.0 / rate_hz
    num = [u1 * u2 * u3, u3]
    den = np.polymul([u1, 1.0], [1.0, lam])
    b, a, _ = sg.cont2discrete((num, den), t, method="zoh")
    z = np.exp(2j * np.pi * np.asarray(f_hz) * t)
    return np.polyval(np.ravel(b), z) / np.polyval(a, z) * (z - 1.0)


def fit_uncertainty_factor(
    f_hz: np.ndarray,
    response: np.ndarray,
    coherence: np.ndarray,
    rate_hz: float,
    band_hz: tuple[float, float] = (1.0, 20.0),
    min_coherence: float = 0.95,
    initial: tuple[float, float, float] = (2.7e-3, 0.03, 1.3),
) -> FactorFit:
    """Least squares on log-magnitude and phase over ``band_hz`` where coherence is high.

    ``u2`` is bounded to (1e-4, 1) as eq. (8) requires; ``u1``, ``u3``, ``lam`` positive.
    """
    sel = (f_hz >= band_hz[0]) & (f_hz <= band_hz[1]) & (coherence >= min_coherence)
    if sel.sum() < 5:
        raise ValueError(
            f"only {int(sel.sum())} frequency points in {band_hz} Hz with coherence >= "
            f"{min_coherence}; excite longer or stronger"
        )
    f = f_hz[sel]
    h = response[sel]

    def residual(q: np.ndarray) -> np.ndarray:
        u1, u2, u3, lam = np.exp(q)
        r = np.log(factor_response(f, u1, u2, u3, lam, rate_hz) / h)
        return np.concatenate([r.real, r.imag])

    lo = np.log([1e-6, 1e-4, 1e-3, 1e-3])
    hi = np.log([1.0, 1.0, 1e3, 1e3])
    x0 = np.clip(np.log([*initial, 1.0]), lo + 1e-9, hi - 1e-9)
    sol = so.least_squares(residual, x0, bounds=(lo, hi))
    u1, u2, u3, lam = (float(x) for x in np.exp(sol.x))
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    dof = max(1, sol.fun.size - sol.x.size)
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * float(sol.fun @ sol.fun) / dof
    half = np.minimum(1.96 * np.sqrt(np.clip(np.diag(cov)[:3], 0.0, None)), 50.0)  # e^50: none
    lo_hi = [
        (float(np.exp(x - h)), float(np.exp(x + h))) for x, h in zip(sol.x[:3], half, strict=True)
    ]
    ci = (lo_hi[0], lo_hi[1], lo_hi[2])
    return FactorFit(u1, u2, u3, lam, rate_hz, band_hz, int(sel.sum()), rms, ci)


#: how close to the fit a measured bin must be for :func:`valid_up_to_hz`
VALID_MAG_DB = 1.0
VALID_PHASE_DEG = 10.0


def valid_up_to_hz(
    f_hz: np.ndarray,
    response: np.ndarray,
    coherence: np.ndarray,
    fit: FactorFit,
    min_coherence: float = 0.95,
    mag_db: float = VALID_MAG_DB,
    phase_deg: float = VALID_PHASE_DEG,
) -> float | None:
    """How far up eq. (8) as fitted describes the measured ``response``: the last frequency
    from the fitted band's lower edge on at which every coherent bin (coherence at least
    ``min_coherence``) is within ``mag_db`` and ``phase_deg`` of the fit (None: not even the
    first). Above it the measurement holds dynamics eq. (8) leaves out (hoses, valve)."""
    f = np.asarray(f_hz)
    sel = (f >= fit.band_hz[0]) & (np.asarray(coherence) >= min_coherence)
    fit_h = factor_response(f[sel], fit.u1, fit.u2, fit.u3, fit.leak_rate_1_s, fit.rate_hz)
    ratio = np.asarray(response)[sel] / fit_h
    bad = (np.abs(20 * np.log10(np.abs(ratio))) > mag_db) | (
        np.abs(np.degrees(np.angle(ratio))) > phase_deg
    )
    if not bad.any():
        return float(f[sel][-1]) if sel.any() else None
    first = int(np.argmax(bad))
    return float(f[sel][first - 1]) if first > 0 else None
