"""hydro_model.chamber_fit on records of the lumped model itself (eqs. 1-3 with a laminar
null leakage): what a locked and a moving record each identify, and nothing more."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydro_model.chamber_fit import chamber_records, fit_chamber, flow_gains
from hydro_model.nominal import NominalParams

RATE = 1000.0
TRUE_LEAK = 1.5e-12  # [m^3/(s Pa)]


def _simulate(nom: NominalParams, moving: bool, seconds: float = 20.0, seed: int = 0):
    """Pressures from eq. (1) for a known spool and piston motion (10 substeps a sample)."""
    rng = np.random.default_rng(seed)
    n = round(seconds * RATE)
    t = np.arange(n) / RATE
    # a spool chirp 0.5-4 Hz plus a slow offset; the piston, if free, swings at 0.3 Hz
    u = 8e-6 * np.sin(2 * math.pi * (0.5 * t + 0.09 * t**2)) + 2e-6 * np.sin(0.7 * t)
    s = 0.008 * np.sin(2 * math.pi * 0.3 * t) if moving else np.zeros(n)
    ds = np.gradient(s, 1 / RATE)
    ps = nom.supply_pressure_pa
    pc, pr = np.empty(n), np.empty(n)
    xc = xr = 3.5e6
    half = 0.5 * nom.stroke_m
    h = 1 / RATE / 10
    for k in range(n):
        pc[k], pr[k] = xc, xr
        vc = nom.cap_pipe_volume_m3 + nom.cap_area_m2 * (half + s[k])
        vr = nom.rod_pipe_volume_m3 + nom.rod_area_m2 * (half - s[k])
        for _ in range(10):
            if u[k] >= 0:
                qc = nom.cap_flow_gain * u[k] * math.sqrt(ps - xc)
                qr = -nom.rod_flow_gain * u[k] * math.sqrt(xr)
            else:
                qc = nom.rod_flow_gain * u[k] * math.sqrt(xc)
                qr = -nom.cap_flow_gain * u[k] * math.sqrt(ps - xr)
            qc += TRUE_LEAK * (ps - 2 * xc)
            qr += TRUE_LEAK * (ps - 2 * xr)
            xc += h * nom.cap_bulk_modulus_pa / vc * (qc - nom.cap_area_m2 * ds[k])
            xr += h * nom.rod_bulk_modulus_pa / vr * (qr + nom.rod_area_m2 * ds[k])
    noise = rng.normal(0.0, 500.0, (2, n))  # 500 Pa sensor noise
    return s, pc + noise[0], pr + noise[1], u


@pytest.fixture(scope="module")
def nom(nominal):
    assert nominal.flow_gain_reading == "eq3"
    return nominal


@pytest.fixture(scope="module")
def locked_rec(nom):
    return chamber_records(nom, *_simulate(nom, False), RATE, locked=True)


@pytest.fixture(scope="module")
def moving_rec(nom):
    return chamber_records(nom, *_simulate(nom, True, seed=1), RATE)


def test_a_locked_record_gives_the_products_only(nom, locked_rec):
    cap = fit_chamber([locked_rec[0]])
    rod = fit_chamber([locked_rec[1]])
    b_p, b_m = nom.cap_bulk_modulus_pa, nom.rod_bulk_modulus_pa
    # eq3: the cap chamber meters Cc+ from supply and Cc- to tank, the rod the reverse
    assert cap.products[0] == pytest.approx(b_p * nom.cap_flow_gain, rel=0.02)
    assert cap.products[1] == pytest.approx(b_p * nom.rod_flow_gain, rel=0.02)
    assert rod.products[0] == pytest.approx(b_m * nom.rod_flow_gain, rel=0.02)
    assert rod.products[1] == pytest.approx(b_m * nom.cap_flow_gain, rel=0.02)
    assert cap.products[2] == pytest.approx(b_p * TRUE_LEAK, rel=0.05)
    for c in (cap, rod):
        lo, hi = c.products_ci95[0]
        assert lo < c.products[0] < hi
        assert c.bulk_modulus_pa is None and c.edge_gains is None  # not identifiable
    assert flow_gains("eq3", cap, rod) is None


def test_locked_and_moving_records_separate_b_from_cc(nom, locked_rec, moving_rec):
    cap = fit_chamber([locked_rec[0], moving_rec[0]])
    rod = fit_chamber([locked_rec[1], moving_rec[1]])
    assert cap.bulk_modulus_pa == pytest.approx(nom.cap_bulk_modulus_pa, rel=0.03)
    assert rod.bulk_modulus_pa == pytest.approx(nom.rod_bulk_modulus_pa, rel=0.03)
    lo, hi = cap.bulk_modulus_ci95
    assert lo < cap.bulk_modulus_pa < hi
    fl = flow_gains("eq3", cap, rod)
    assert fl.cap_flow_gain == pytest.approx(nom.cap_flow_gain, rel=0.03)
    assert fl.rod_flow_gain == pytest.approx(nom.rod_flow_gain, rel=0.03)
    assert cap.nrmse_locked > 0.9 and cap.nrmse_moving > 0.9


def test_a_scaled_plant_is_found_not_the_nominal_it_is_compared_with(nom):
    """The same fit on a plant with b+ x0.8 and both flow gains x1.35."""
    plant = dataclasses.replace(
        nom,
        cap_bulk_modulus_pa=0.8 * nom.cap_bulk_modulus_pa,
        cap_flow_gain=1.35 * nom.cap_flow_gain,
        rod_flow_gain=1.35 * nom.rod_flow_gain,
    )
    recs = [
        chamber_records(nom, *_simulate(plant, False, 10.0), RATE, locked=True),
        chamber_records(nom, *_simulate(plant, True, 10.0, seed=2), RATE),
    ]
    cap = fit_chamber([r[0] for r in recs])
    rod = fit_chamber([r[1] for r in recs])
    fl = flow_gains("eq3", cap, rod)
    assert cap.bulk_modulus_pa == pytest.approx(plant.cap_bulk_modulus_pa, rel=0.03)
    assert rod.bulk_modulus_pa == pytest.approx(plant.rod_bulk_modulus_pa, rel=0.03)
    assert fl.cap_flow_gain == pytest.approx(plant.cap_flow_gain, rel=0.03)


def test_too_short_a_record_says_so(nom):
    z = np.zeros(500)
    with pytest.raises(ValueError, match="too short"):
        chamber_records(nom, z, z + 3e6, z + 3e6, z, RATE)
