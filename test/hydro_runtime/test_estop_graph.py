"""E-stop on the whole pendulum graph in lockstep: latched safe state, reset, bumpless restart."""

from __future__ import annotations

import itertools
import math

from hydro_bringup.experiments.runs import pendulum_overrides
from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS

MS = 1_000_000


class Operator(Node):
    """Presses the e-stop, releases it and resets at given times; records commands."""

    NAME = "operator"
    SPECS = ()

    def __init__(self, events):
        super().__init__({"rate_hz": 1000.0})
        self.events = dict(events)  # t_ns -> "estop" | "release" | "reset"
        self.commands: list[tuple[int, float]] = []

    def setup(self, ctx):
        self._estop = ctx.publisher(T.ESTOP)
        self._reset = ctx.publisher(T.ESTOP_RESET)
        ctx.subscribe(
            T.VALVE_COMMAND,
            lambda msg: self.commands.append((ctx.now_ns(), float(msg.position[0]))),
        )

    def tick(self):
        what = self.events.get(self.ctx.now_ns())
        if what == "estop":
            self._estop.publish(m.bool_msg(True))
        elif what == "release":
            self._estop.publish(m.bool_msg(False))
        elif what == "reset":
            self._reset.publish(m.empty_msg())


def _graph(events):
    values = load_setup(PARAMS, pendulum_overrides("proposed", -16.0, None)).values
    plant = NODE_CLASSES["plant_sim"](values["plant_sim"])
    balancer = NODE_CLASSES["balancer"](values["balancer"])
    servo = NODE_CLASSES["force_servo"](values["force_servo"])
    op = Operator(events)
    return LockstepGraph([plant, balancer, servo, op]), plant, servo, op


def test_estop_latches_until_reset_and_the_servo_restarts_bumplessly():
    t_stop, t_release, t_reset = 3000 * MS, 3020 * MS, 3040 * MS
    g, plant, servo, op = _graph({t_stop: "estop", t_release: "release", t_reset: "reset"})
    g.run(3.0)
    assert plant.guard.reason == "ok"  # balancing
    g.run(0.002)
    assert plant.guard.reason == "e-stop latched"
    g.run(0.030)  # released at 3.020 s: still latched, the servo silent
    assert plant.guard.reason == "e-stop latched"
    assert abs(plant.plant.truth().spool_m) < 2e-5  # the spool has closed
    silent = [u for t, u in op.commands if t_stop + 2 * MS <= t < t_reset]
    assert silent == []
    assert servo.state.startswith("e-stop latched")
    g.run(0.2)
    assert plant.guard.reason == "ok" and servo.restarts == 1
    after = [u for t, u in op.commands if t > t_reset]
    # bumpless: the first commands start at the centred spool, and no step larger than a
    # tenth of the travel between samples while the reference blends back to F^d
    assert abs(after[0]) < 1e-4
    steps = [abs(b - a) for a, b in itertools.pairwise(after[:51])]
    assert max(steps) < 1e-4
    g.run(3.0)
    theta = plant.plant.truth().pendulum_rad
    assert abs(math.degrees(theta)) < 2.0  # caught again after 40 ms of safe valve
    # the run's record of it, for its verdict: when and why
    assert plant.summary()["latches"] == [{"t_ns": t_stop, "why": "e-stop latched"}]


def test_reset_while_the_estop_is_held_is_refused():
    g, plant, servo, _ = _graph({1000 * MS: "estop", 1010 * MS: "reset"})
    g.run(1.1)
    assert plant.guard.reason == "e-stop latched" and plant.guard.resets == 0
    assert servo.restarts == 0 and servo.state.startswith("e-stop latched")
