"""Balancer laws: the paper's law, limits, give-up, and the LQR on the servo-chain model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydro_model import ChainParams, linearized_chain
from hydro_pendulum.balancer import Balancer, BalancerSettings, servo_chain_model


def _settings(setup, **kw):
    v = setup.values["balancer"]
    base = dict(
        law="paper",
        k_theta_n_deg=v["k_theta_n_deg"],
        k_theta_dot_n_s_deg=v["k_theta_dot_n_s_deg"],
        lqr_q=tuple(v["lqr_q"]),
        lqr_r=v["lqr_r"],
        force_limit_n=v["force_limit_n"],
        angle_limit_deg=v["angle_limit_deg"],
        velocity_cutoff_hz=20.0,
        rate_hz=1000.0,
        tr_s=v["tr_s"],
    )
    base.update(kw)
    return BalancerSettings(**base)


def _make(setup, **kw):
    v = setup.values["balancer"]
    return Balancer(_settings(setup, **kw), ChainParams.from_values(v), setup.nominal)


def test_paper_law_uses_degrees(setup):
    b = _make(setup, law="paper", k_theta_n_deg=3.0)
    assert b.update(0.0, math.radians(2.0)) == pytest.approx(6.0)


def test_force_limit_and_give_up(setup):
    b = _make(setup, law="paper", k_theta_n_deg=1000.0, force_limit_n=50.0, angle_limit_deg=20)
    assert b.update(0.0, math.radians(10.0)) == pytest.approx(50.0)
    assert b.update(0.0, math.radians(25.0)) == 0.0
    assert b.gave_up
    assert b.update(0.0, math.radians(1.0)) == 0.0  # stays given up


def test_lqr_closed_loop_is_stable(setup):
    b = _make(setup, law="lqr")
    v = setup.values["balancer"]
    a, bb = servo_chain_model(ChainParams.from_values(v), setup.nominal, v["tr_s"])
    eig = np.linalg.eigvals(a - bb @ b.k[None, :])
    assert eig.real.max() < -0.1


def test_paper_law_alone_cannot_stabilise_the_chain(setup):
    """NOTES.md sec. 9: F^d = K theta (+ K' theta_dot) leaves an unstable mode."""
    v = setup.values["balancer"]
    a, b = linearized_chain(ChainParams.from_values(v), setup.nominal)
    worst = []
    for k in np.linspace(0.5, 50, 30):
        for kd in np.linspace(0.0, 5, 11):
            gain = np.array([[0.0, -k * 180 / np.pi, 0.0, -kd * 180 / np.pi]])
            worst.append(np.linalg.eigvals(a - b @ gain).real.max())
    assert min(worst) > -1e-9  # at best marginal: never asymptotically stable
