"""The SIL plant: integrator accuracy, closed-valve oscillation, passivity, sensors, limits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hydro_model import stiffness
from hydro_plant_sim import dynamics as dyn
from hydro_plant_sim.plant import HydraulicPlant


def _no_leak(pp, **kw):
    return dataclasses.replace(pp, valve_null_leakage_m3_s=0.0, **kw)


def test_rk4_matches_radau_on_spool_step(nominal, plant_params, chain):
    """1 s open-loop spool step: fixed-step RK4 vs Radau (rtol 1e-9) within 1 %."""
    plant = HydraulicPlant(plant_params, nominal, chain)
    plant.reset()
    x0 = plant.x.copy()
    u = 2.0e-5
    n = 1000
    ref_t = np.arange(1, n + 1) * plant.tick_s
    ours = []
    for _ in range(n):
        plant.step(u)
        ours.append(plant.x.copy())
    ours = np.array(ours)

    def rhs(t, x):
        dx = np.empty_like(x)
        dyn.derivative(x, u, plant.prm, False, dx)
        return dx

    sol = solve_ivp(rhs, (0, 1.0), x0, method="Radau", rtol=1e-9, atol=1e-9, t_eval=ref_t)
    assert sol.success, sol.message
    ref = sol.y.T
    # the clipping limits of our integrator must not have acted in this run
    ps = nominal.supply_pressure_pa
    pressures = ref[:, plant.pressure_indices]
    assert (pressures > 0).all() and (pressures < ps).all()
    s_ours = np.array([dyn.cylinder_geometry(plant.prm, x[2])[0] for x in ours])
    s_ref = np.array([dyn.cylinder_geometry(plant.prm, x[2])[0] for x in ref])
    assert np.ptp(s_ref) > 1e-3  # the piston travelled millimetres
    assert np.max(np.abs(s_ours - s_ref)) <= 0.01 * np.max(np.abs(s_ref))
    for idx in (plant.cap_port, plant.rod_port, 6):
        assert np.max(np.abs(ours[:, idx] - ref[:, idx])) <= 0.01 * np.max(np.abs(ref[:, idx]))


def _predicted_oil_column_hz(plant, nominal, s):
    """Oil-column frequency from k(s) and the chain's mass matrix at rest (linearised)."""
    prm = plant.prm
    _, r, _ = dyn.cylinder_geometry(prm, 0.0)
    m2, l1, l2, g = prm[dyn.P_M2], prm[dyn.P_L1], prm[dyn.P_L2], prm[dyn.P_G]
    mass = np.array(
        [
            [prm[dyn.P_I1] + m2 * l1**2 + prm[dyn.P_MP] * r**2, m2 * l1 * l2],
            [m2 * l1 * l2, prm[dyn.P_I2] + m2 * l2**2],
        ]
    )
    k_mat = np.array(
        [
            [stiffness(nominal, s) * r**2 - (prm[dyn.P_M1] * prm[dyn.P_LC1] + m2 * l1) * g, 0.0],
            [0.0, -m2 * l2 * g],
        ]
    )
    w2 = np.linalg.eigvals(np.linalg.solve(mass, k_mat)).real
    return math.sqrt(w2.max()) / (2 * math.pi)


def _dominant_hz(signal, rate_hz):
    sig = signal - signal.mean()
    spec = np.abs(np.fft.rfft(sig * np.hanning(sig.size), n=16 * sig.size))
    f = np.fft.rfftfreq(16 * sig.size, 1 / rate_hz)
    return f[np.argmax(spec[1:]) + 1]


def test_closed_valve_oil_column_frequency(nominal, plant_params, chain):
    """Valve closed: the load oscillates on the oil columns at sqrt(k/M) within 5 %."""
    pp = _no_leak(
        plant_params,
        coulomb_friction_n=0.0,
        viscous_friction_ns_m=0.0,
        spool_noise_m=0.0,
    )
    heavy = dataclasses.replace(chain, link_inertia_kgm2=0.6)
    plant = HydraulicPlant(pp, nominal, heavy, tick_s=1e-4)
    plant.reset(cap_pressure_pa=3.3e6, rod_pressure_pa=3.7e6)
    s = []
    for _ in range(4000):
        plant.step(0.0)
        s.append(plant.piston()[0])
    s = np.array(s)
    assert np.ptp(s) > 1e-5
    measured = _dominant_hz(s, 1e4)
    predicted = _predicted_oil_column_hz(plant, nominal, float(np.mean(s)))
    assert measured == pytest.approx(predicted, rel=0.05)


def test_energy_never_grows_with_valve_closed(nominal, plant_params, chain):
    pp = _no_leak(plant_params)
    plant = HydraulicPlant(pp, nominal, chain)
    plant.reset(joint_rad=0.05, pendulum_rad=0.02, cap_pressure_pa=2.5e6, rod_pressure_pa=4.0e6)
    energies = [plant.energy()]
    for _ in range(1500):
        plant.step(0.0)
        energies.append(plant.energy())
    e = np.array(energies)
    assert e[0] - e[-1] > 0.01  # friction really dissipated something [J]
    assert np.max(np.diff(e)) <= 1e-9 * np.max(np.abs(e))


def test_pressures_stay_in_supply_range(nominal, plant_params, chain):
    plant = HydraulicPlant(plant_params, nominal, chain, locked=True)
    for _ in range(200):
        plant.step(plant_params.spool_limit_m)
    t = plant.truth()
    assert 0.0 <= t.rod_pressure_pa < 1e5
    assert nominal.supply_pressure_pa - 1e5 < t.cap_pressure_pa <= nominal.supply_pressure_pa


def test_with_the_pump_off_an_open_valve_lets_the_lines_fall_to_tank(nominal, plant_params, chain):
    plant = HydraulicPlant(plant_params, nominal, chain, locked=True)
    plant.set_supply_pressure(0.0)
    assert plant.supply_pressure_pa == 0.0
    plant.reset(cap_pressure_pa=3.0e6, rod_pressure_pa=3.0e6)
    for _ in range(200):
        plant.step(plant_params.spool_limit_m)  # cap side to the supply port, rod to tank
    t = plant.truth()
    assert t.cap_pressure_pa < 1e5 and t.rod_pressure_pa < 1e5
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="supply pressure"):
            plant.set_supply_pressure(bad)


def test_spool_saturates_and_follows_second_order(nominal, plant_params, chain):
    plant = HydraulicPlant(plant_params, nominal, chain, locked=True)
    for _ in range(21):
        plant.step(10.0)  # far beyond the limit
    assert plant.truth().spool_m == pytest.approx(plant_params.spool_limit_m, rel=1e-6)
    # a small step follows the analytic second-order response (150 Hz, damping 0.7)
    w = 2 * math.pi * plant_params.valve_natural_frequency_hz
    z = plant_params.valve_damping_ratio
    wd = w * math.sqrt(1 - z * z)
    fresh = HydraulicPlant(plant_params, nominal, chain, locked=True)
    u = 1e-5
    for k in range(1, 11):
        fresh.step(u)
        t = k * 1e-3
        exact = u * (
            1 - math.exp(-z * w * t) * (math.cos(wd * t) + z / (wd / w) * math.sin(wd * t))
        )
        assert fresh.truth().spool_m == pytest.approx(exact, rel=1e-4, abs=1e-12), k


def test_end_stop_limits_travel(nominal, plant_params, chain):
    """Full flow into the cap side: the piston reaches the stop and stays within the
    compliance the end-stop stiffness gives at full supply force (A+ P / k)."""
    plant = HydraulicPlant(plant_params, nominal, chain)
    for _ in range(1500):
        plant.step(plant_params.spool_limit_m)
    tr = plant.truth()
    squeeze = nominal.cap_area_m2 * nominal.supply_pressure_pa / plant_params.end_stop_stiffness_n_m
    assert nominal.cap_stroke_m < tr.piston_m <= nominal.cap_stroke_m + 1.2 * squeeze
    assert abs(tr.piston_rate_m_s) < 5e-3  # at rest against the stop
    assert tr.cap_pressure_pa == pytest.approx(nominal.supply_pressure_pa, rel=1e-3)


def test_sensors_are_seeded_noisy_and_quantised(nominal, plant_params, chain):
    a = HydraulicPlant(plant_params, nominal, chain, locked=True)
    b = HydraulicPlant(plant_params, nominal, chain, locked=True)
    c = HydraulicPlant(dataclasses.replace(plant_params, seed=99), nominal, chain, locked=True)
    ma = [a.measure() for _ in range(50)]
    mb = [b.measure() for _ in range(50)]
    mc = [c.measure() for _ in range(50)]
    assert ma == mb
    assert ma != mc
    caps = np.array([m.cap_pressure_pa for m in ma])
    assert np.std(caps) > 0.3 * plant_params.pressure_noise_pa
    q = plant_params.pressure_resolution_pa
    assert np.allclose(caps / q, np.round(caps / q))
    assert ma[0].pendulum_rad / plant_params.encoder_resolution_rad == pytest.approx(
        round(ma[0].pendulum_rad / plant_params.encoder_resolution_rad)
    )


def test_nan_command_is_refused(nominal, plant_params, chain):
    plant = HydraulicPlant(plant_params, nominal, chain)
    with pytest.raises(ValueError, match="finite"):
        plant.step(float("nan"))


@pytest.mark.parametrize("phi", [-0.5, -0.2, 0.0, 0.3, 0.8])
def test_compiled_geometry_matches_hydro_model(nominal, plant_params, chain, phi):
    """The plant's compiled lever geometry and hydro_model's are the same function."""
    from hydro_model import cylinder_geometry

    plant = HydraulicPlant(plant_params, nominal, chain)
    s_c, r_c, _ = dyn.cylinder_geometry(plant.prm, phi)
    s_m, r_m = cylinder_geometry(chain, phi)
    assert s_c == pytest.approx(s_m, abs=1e-12) and r_c == pytest.approx(r_m, rel=1e-12)
