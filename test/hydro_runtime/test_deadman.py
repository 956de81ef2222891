"""The operator's dead-man: its heartbeat silent past the timeout latches the e-stop."""

from __future__ import annotations

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS

MS = 1_000_000


class Operator(Node):
    """Beats every 10 ms until ``stop_ns``."""

    NAME = "operator"

    def __init__(self, stop_ns: int) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.stop_ns = stop_ns

    def setup(self, ctx):
        self._beat = ctx.publisher(T.OPERATOR_HEARTBEAT)

    def tick(self):
        t = self.ctx.now_ns()
        if t < self.stop_ns and t % (10 * MS) == 0:
            self._beat.publish(m.empty_msg())


def _graph(timeout_s: float, stop_ns: int):
    values = load_setup(PARAMS, {"plant_sim": {"operator_heartbeat_timeout_s": timeout_s}})
    plant = NODE_CLASSES["plant_sim"](values.values["plant_sim"])
    return LockstepGraph([plant, Operator(stop_ns)], open_inputs=[T.VALVE_COMMAND.name]), plant


def test_a_silent_operator_latches_the_e_stop_after_the_timeout():
    g, plant = _graph(0.2, 500 * MS)  # the last beat at 490 ms
    g.run(0.68)
    assert not plant.guard.latched  # 190 ms of silence: within the timeout
    g.run(0.03)
    assert plant.guard.latched == (
        "operator heartbeat lost (no /rig/operator_heartbeat for 0.2 s): e-stop latched"
    )
    assert plant.summary()["latches"][0]["why"] == plant.guard.latched


def test_no_dead_man_by_default_and_none_before_the_first_heartbeat():
    g, plant = _graph(0.0, 0)  # the default: off, and no heartbeat ever
    g.run(1.0)
    assert not plant.guard.latched
    g, plant = _graph(0.2, 0)  # on, but no operator yet: nothing to lose
    g.run(1.0)
    assert not plant.guard.latched
