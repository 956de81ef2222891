"""The lockstep graph: order, determinism, and the valve side's reaction to bad commands."""

from __future__ import annotations

import math

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS


class Probe(Node):
    """Records what reaches it and can publish valve commands of its choosing."""

    NAME = "probe"
    SPECS = ()

    def __init__(self, command=None):
        super().__init__({"rate_hz": 1000.0})
        self.command = command
        self.samples = []
        self.diag = []

    def setup(self, ctx):
        self._pub = ctx.publisher(T.VALVE_COMMAND)
        ctx.subscribe(T.CAP_PRESSURE, lambda msg: self.samples.append(m.stamp_ns(msg)))
        ctx.subscribe(T.DIAGNOSTICS, lambda msg: self.diag.extend(s.message for s in msg.status))

    def tick(self):
        assert self.ctx is not None
        u = self.command(self.ctx.now_ns()) if self.command else None
        if u is not None:
            self._pub.publish(m.joint_state(self.ctx.now_ns(), ["valve_spool"], [u]))


def _plant(**over):
    return NODE_CLASSES["plant_sim"](load_setup(PARAMS, {"plant_sim": over}).values["plant_sim"])


def test_samples_are_stamped_by_tick():
    probe = Probe()
    g = LockstepGraph([_plant(), probe])
    g.run(0.01)
    assert probe.samples == [k * 1_000_000 for k in range(10)]


def test_stale_command_puts_spool_to_safe_within_cycles():
    # commands for 50 ms, then silence
    plant = _plant(lock_piston=True, safe_spool_m=0.0)
    probe = Probe(lambda t: 3e-4 if t < 50_000_000 else None)
    g = LockstepGraph([plant, probe])
    g.run(0.05)
    assert plant.plant.truth().spool_m > 2e-4
    g.run(0.006)  # 5 ms timeout + 1 tick
    assert "stale" in plant.guard.reason
    g.run(0.02)
    assert abs(plant.plant.truth().spool_m) < 1e-5
    assert any("stale" in d for d in probe.diag)


def test_nan_command_is_rejected_and_reported():
    plant = _plant(lock_piston=True)
    probe = Probe(lambda t: float("nan"))
    LockstepGraph([plant, probe]).run(0.01)
    assert plant.guard.dropped == {"non-finite": 10}  # one command a tick, each rejected
    assert abs(plant.plant.truth().spool_m) < 1e-9
    assert any("non-finite" in d for d in probe.diag)


def test_same_seed_same_messages():
    def run():
        setup = load_setup(PARAMS, {"plant_sim": {"initial_pendulum_rad": math.radians(-5)}})
        v = setup.values
        got = []

        class Tap(Probe):
            def setup(self, ctx):
                for topic in T.CONTROL_TOPICS:
                    ctx.subscribe(
                        topic, lambda msg, t=topic: got.append(m.serialize(msg, t.msgtype))
                    )

            def tick(self):
                pass

        nodes = [NODE_CLASSES[n](v[n]) for n in ("plant_sim", "balancer", "force_servo")]
        LockstepGraph([*nodes, Tap()]).run(0.3)
        return got

    a, b = run(), run()
    assert len(a) == 5 * 300
    assert a == b
