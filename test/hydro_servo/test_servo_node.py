"""The servo node on its topics: NaN inputs, a stale reference, the watchdog, enable_after_s."""

from __future__ import annotations

import itertools
import math

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS

MS = 1_000_000


class Rig(Node):
    """Publishes a steady sample and F^d every tick (ticks before the servo), with faults
    chosen per tick; records the servo's commands and diagnostics."""

    NAME = "rig"
    SPECS = ()

    def __init__(self, fault=lambda t: None):
        super().__init__({"rate_hz": 1000.0})
        self.fault = fault
        self.commands: list[tuple[int, tuple[float, ...], str]] = []
        self.diag: list[tuple[int, str]] = []

    def setup(self, ctx):
        self._cap = ctx.publisher(T.CAP_PRESSURE)
        self._rod = ctx.publisher(T.ROD_PRESSURE)
        self._js = ctx.publisher(T.JOINT_STATES)
        self._ref = ctx.publisher(T.FORCE_REF)
        ctx.subscribe(
            T.VALVE_COMMAND,
            lambda msg: self.commands.append(
                (ctx.now_ns(), tuple(msg.position), msg.header.frame_id)
            ),
        )
        ctx.subscribe(
            T.DIAGNOSTICS,
            lambda msg: self.diag.extend((ctx.now_ns(), s.message) for s in msg.status),
        )

    def tick(self):
        t = self.ctx.now_ns()
        f = self.fault(t) or {}
        if "ref" not in f.get("silent", ()):
            self._ref.publish(m.wrench_x(t, f.get("ref", 100.0)))
        if "samples" in f.get("silent", ()):
            return
        self._cap.publish(m.fluid_pressure(t, "cap", f.get("cap", 3.6e6)))
        self._rod.publish(m.fluid_pressure(t, "rod", 3.4e6))
        self._js.publish(m.joint_state(t, T.JOINT_NAMES, (f.get("s", 0.0), 0.0, 0.0, 0.0)))


def _servo(**over):
    values = load_setup(PARAMS, {"force_servo": over}).values["force_servo"]
    return NODE_CLASSES["force_servo"](values)


def _run(fault, seconds=0.05, **over):
    rig, servo = Rig(fault), _servo(**over)
    LockstepGraph([rig, servo]).run(seconds)
    return rig, servo


def test_steady_inputs_give_one_command_per_sample():
    rig, servo = _run(lambda t: None)
    assert len(rig.commands) == 50 and all(len(u) == 1 for _, u, _ in rig.commands)
    assert servo.commands == 50 and servo.dropped == 0


def test_nan_sample_is_dropped_with_an_explicit_stop():
    rig, servo = _run(lambda t: {"cap": math.nan} if 20 * MS <= t < 23 * MS else None)
    stops = [(t, why) for t, u, why in rig.commands if not u]
    assert [t for t, _ in stops] == [20 * MS, 21 * MS, 22 * MS]
    assert {why for _, why in stops} == {"non-finite input"}
    assert servo.dropped == 3
    assert len([1 for t, u, _ in rig.commands if u and t >= 23 * MS]) == 27  # resumes


def test_stale_reference_stops_the_servo_within_the_timeout():
    rig, servo = _run(lambda t: {"silent": ("ref",)} if t >= 20 * MS else None)
    first_stop = next(t for t, u, _ in rig.commands if not u)
    # the last F^d is stamped 19 ms: stale once the sample is input_timeout_s (5 ms) newer
    assert first_stop == 24 * MS
    assert servo.skipped_stale_ref == 50 - 24


def test_non_finite_reference_stops_at_the_next_sample():
    rig, _ = _run(lambda t: {"ref": math.inf} if t >= 20 * MS else None)
    assert next(t for t, u, _ in rig.commands if not u) == 20 * MS


def test_watchdog_reports_missing_inputs():
    rig, servo = _run(lambda t: {"silent": ("samples",)} if t >= 20 * MS else None, 0.06)
    assert servo.state == "inputs stale: not commanding"
    stale = [t for t, text in rig.diag if text == "inputs stale: not commanding"]
    # the watchdog ticks at 250 Hz: reported within the 5 ms timeout plus one watchdog period
    assert stale and 25 * MS <= stale[0] <= 29 * MS


def test_enable_after_s_holds_the_centred_spool():
    rig, _ = _run(lambda t: None, 0.05, enable_after_s=0.02)
    early = [u for t, u, _ in rig.commands if t < 20 * MS]
    late = [u for t, u, _ in rig.commands if t >= 20 * MS]
    assert early and all(u == (0.0,) for u in early)
    assert late and all(u[0] != 0.0 for u in late)


def _no_ref_until(t_ms):
    return lambda t: {"silent": ("ref",)} if t < t_ms * MS else None


def test_before_the_first_reference_the_measured_force_is_held():
    rig, servo = _run(_no_ref_until(20))
    held = [u[0] for t, u, _ in rig.commands if t < 20 * MS]
    after = [u[0] for t, u, _ in rig.commands if t >= 30 * MS]
    # commands (not stops) that hold the measured force: the spool stays where F is kept,
    # while F^d = 100 N (far from the measured force) moves it once the balancer is there
    assert len(held) == 20 and servo.hold_samples == 20 and servo.skipped_stale_ref == 0
    assert max(abs(u) for u in held) < 0.01 * min(abs(u) for u in after)


def test_the_balancer_takes_over_from_the_held_force_without_a_jump():
    def jump(blend_s):
        rig, _ = _run(_no_ref_until(20), restart_blend_s=blend_s)
        u = {t: pos[0] for t, pos, _ in rig.commands}
        return max(abs(u[(k + 1) * MS] - u[k * MS]) for k in range(19, 30))

    # the reference moves from the held force to F^d in restart_blend_s; nearly at once
    # (1 ms) the spool command jumps ~40x further in one sample
    assert jump(0.05) < 0.1 * jump(1e-3)


def test_holding_ends_after_hold_timeout_s():
    rig, servo = _run(_no_ref_until(1000), hold_timeout_s=0.01)
    stops = [t for t, u, why in rig.commands if not u]
    assert stops and stops[0] == 11 * MS and servo.hold_samples == 11


def _balancing_graph():
    from hydro_bringup.experiments.runs import pendulum_overrides

    v = load_setup(PARAMS, pendulum_overrides("proposed", -10.0, None)).values
    nodes = [NODE_CLASSES[n](v[n]) for n in ("plant_sim", "balancer", "force_servo")]
    graph = LockstepGraph(nodes)
    commands: list[float] = []
    angles: list[float] = []
    graph.tap(T.VALVE_COMMAND, lambda msg: commands.append(float(msg.position[0])))
    graph.tap(T.JOINT_STATES, lambda msg: angles.append(float(msg.position[2])))
    params: list[tuple[str, dict]] = []
    graph.tap(T.PARAMETERS, lambda msg: params.append((msg.node, m.parameters_of_event(msg))))
    named = dict(zip(("plant", "balancer", "servo"), nodes, strict=True))
    return graph, named, commands, angles, params


def test_live_tuning_takes_new_gains_bumplessly_and_records_them():
    """ros2 param set's path, in lockstep: new Kp and Tr for the servo and a new LQR weight
    for the balancer while the pendulum balances: the spool command does not jump, the
    pendulum stays up, the new values are published (the bag keeps both sets)."""
    graph, nodes, commands, angles, params = _balancing_graph()
    servo, balancer = nodes["servo"], nodes["balancer"]
    graph.run(3.0)
    k0 = len(commands)
    before = [abs(b - a) for a, b in itertools.pairwise(commands[-200:])]
    kp = servo.params["kp_1_s"] * 1.5
    assert servo.retune({"kp_1_s": kp, "tr_s": servo.params["tr_s"] * 1.2}) == ""
    assert balancer.retune({"lqr_r": balancer.params["lqr_r"] * 2.0}) == ""
    graph.run(3.0)
    assert servo.servo.settings.kp_1_s == kp and servo.params["kp_1_s"] == kp
    after = [abs(b - a) for a, b in itertools.pairwise(commands[k0 - 1 : k0 + 21])]
    assert max(after) <= 3 * max(before) + 1e-9, (max(after), max(before))
    assert abs(math.degrees(angles[-1])) < 1.0  # still balanced
    assert servo.summary()["servo_retunes"] == 1 and servo.summary()["servo_restarts"] == 0
    # published again (the first set went out when the graph was built, before the tap)
    servo_sets = [p for n, p in params if n == "/force_servo"]
    assert len(servo_sets) == 1 and servo_sets[0]["kp_1_s"] == kp
    graph.shutdown()


def test_live_tuning_refuses_read_only_unknown_and_bad_values_and_changes_nothing():
    graph, nodes, _, _, _ = _balancing_graph()
    servo = nodes["servo"]
    kp = servo.params["kp_1_s"]
    assert "read-only while force_servo runs" in servo.retune({"servo": "conventional"})
    assert "no parameter 'kp'" in servo.retune({"kp": 1.0})
    assert "out of range" in servo.retune({"kp_1_s": 20.0, "td_s": -1.0})  # all or none
    assert servo.params["kp_1_s"] == kp and servo.servo.settings.kp_1_s == kp
    assert "needs 5 weights" in nodes["balancer"].retune({"lqr_q": [1.0, 2.0]})
    assert "has no live tuning" in nodes["plant"].retune({})
    graph.shutdown()
