"""The 2DOF design of Sec. III: coprime factors, Bezout, Q and R (docs/theory.md sec. 3-5)."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_servo.design import Tf, TwoDofDesign, bezout, coprime_factors, paper_design, printed_q13

S = 1j * np.logspace(0, 4.5, 40)


@pytest.fixture
def unc(nominal):
    return nominal.uncertainty


def test_coprime_factors_give_the_plant(unc):
    np_, dp = coprime_factors(unc)
    num, den = unc.num_den()
    plant = np.polyval(num, S) / np.polyval(den, S) / S
    assert np.allclose((np_ / dp)(S), plant, rtol=1e-9)


def test_bezout_identity(unc):
    np_, dp = coprime_factors(unc)
    ns, ds = bezout(unc)
    assert np.allclose(np_(S) * ns(S) + dp(S) * ds(S), 1.0, rtol=1e-9)
    total = np_ * ns + dp * ds
    assert total.zeros == () and total.poles == () and total.gain == pytest.approx(1.0)


@pytest.mark.parametrize("kp", [5.0, 30.0, 200.0])
def test_paper_q_gives_pure_proportional_feedback(unc, kp):
    fb = paper_design(unc, kp, 0.005).feedback
    assert fb.zeros == () and fb.poles == ()
    assert fb.gain == pytest.approx(kp, rel=1e-9)


def test_printed_eq13_matches_except_the_garbled_s1_term(unc):
    q = paper_design(unc, 30.0, 0.005).q
    qp = printed_q13(unc, 30.0)
    num, den = q.s_coeffs()
    nump, denp = qp.s_coeffs()
    assert np.allclose(den, denp, rtol=1e-9)
    assert num[0] == pytest.approx(nump[0], rel=1e-9)
    assert num[2] == pytest.approx(nump[2], rel=1e-9)
    assert num[1] != pytest.approx(nump[1], rel=1e-8)  # the garbled coefficient
    assert num[1] == pytest.approx(nump[1], rel=1e-4)


def test_feedforward_is_the_closed_form_of_the_notes(unc):
    kp, tr = 30.0, 0.005
    u1, u2, u3 = unc.u1_s, unc.u2, unc.u3
    ff = paper_design(unc, kp, tr).feedforward
    num = np.array([u1, 1 + kp * u1 * u2 * u3, kp * u3])
    den = u3 * np.polymul([u1 * u2, 1], [tr, 1])
    assert np.allclose(ff(S), np.polyval(num, S) / np.polyval(den, S), rtol=1e-8)
    assert ff.dc_gain == pytest.approx(kp)


def test_reference_to_output_is_first_order(unc):
    tr = 0.005
    t = paper_design(unc, 30.0, tr).reference_to_output()
    assert np.allclose(t(S), 1.0 / (tr * S + 1.0), rtol=1e-8)


def test_general_parametrisation_other_q(unc):
    """Q = 0 is another instance of (10): F_B = Ns/Ds, F_F = R/Ds."""
    r = Tf.const(2.0)
    d = TwoDofDesign(unc, Tf.const(0.0), r)
    ns, ds = bezout(unc)
    assert d.feedback.gain == pytest.approx(ns.gain / ds.gain)
    assert d.feedforward.gain == pytest.approx(2.0 / ds.gain)


def test_pi_q_gives_integral_feedback_and_keeps_the_reference_model(unc):
    from hydro_servo.design import pi_design

    kp, ki, tr = 30.0, 300.0, 0.005
    d = pi_design(unc, kp, ki, tr)
    assert all(p.real < 0 for p in d.q.poles)  # Q stable: internally stable on the nominal
    s = 2j * np.pi * np.logspace(-1, 3, 40)
    assert np.allclose(d.feedback(s), kp + ki / s, rtol=1e-6)
    assert np.allclose(d.reference_to_output()(s), 1 / (tr * s + 1), rtol=1e-6)
    lag = (unc.u1_s * unc.u2 * unc.u3 * s + unc.u3) / (unc.u1_s * s + 1)
    assert np.allclose(d.feedforward(s), (s / lag + kp + ki / s) / (tr * s + 1), rtol=1e-6)


def test_pi_design_refuses_an_integral_gain_that_makes_q_unstable(unc):
    """The nominal loop's cubic is Hurwitz only for Ki below ~1.1e4 at Kp = 30."""
    from hydro_servo.design import pi_design

    pi_design(unc, 30.0, 1.0e4, 0.005)
    with pytest.raises(ValueError, match="unstable"):
        pi_design(unc, 30.0, 2.0e4, 0.005)
