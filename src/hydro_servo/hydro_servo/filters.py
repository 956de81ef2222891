"""Discretisation at the node rate and a direct-form-II-transposed filter to run it.

Method (docs/theory.md sec. 6): the bilinear map with frequency prewarping. Of the maps tried
(ZOH, FOH, Tustin, prewarped Tustin, step-invariant model matching), prewarped Tustin is
the one that keeps both the frequency response of ``F_F`` within 2 % of the continuous one
up to 100 Hz and the sampled closed loop on the nominal plant within 1 % of
``1/(Tr s + 1)`` (see ``test/hydro_servo/test_discrete.py``). Its price is the pole that the
far ``F_F`` pole at ``-1/(u1 u2)`` maps to, ``z ~ -0.73``: a decaying mode at the Nyquist
frequency inside the feedforward filter, visible as sample-to-sample alternation for a few
samples after a reference step.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal as sg

from .design import Tf
from .law import filter_step

__all__ = ["DiscreteFilter", "tustin"]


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
    b, a = sg.bilinear(num, den, fs=fs)
    return np.asarray(b, float), np.asarray(a, float)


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
            self.z = sg.lfilter_zi(self.b, self.a) * x0

    def step(self, x: float) -> float:
        """Filter one sample."""
        return float(filter_step(self.b, self.a, self.z, x))
