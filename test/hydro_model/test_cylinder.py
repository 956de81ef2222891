"""The nominal model, eqs. (1)-(7): flows, K' = k, and the nominal integrator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hydro_model import (
    casimir,
    casimir_potential,
    flows,
    input_gain,
    nominal_rhs,
    stiffness,
)


@pytest.mark.parametrize("s", [-0.03, -0.01, 0.0, 0.012, 0.035])
def test_dK_ds_equals_k(nominal, s):
    h = 1e-7
    dk = (casimir_potential(nominal, s + h) - casimir_potential(nominal, s - h)) / (2 * h)
    assert dk == pytest.approx(stiffness(nominal, s), rel=1e-7)


def test_flows_per_sign_of_u_eq3(nominal):
    p = nominal
    pc, pr, u = 2.0e6, 4.5e6, 2e-4
    qc, qr = flows(p, pc, pr, u)
    assert qc == pytest.approx(p.cap_flow_gain * math.sqrt(p.supply_pressure_pa - pc) * u)
    assert qr == pytest.approx(p.rod_flow_gain * math.sqrt(pr) * u)
    qc, qr = flows(p, pc, pr, -u)
    assert qc == pytest.approx(-p.rod_flow_gain * math.sqrt(pc) * u)
    assert qr == pytest.approx(-p.cap_flow_gain * math.sqrt(p.supply_pressure_pa - pr) * u)
    assert flows(p, pc, pr, 0.0) == (0.0, 0.0)


def test_flows_table2_reading(nominal):
    p = dataclasses.replace(nominal, flow_gain_reading="table2")
    pc, pr, u = 2.0e6, 4.5e6, -3e-4
    qc, qr = flows(p, pc, pr, u)
    assert qc == pytest.approx(p.cap_flow_gain * math.sqrt(pc) * u)
    assert qr == pytest.approx(p.rod_flow_gain * math.sqrt(p.supply_pressure_pa - pr) * u)


def test_input_gain_guard_keeps_it_positive(nominal):
    ps = nominal.supply_pressure_pa
    assert input_gain(nominal, 0.0, ps, 0.0, 1.0) == 0.0
    assert input_gain(nominal, 0.0, ps, 0.0, 1.0, guard_pa=1e5) > 0.0
    assert input_gain(nominal, 0.0, 0.0, ps, -1.0, guard_pa=1e5) > 0.0


def test_nominal_integrator_along_trajectory(nominal):
    """dC_f/dt = g_f u (eq. 4): the integral of g_f u equals the change of C_f."""
    mass, damping = 12.0, 300.0

    def u_of(t):
        return 2e-4 * math.sin(2 * math.pi * 3 * t) + 5e-5 * math.sin(2 * math.pi * 17 * t)

    def rhs(t, x):
        u = u_of(t)
        d = nominal_rhs(nominal, tuple(x[:4]), u, mass, damping, -2e4 * x[0])
        g = input_gain(nominal, x[0], x[2], x[3], math.copysign(1.0, u))
        return [*d, g * u]

    x0 = [0.0, 0.0, 3.0e6, 3.6e6, 0.0]
    sol = solve_ivp(rhs, (0, 0.5), x0, method="DOP853", rtol=1e-11, atol=1e-9, dense_output=True)
    assert sol.success
    c0 = casimir(nominal, *x0[:1], x0[2], x0[3])
    ts = np.linspace(0.05, 0.5, 40)
    moved = 0.0
    for t in ts:
        s, _, pc, pr, z = sol.sol(t)
        assert 0.0 < pc < nominal.supply_pressure_pa and 0.0 < pr < nominal.supply_pressure_pa
        dc = casimir(nominal, s, pc, pr) - c0
        assert dc == pytest.approx(z, rel=1e-6, abs=1e-6 * abs(c0))
        moved = max(moved, abs(s))
    assert moved > 1e-4  # the piston really moved, so K(s) mattered
