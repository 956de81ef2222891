"""Discretisation at 1 kHz: frequency response, sampled closed loop (docs/theory.md sec. 6)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sg

from hydro_servo.servo import ForceServo, ServoSettings


def _servo(setup, kind="proposed"):
    v = setup.values["force_servo"]
    return ForceServo(
        setup.nominal,
        ServoSettings(
            kind,
            v["kp_1_s"],
            v["tr_s"],
            v["td_s"],
            setup.rate_hz,
            v["spool_limit_m"],
            v["gf_guard_pa"],
            v["prewarp_hz"],
            v["ki_1_s2"],
        ),
    )


def _closed_loop(setup, servo, n, disturbance_n_s=0.0):
    """Nominal plant unc(s)/s (exact ZOH) with a constant input disturbance in ``v`` (a
    leak), the sampled servo's law; the unit reference step's response."""
    unc = setup.nominal.uncertainty
    num, den = unc.num_den()
    a, b, c, _ = sg.tf2ss(num, np.polymul(den, [1.0, 0.0]))
    ad, bd, cd, _, _ = sg.cont2discrete((a, b, c, np.zeros((1, 1))), 1 / setup.rate_hz, "zoh")
    servo.reset(0.0, 0.0)
    x = np.zeros((a.shape[0], 1))
    y = np.empty(n)
    for k in range(n):
        y[k] = (cd @ x).item()
        v, e = servo.law(1.0, y[k])
        servo.integrate(e, False, v)
        x = ad @ x + bd * (v + disturbance_n_s)
    return y


def test_discrete_ff_matches_continuous_to_100hz(setup):
    servo = _servo(setup)
    f = np.linspace(0.5, 100.0, 400)
    cont = servo.feedforward_tf(2j * np.pi * f)
    _, disc = sg.freqz(servo.ff.b, servo.ff.a, worN=2 * np.pi * f / setup.rate_hz)
    err = np.abs(disc - cont) / np.abs(cont)
    assert err.max() <= 0.02, f"max relative error {err.max():.4f}"


def test_sampled_closed_loop_on_nominal_plant_is_first_order(setup):
    """Nominal plant unc(s)/s (exact ZOH), sampled servo: step within 1 % of 1/(Tr s+1)."""
    servo = _servo(setup)
    unc = setup.nominal.uncertainty
    num, den = unc.num_den()
    t_s = 1.0 / setup.rate_hz
    a, b, c, _ = sg.tf2ss(num, np.polymul(den, [1.0, 0.0]))
    ad, bd, cd, _, _ = sg.cont2discrete((a, b, c, np.zeros((1, 1))), t_s, "zoh")
    servo.ff.reset(0.0)
    x = np.zeros((a.shape[0], 1))
    n = 300
    y = np.empty(n)
    for k in range(n):
        y[k] = (cd @ x).item()
        v = servo.ff.step(1.0) - servo.kp * y[k]
        x = ad @ x + bd * v
    tr = setup.values["force_servo"]["tr_s"]
    ideal = 1.0 - np.exp(-np.arange(n) * t_s / tr)
    assert np.max(np.abs(y - ideal)) <= 0.01
    assert y[-1] == pytest.approx(1.0, abs=1e-3)


def test_integral_action_removes_the_offset_a_leak_leaves(setup):
    """A constant leak (input disturbance) leaves the proposed servo an offset of d/Kp;
    proposed_i returns to the reference, and still follows 1/(Tr s+1) without the leak."""
    kp = setup.values["force_servo"]["kp_1_s"]
    leak = -0.3 * kp  # would leave 30 % of the unit step
    n = 4000
    p = _closed_loop(setup, _servo(setup, "proposed"), n, leak)
    pi = _closed_loop(setup, _servo(setup, "proposed_i"), n, leak)
    assert p[-1] == pytest.approx(0.7, abs=0.01)
    assert abs(pi[-1] - 1.0) < 1e-3
    clean = _closed_loop(setup, _servo(setup, "proposed_i"), 300)
    tr = setup.values["force_servo"]["tr_s"]
    ideal = 1.0 - np.exp(-np.arange(300) / setup.rate_hz / tr)
    assert np.max(np.abs(clean - ideal)) <= 0.01


def test_the_integral_stops_while_the_spool_saturates_in_its_direction(setup):
    servo = _servo(setup, "proposed_i")
    servo.reset(0.0, 0.0)
    servo.integrate(100.0, True, 1e-3)  # saturated, error pushes further: no windup
    assert servo.integral_n_s == 0.0
    servo.integrate(100.0, True, -1e-3)  # saturated the other way: integrating unwinds
    assert servo.integral_n_s > 0.0
    servo.integrate(100.0, False, 1e-4)
    assert servo.integral_n_s == pytest.approx(2 * 100.0 * servo.ki / setup.rate_hz)


def test_conventional_feedforward_is_kp_plus_pseudo_derivative(setup):
    servo = _servo(setup, "conventional")
    td = setup.values["force_servo"]["td_s"]
    kp = servo.kp
    s = 2j * np.pi * np.array([1.0, 10.0, 50.0])
    assert np.allclose(servo.feedforward_tf(s), kp + s / (td * s + 1), rtol=1e-9)
    assert servo.ff.dc_gain == pytest.approx(kp)


def test_both_servos_share_the_feedback_gain(setup):
    assert _servo(setup).kp == pytest.approx(_servo(setup, "conventional").kp)


def test_spool_command_is_v_over_gf_and_saturates(setup):
    servo = _servo(setup)
    nom = setup.nominal
    servo.reset(0.0, 0.0)
    out = servo.update(10.0, 0.0, 3.5e6, 3.5e6)
    from hydro_model import input_gain

    g = input_gain(nom, 0.0, 3.5e6, 3.5e6, 1.0 if out.v_n_s >= 0 else -1.0, 1e5)
    assert out.u_m == pytest.approx(out.v_n_s / g)
    big = servo.update(1e7, 0.0, 3.5e6, 3.5e6)
    assert big.saturated and big.u_m == pytest.approx(setup.values["force_servo"]["spool_limit_m"])


def _servo_tfs(setup):
    """The feedforward of each servo kind (what the servos discretise, with proposed_i's
    reference model 1/(Tr s + 1))."""
    return [_servo(setup, k).feedforward_tf for k in ("proposed", "conventional", "proposed_i")]


def test_the_bilinear_map_and_rest_state_are_scipy_signals(setup):
    """filters.bilinear / steady_state against scipy.signal.bilinear / lfilter_zi on the
    servos' own transfer functions, plain and prewarped, and a few others."""
    from hydro_servo.filters import bilinear, steady_state

    cases = [tf.s_coeffs() for tf in _servo_tfs(setup)]
    tr_s = setup.values["force_servo"]["tr_s"]
    cases += [([1.0 / tr_s], [1.0, 1.0 / tr_s]), ([2e-3, 1.0], [1e-6, 3e-3, 1.0])]
    cases += [([1.0, 0.0], [1.0, 1.0])]
    cases += [([5.0, 3.0, 1.0], [1.0, 2.0, 1.0, 0.5]), ([0.0, 4.0], [2.0, 8.0])]
    for num, den in cases:
        for fs in (setup.rate_hz, 377.3):
            b, a = bilinear(np.asarray(num), np.asarray(den), fs)
            b_ref, a_ref = sg.bilinear(num, den, fs=fs)
            assert b == pytest.approx(b_ref, rel=1e-9, abs=1e-12), (num, den)
            assert a == pytest.approx(a_ref, rel=1e-9, abs=1e-12), (num, den)
            assert steady_state(b, a) == pytest.approx(sg.lfilter_zi(b, a), rel=1e-9, abs=1e-12)
    assert steady_state([2.0], [1.0]).size == 0  # a gain has no state


def test_the_real_time_nodes_start_without_scipy_signal():
    """scipy.signal imports scipy.stats, interpolate and spatial: seconds of every real-time
    process's start on a slow machine. The container and every control node do without."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import hydro_runtime.container, hydro_plant_sim.node, hydro_servo.node\n"
        "import hydro_pendulum.node, hydro_can_driver.node, hydro_servo.experiment_node\n"
        "print('SIGNAL', 'scipy.signal' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "SIGNAL False" in out.stdout, (out.stdout + out.stderr)[-800:]
