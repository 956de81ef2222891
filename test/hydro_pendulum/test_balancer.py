"""Balancer laws: the paper's law, limits, give-up, and the LQR on the servo-chain model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydro_model import ChainParams, linearized_chain
from hydro_pendulum.balancer import Balancer, BalancerSettings, servo_chain_model
from hydro_pendulum.node import BalancerNode
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node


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
    """docs/theory.md sec. 8: F^d = K theta (+ K' theta_dot) leaves an unstable mode."""
    v = setup.values["balancer"]
    a, b = linearized_chain(ChainParams.from_values(v), setup.nominal)
    worst = []
    for k in np.linspace(0.5, 50, 30):
        for kd in np.linspace(0.0, 5, 11):
            gain = np.array([[0.0, -k * 180 / np.pi, 0.0, -kd * 180 / np.pi]])
            worst.append(np.linalg.eigvals(a - b @ gain).real.max())
    assert min(worst) > -1e-9  # at best marginal: never asymptotically stable


class _Feed(Node):
    """Publishes joint states and pressures each tick; keeps every F^d with its stamp."""

    NAME = "feed"
    SPECS = ()

    def __init__(self) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.refs: list[tuple[int, float]] = []
        self.sent: list[int] = []

    def setup(self, ctx):
        self._js = ctx.publisher(T.JOINT_STATES)
        self._cap = ctx.publisher(T.CAP_PRESSURE)
        self._rod = ctx.publisher(T.ROD_PRESSURE)
        ctx.subscribe(
            T.FORCE_REF, lambda msg: self.refs.append((m.stamp_ns(msg), msg.wrench.force.x))
        )

    def tick(self):
        t = self.ctx.now_ns()
        theta = 0.01 * len(self.sent)  # a ramp: every F^d differs
        self._cap.publish(m.fluid_pressure(t, "cap", 3e6))
        self._rod.publish(m.fluid_pressure(t, "rod", 3e6))
        self._js.publish(m.joint_state(t, ["piston", "joint", "pendulum"], [0.0, 0.0, theta]))
        self.sent.append(t)


@pytest.mark.parametrize("delay", [0, 3])
def test_reference_delay_publishes_each_sample_d_samples_late(setup, delay):
    from hydro_bringup.setups import load_setup

    from ..conftest import PARAMS

    values = load_setup(PARAMS, {"balancer": {"reference_delay_samples": delay}}).values
    feed, bal = _Feed(), BalancerNode(values["balancer"])
    g = LockstepGraph([feed, bal])
    g.run(0.02)
    stamps = [s for s, _ in feed.refs]
    # every sample's F^d, in order, with that sample's stamp; the last `delay` still queued
    assert stamps == feed.sent[: len(feed.sent) - delay]
    ref0 = BalancerNode(values["balancer"])
    g0 = LockstepGraph([(f0 := _Feed()), ref0])
    g0.run(0.02)
    assert [f for _, f in feed.refs] == [f for _, f in f0.refs][: len(feed.refs)]
    g.shutdown()
    g0.shutdown()


def test_delay_margin_experiment_finds_the_loop_breaking(tmp_path):
    from hydro_bringup.experiments.results import delay_margin

    rows = delay_margin(tmp_path, delays=(0, 8), servos=("proposed",), duration_s=4.0)
    assert [r["delay_samples"] for r in rows] == [0, 8]
    assert rows[0]["balanced"] and not rows[1]["balanced"]


def test_the_paper_law_has_a_growing_mode_wherever_the_sweep_looked(setup):
    """F^d = K_theta theta on the linearised chain with the servo's reference model and
    joint damping: a pole in the right half-plane over the paper-law sweep's whole box
    (config/sweeps/paper_law.yaml: K_theta 0.2-200 N/deg, damping 0.001-20 N m s/rad)."""
    import numpy as np

    from hydro_pendulum.stability import paper_law_growth_rate

    tr = setup.values["force_servo"]["tr_s"]
    worst = min(
        paper_law_growth_rate(setup.chain, setup.nominal, k, c, tr)
        for k in np.geomspace(0.2, 200, 25)
        for c in np.geomspace(1e-3, 20, 15)
    )
    assert worst > 0.0
    # at the configured gain it falls fast: a pole pair near +3 1/s
    assert paper_law_growth_rate(setup.chain, setup.nominal, 2.0, 0.01, tr) > 2.0
