"""The SIL plant node: the tick's integration done ahead when the command comes, and the result
the same as integrating in the tick, whatever arrives in between (e-stop, a newer command,
nothing)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from hydro_plant_sim import dynamics as dyn
from hydro_plant_sim import plant as plant_mod
from hydro_plant_sim.node import PlantNode
from hydro_plant_sim.plant import HydraulicPlant
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.params_file import ParamStack

from ..conftest import PARAMS

MS = 1_000_000


class _Ctx:
    """A hand-driven context: the test sets the clock and calls the callbacks."""

    def __init__(self) -> None:
        self.t_ns = 0
        self.subs: dict[str, list] = defaultdict(list)
        self.published: dict[str, list] = defaultdict(list)
        self.services: dict[str, object] = {}

    def now_ns(self) -> int:
        return self.t_ns

    def monotonic_ns(self) -> int:
        return self.t_ns

    def publisher(self, topic):
        ctx = self

        class _P:
            def publish(self, msg) -> None:
                ctx.published[topic.name].append(msg)

        return _P()

    def subscribe(self, topic, callback, wake: bool = True, on_malformed=None) -> None:
        self.subs[topic.name].append(callback)

    def service(self, service, handler) -> None:
        self.services[service.name] = handler

    def log(self, level: str, text: str) -> None:
        pass

    def send(self, topic, msg) -> None:
        for cb in self.subs[topic.name]:
            cb(msg)


@pytest.fixture()
def node_and_ctx():
    node = PlantNode(ParamStack.load([PARAMS]).for_node("/plant_sim", PlantNode.SPECS))
    ctx = _Ctx()
    node.attach(ctx)
    return node, ctx


@pytest.fixture()
def rk4_calls(monkeypatch):
    calls = []
    real = dyn.rk4_tick

    def counted(*args):
        calls.append(args[1])  # the spool command
        return real(*args)

    monkeypatch.setattr(plant_mod.dyn, "rk4_tick", counted)
    return calls


def _reference_plant(node) -> HydraulicPlant:
    """A plant like the node's, stepped the plain way (integrating in the tick)."""
    pp = node.plant_params
    ref = HydraulicPlant(pp, node.nominal, node.plant.chain, tick_s=1e-3)
    ref.reset(joint_rad=pp.initial_joint_rad, pendulum_rad=pp.initial_pendulum_rad)
    return ref


def _command(ctx, stamp_ns: int, u_m: float) -> None:
    ctx.send(T.VALVE_COMMAND, m.joint_state(stamp_ns, ("valve_spool",), (u_m,)))


def test_tick_adopts_the_state_integrated_when_the_command_came(node_and_ctx, rk4_calls):
    node, ctx = node_and_ctx
    ref = _reference_plant(node)
    node.tick()  # sample 0: nothing to integrate yet
    spools = 2e-5 * np.sin(np.arange(50) / 5.0)
    for k, u in enumerate(spools):
        n = len(rk4_calls)
        ctx.t_ns = k * MS + 150_000  # the command for sample k, 150 us after it
        _command(ctx, k * MS, float(u))
        assert rk4_calls[n:] == [u]  # integrated on arrival
        ctx.t_ns = (k + 1) * MS
        node.tick()
        assert len(rk4_calls) == n + 1  # the tick only adopted it
        ref.step(float(u))
        np.testing.assert_array_equal(node.plant.x, ref.x)
    assert node.late_ticks == 0 and node.guard.safe_cycles == 0


def test_what_arrives_after_the_command_still_decides_the_interval(node_and_ctx, rk4_calls):
    """A newer command replaces the one integrated ahead; an e-stop after the command, or a
    command gone stale by the tick, makes the tick integrate the safe spool instead."""
    node, ctx = node_and_ctx
    ref = _reference_plant(node)
    safe = node.plant_params.safe_spool_m
    node.tick()
    applied = []
    # k = 0: two commands for the interval, the newer one (a later stamp) counts
    ctx.t_ns = 100_000
    _command(ctx, 0, 3e-5)
    ctx.t_ns = 200_000
    _command(ctx, 50_000, -2e-5)
    ctx.t_ns = MS
    node.tick()
    applied.append(-2e-5)
    # k = 1: a command, then the e-stop before the tick
    ctx.t_ns = MS + 100_000
    _command(ctx, MS, 4e-5)
    ctx.send(T.ESTOP, m.bool_msg(True))
    n = len(rk4_calls)
    ctx.t_ns = 2 * MS
    node.tick()
    assert len(rk4_calls) == n + 1 and rk4_calls[-1] == safe  # redone with the safe spool
    applied.append(safe)
    for u in applied:
        ref.step(u)
    np.testing.assert_array_equal(node.plant.x, ref.x)
    assert node.guard.latched == "e-stop latched"


def test_a_command_stale_at_the_tick_is_not_adopted(node_and_ctx, rk4_calls):
    node, ctx = node_and_ctx
    timeout_ns = node.guard.timeout_ns
    node.tick()
    ctx.t_ns = 100_000
    _command(ctx, 0, 3e-5)
    ctx.t_ns = timeout_ns + 200_000  # the next tick comes after the command timeout
    x0 = node.plant.x.copy()
    node.tick()
    assert rk4_calls[-1] == node.plant_params.safe_spool_m
    ref = x0.copy()
    dyn.rk4_tick(ref, node.plant_params.safe_spool_m, node.plant.prm, node.plant.locked,
                 node.plant.tick_s, node.plant_params.substeps)  # fmt: skip
    np.testing.assert_array_equal(node.plant.x, ref)
    assert node.guard.reason.startswith("stale command")


def test_a_sustained_oscillation_is_logged_live_as_it_begins(node_and_ctx):
    """The SIL plant has no envelope to latch; it says on its log (the launcher's console)
    when the driving force starts to oscillate, with amplitude and frequency."""
    from dataclasses import replace

    node, ctx = node_and_ctx
    logs: list[tuple[int, str, str]] = []
    ctx.log = lambda level, text: logs.append((ctx.t_ns, level, text))  # type: ignore[method-assign]
    base = node.plant.measure()
    swing_pa = 2.0e6  # the cap pressure +-2 MPa at 2 Hz: the force +- A+ * 2 MPa
    for k in range(10_000):
        ctx.t_ns = k * MS
        cap = base.cap_pressure_pa + swing_pa * np.sin(2 * np.pi * 2.0 * k / 1000.0)
        node.publish_measurement(replace(base, cap_pressure_pa=cap), ctx.t_ns)
    said = [(t, text) for t, level, text in logs if level == "warn"]
    assert len(said) == 1, logs
    t_ns, text = said[0]
    assert text.startswith("sustained oscillation of the driving force: +-")
    amp = float(text.split("+-")[1].split(" N")[0])
    assert amp == pytest.approx(node.nominal.cap_area_m2 * swing_pa, rel=0.2)
    assert float(text.split(" at ")[1].split(" Hz")[0]) == pytest.approx(2.0, rel=0.15)
    assert t_ns < 4_000 * MS  # 10 swings of a 2 Hz swing: within ~3 s
