"""Excitation signals of the identification experiments, one value per sample.

* ``chirp``: exponential sine sweep from ``f_start_hz`` to ``f_stop_hz`` over the duration
  (constant amplitude), the classic input for a frequency-response estimate;
* ``steps``: a staircase ``+a, -a, +a/2, -a/2, 0`` with ``step_dwell_s`` per level (time
  constants and static gains, e.g. a locked-piston pressure build-up);
* ``prbs``: a maximum-length binary sequence of ``+-a`` (``scipy.signal.max_len_seq``),
  each bit held ``prbs_bit_s`` (broadband, crest factor 1).

The same signals drive the spool setpoint (open loop) or ``F^d`` (through the force servo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["EXCITATION_KINDS", "Excitation"]

EXCITATION_KINDS = ("chirp", "steps", "prbs")


@dataclass(frozen=True)
class Excitation:
    """``kind`` with amplitude ``amplitude`` (the unit of the signal it drives)."""

    kind: str
    amplitude: float
    duration_s: float
    f_start_hz: float = 1.0
    f_stop_hz: float = 100.0
    step_dwell_s: float = 0.5
    prbs_bit_s: float = 0.002
    prbs_order: int = 12
    seed: int = 1

    def __post_init__(self) -> None:
        if self.kind not in EXCITATION_KINDS:
            raise ValueError(f"excitation '{self.kind}': choose one of {EXCITATION_KINDS}")
        if self.kind == "chirp" and not 0 < self.f_start_hz < self.f_stop_hz:
            raise ValueError("chirp: need 0 < f_start_hz < f_stop_hz")

    def sample(self, t_s: float) -> float:
        """The signal at ``t_s`` after its start (0 outside ``[0, duration_s)``)."""
        if not 0.0 <= t_s < self.duration_s:
            return 0.0
        a = self.amplitude
        if self.kind == "chirp":
            rate = math.log(self.f_stop_hz / self.f_start_hz) / self.duration_s
            phase = 2 * math.pi * self.f_start_hz * math.expm1(rate * t_s) / rate
            return a * math.sin(phase)
        if self.kind == "steps":
            levels = (a, -a, 0.5 * a, -0.5 * a, 0.0)
            return levels[int(t_s / self.step_dwell_s) % len(levels)]
        bits = _mls(self.prbs_order, self.seed)
        return a if bits[int(t_s / self.prbs_bit_s) % bits.size] else -a

    def frequency_hz(self, t_s: float) -> float:
        """The chirp's instantaneous frequency at ``t_s`` (nan for the other kinds)."""
        if self.kind != "chirp":
            return math.nan
        rate = math.log(self.f_stop_hz / self.f_start_hz) / self.duration_s
        return self.f_start_hz * math.exp(rate * min(max(t_s, 0.0), self.duration_s))


_MLS: dict[tuple[int, int], np.ndarray] = {}


def _mls(order: int, seed: int) -> np.ndarray:
    key = (order, seed)
    if key not in _MLS:
        import scipy.signal as sg  # here: only a PRBS experiment pays its import

        rng = np.random.default_rng(seed)
        state = rng.integers(0, 2, order)
        state[0] = 1  # not all zeros
        _MLS[key] = sg.max_len_seq(order, state=state)[0].astype(bool)
    return _MLS[key]
