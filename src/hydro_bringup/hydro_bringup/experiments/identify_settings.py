"""The identification experiment's settings (light: the CLI shows their defaults)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["IdentSettings"]


@dataclass(frozen=True)
class IdentSettings:
    """Excitation and fit settings (defaults: what the README reports)."""

    rate_hz: float = 1000.0
    duration_s: float = 40.0
    f_start_hz: float = 1.0
    f_stop_hz: float = 300.0
    force_amplitude_n: float = 100.0
    hold_gain_1_s: float = 20.0
    band_hz: tuple[float, float] = (1.0, 20.0)
    min_coherence: float = 0.95
    pressure_pa: float = 3.5e6
    gf_guard_pa: float = 1.0e5
