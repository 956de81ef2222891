"""Discretisation at the node rate and a direct-form-II-transposed filter to run it.

Method (docs/theory.md sec. 6): the bilinear map with frequency prewarping. Of the maps tried
(ZOH, FOH, Tustin, prewarped Tustin, step-invariant model matching), prewarped Tustin is
the one that keeps both the frequency response of ``F_F`` within 2 % of the continuous one
up to 100 Hz and the sampled closed loop on the nominal plant within 1 % of
``1/(Tr s + 1)`` (see ``test/hydro_servo/test_discrete.py``). Its price is the pole that the
far ``F_F`` pole at ``-1/(u1 u2)`` maps to, ``z ~ -0.73``: a decaying mode at the Nyquist
frequency inside the feedforward filter, visible as sample-to-sample alternation for a few
samples after a reference step.

The transform and the filter's steady state are the textbook ones, written with numpy and
checked against ``scipy.signal.bilinear`` / ``lfilter_zi`` in the tests: importing
scipy.signal loads scipy.stats, interpolate and spatial, a large share of a real-time
process's start-up (docs/realtime.md).
"""

from __future__ import annotations

import math

import numpy as np

from .design import Tf
from .law import filter_step

__all__ = ["DiscreteFilter", "bilinear", "steady_state", "tustin"]


def bilinear(num: np.ndarray, den: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """``B(z)/A(z)`` of ``num(s)/den(s)`` (coefficients highest power first) under
    ``s = 2 fs (z - 1)/(z + 1)``, both multiplied by ``(z + 1)^D`` (``D`` the higher
    degree) and scaled so that ``a[0] = 1``."""
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, float)), "f")
    if den.size == 0:
        raise ValueError("the denominator is zero")
    degree = max(num.size, den.size) - 1

    def mapped(coeffs: np.ndarray) -> np.ndarray:
        out = np.zeros(degree + 1)
        m = coeffs.size - 1
        for i, c in enumerate(coeffs):
            k = m - i  # the power of s this coefficient multiplies
            term = np.array([c * (2.0 * fs) ** k])
            for _ in range(k):
                term = np.convolve(term, [1.0, -1.0])
            for _ in range(degree - k):
                term = np.convolve(term, [1.0, 1.0])
            out += term
        return out

    b, a = mapped(num), mapped(den)
    return b / a[0], a / a[0]


def steady_state(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The direct-form-II-transposed state of ``B(z)/A(z)`` at rest under a unit input
    (``scipy.signal.lfilter_zi``): ``(I - C^T) z = b[1:] - a[1:] b[0]`` with ``C`` the
    companion matrix of ``a``."""
    b = np.atleast_1d(np.asarray(b, float))
    a = np.atleast_1d(np.asarray(a, float))
    n = max(a.size, b.size)
    a = np.pad(a, (0, n - a.size)) / a[0]
    b = np.pad(b, (0, n - b.size)) / a[0]
    if n == 1:
        return np.zeros(0)
    companion = np.zeros((n - 1, n - 1))
    companion[0] = -a[1:]
    companion[1:, :-1] += np.eye(n - 2)
    return np.linalg.solve(np.eye(n - 1) - companion.T, b[1:] - a[1:] * b[0])


def tustin(
    tf: Tf, rate_hz: float, prewarp_hz: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear (Tustin) discretisation of ``tf``, prewarped at ``prewarp_hz`` if given."""
    num, den = tf.s_coeffs()
    t = 1.0 / rate_hz
    if prewarp_hz:
        w0 = 2 * math.pi * prewarp_hz
        fs = w0 / math.tan(w0 * t / 2) / 2
    else:
        fs = rate_hz
    return bilinear(num, den, fs)


class DiscreteFilter:
    """``y = B(z)/A(z) x``, one sample per :meth:`step` (direct form II transposed)."""

    def __init__(self, b: np.ndarray, a: np.ndarray) -> None:
        b = np.atleast_1d(np.asarray(b, float))
        a = np.atleast_1d(np.asarray(a, float))
        n = max(b.size, a.size)
        self.b = np.pad(b, (0, n - b.size)) / a[0]
        self.a = np.pad(a, (0, n - a.size)) / a[0]
        self.z = np.zeros(n - 1)

    @property
    def dc_gain(self) -> float:
        """``B(1)/A(1)``."""
        return float(self.b.sum() / self.a.sum())

    def reset(self, x0: float = 0.0) -> None:
        """Set the state to steady state for a constant input ``x0``."""
        if self.z.size:
            self.z = steady_state(self.b, self.a) * x0

    def step(self, x: float) -> float:
        """Filter one sample."""
        return float(filter_step(self.b, self.a, self.z, x))
