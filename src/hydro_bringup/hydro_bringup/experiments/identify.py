"""Identification experiment: chirp in ``v`` through ``u = v/g_f``, piston locked (Table II fit).

The nominal inverse ``u = v / g_f`` uses only measured pressures and the nominal model, as
on the rig. A weak proportional hold keeps the mean force from drifting; the fit uses the
``v`` actually applied, so the hold does not bias the estimate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hydro_model import ChainParams, NominalParams, casimir, input_gain
from hydro_model.identification import FactorFit, empirical_response, fit_uncertainty_factor
from hydro_plant_sim.params import PlantParams
from hydro_plant_sim.plant import HydraulicPlant

from .identify_settings import IdentSettings

__all__ = ["IdentRecord", "IdentSettings", "identify", "run_chirp"]


@dataclass(frozen=True)
class IdentRecord:
    """The applied ``v`` [N/s] and the measured ``C_f`` [N], one per sample."""

    v: np.ndarray
    y: np.ndarray
    rate_hz: float


def run_chirp(
    nominal: NominalParams,
    plant_params: PlantParams,
    chain: ChainParams,
    settings: IdentSettings,
    progress: Callable[[float], None] | None = None,
) -> IdentRecord:
    """Drive the locked SIL plant with an exponential chirp in ``v`` and record ``C_f``."""
    t_s = 1.0 / settings.rate_hz
    plant = HydraulicPlant(plant_params, nominal, chain, tick_s=t_s, locked=True)
    plant.reset(cap_pressure_pa=settings.pressure_pa, rod_pressure_pa=settings.pressure_pa)
    n = round(settings.duration_s * settings.rate_hz)
    t = np.arange(n) * t_s
    rate = math.log(settings.f_stop_hz / settings.f_start_hz) / settings.duration_s
    phase = 2 * math.pi * settings.f_start_hz * np.expm1(rate * t) / rate
    freq = settings.f_start_hz * np.exp(rate * t)
    # v is the derivative of a constant-amplitude force chirp
    v_ff = settings.force_amplitude_n * 2 * math.pi * freq * np.cos(phase)
    v = np.empty(n)
    y = np.empty(n)
    y0 = None
    for k in range(n):
        m = plant.measure()
        yk = casimir(nominal, m.piston_m, m.cap_pressure_pa, m.rod_pressure_pa)
        y0 = yk if y0 is None else y0
        vk = float(v_ff[k]) - settings.hold_gain_1_s * (yk - y0)
        g = input_gain(
            nominal,
            m.piston_m,
            m.cap_pressure_pa,
            m.rod_pressure_pa,
            1.0 if vk >= 0.0 else -1.0,
            settings.gf_guard_pa,
        )
        v[k] = vk
        y[k] = yk
        plant.step(vk / g)
        if progress is not None and k % 1000 == 0:
            progress(k / n)
    return IdentRecord(v, y, settings.rate_hz)


def identify(
    nominal: NominalParams,
    plant_params: PlantParams,
    chain: ChainParams,
    settings: IdentSettings,
    progress: Callable[[float], None] | None = None,
) -> tuple[FactorFit, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Run the chirp and fit eq. (8); returns the fit and ``(f_hz, response, coherence)``."""
    rec = run_chirp(nominal, plant_params, chain, settings, progress)
    f, h, coh = empirical_response(rec.v, rec.y, rec.rate_hz)
    fit = fit_uncertainty_factor(
        f,
        h,
        coh,
        rec.rate_hz,
        settings.band_hz,
        settings.min_coherence,
        (nominal.u1_s, nominal.u2, nominal.u3),
    )
    return fit, (f, h, coh)
