"""Batched lockstep: many runs of the pendulum graph advanced together in compiled code.

A sweep's runs differ only in their parameters, and a lockstep tick costs tens of
microseconds of Python spread over the nodes while the plant's compiled RK4 is a fraction
of it. Here each run is built from its own nodes (:class:`~hydro_plant_sim.node.PlantNode`,
:class:`~hydro_pendulum.node.BalancerNode`, :class:`~hydro_servo.node.ServoNode`, from the
same parameters as its graph), their cores' arrays are stacked one row per run, and one
numba function advances every run by a block of ticks, calling the functions the nodes
call: :func:`~hydro_plant_sim.dynamics.rk4_tick`,
:func:`~hydro_plant_sim.plant.sensor_values`, :func:`~hydro_pendulum.law_step.balancer_step`,
:func:`~hydro_servo.law.servo_step` (interpreted in the nodes, compiled here).

The tick is the lockstep graph's (:mod:`hydro_runtime.lockstep`): the plant integrates
``[k-1, k)`` with the command for sample ``k - 1`` and samples ``k`` (its own noise
stream); the balancer's ``F^d`` and the servo's command for sample ``k`` follow at once;
the servo commands 0 until ``enable_after_s``, its filters run from sample 0; the valve
side's guard takes each command. That is the graph's path while nothing goes wrong. A run
that leaves it (a non-finite sample, a command the guard would refuse) stops here and is
run again as a node graph (:func:`run_batch`), as is a run whose parameters the batch
does not model (a delayed ``F^d``, a command timeout shorter than a tick, a latch file).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from hydro_plant_sim.plant import HydraulicPlant

__all__ = ["SIGNALS", "PendulumBatch", "batch_unsupported", "run_batch", "series_of"]

#: the signals kept per run and tick, in this order
SIGNALS = ("cap_pa", "rod_pa", "piston_m", "joint_rad", "pendulum_rad", "spool_m", "ref_n", "cmd_m")
_NOISE_BLOCK = HydraulicPlant.NOISE_BLOCK  # as the plant draws its noise
A = np.ndarray


@cache
def _kernel() -> Callable[..., None]:
    """The compiled block advance (numba: compiled once per process, on first use)."""
    from numba import njit
    from numba.extending import register_jitable

    from hydro_model import packed
    from hydro_pendulum import law_step
    from hydro_plant_sim import dynamics, plant
    from hydro_servo import law

    for fn in (
        packed.volumes_nv,
        packed.driving_force_nv,
        packed.casimir_potential_nv,
        packed.orifice_gains_nv,
        packed.input_gain_nv,
        law.filter_step,
        law.integrate_step,
        law.law_step,
        law.servo_step,
        law_step.rate_step,
        law_step.balancer_step,
        plant.quantize,
        plant.sensor_values,
    ):
        register_jitable(fn)
    rk4_tick = dynamics.rk4_tick
    sensor_values = plant.sensor_values
    balancer_step = law_step.balancer_step
    servo_step = law.servo_step
    casimir = packed.casimir_potential_nv
    force_of = packed.driving_force_nv

    @njit(cache=False)
    def advance(  # one row of every core's arrays per run
        k0: int, k1: int, x: A, prm: A, locked: A, dt: float, substeps: A, cap_port: int,
        rod_port: int, sensor_cfg: A, noise: A,
        b_cfg: A, b_gain: A, b_state: A, b_nv: A,
        s_cfg: A, s_nv: A, ff_b: A, ff_a: A, ff_z: A, ff_zi: A, rm_b: A, rm_a: A, rm_z: A,
        rm_zi: A, s_state: A,
        period_ns: int, enable_ns: A, limit_m: A, u_held: A, alive: A, saturated: A, out: A,
    ) -> None:  # fmt: skip
        for i in range(x.shape[0]):
            if not alive[i]:
                continue
            u = u_held[i]
            for k in range(k0, k1):
                if k > 0:
                    rk4_tick(x[i], u, prm[i], locked[i], dt, substeps[i])
                ok = True
                for j in range(x.shape[1]):
                    if not math.isfinite(x[i, j]):
                        ok = False
                if not ok:
                    alive[i] = False
                    break
                cap, rod, piston, joint, pend, spool = sensor_values(
                    x[i], prm[i], cap_port, rod_port, noise[i, k - k0], sensor_cfg[i]
                )
                force = force_of(b_nv[i], cap, rod)
                f_ref = balancer_step(
                    b_cfg[i], b_gain[i], b_state[i], joint, pend,
                    force if math.isfinite(force) else 0.0,
                )  # fmt: skip
                if not (math.isfinite(f_ref) and math.isfinite(cap) and math.isfinite(rod)):
                    alive[i] = False
                    break
                if k == 0:  # the servo's filters start in steady state for sample 0
                    r0 = f_ref + casimir(s_nv[i], piston)
                    for j in range(ff_z.shape[1]):
                        ff_z[i, j] = ff_zi[i, j] * r0
                    for j in range(rm_z.shape[1]):
                        rm_z[i, j] = rm_zi[i, j] * r0
                    s_state[i, 0] = 0.0
                u_m, _, _, _, _, sat = servo_step(
                    s_cfg[i], s_nv[i], ff_b[i], ff_a[i], ff_z[i], rm_b[i], rm_a[i], rm_z[i],
                    s_state[i], f_ref, piston, cap, rod,
                )  # fmt: skip
                if k * period_ns < enable_ns[i]:
                    u = 0.0  # disabled: the safe command, the filters running
                else:
                    u = u_m
                    saturated[i] += sat
                if not math.isfinite(u) or abs(u) > limit_m[i] * (1 + 1e-9):
                    alive[i] = False  # the guard would refuse it: the graph's path ends
                    break
                o = out[i]
                o[0, k] = cap
                o[1, k] = rod
                o[2, k] = piston
                o[3, k] = joint
                o[4, k] = pend
                o[5, k] = spool
                o[6, k] = f_ref
                o[7, k] = u
            u_held[i] = u

    return advance  # type: ignore[no-any-return]


def batch_unsupported(values: dict[str, dict[str, Any]]) -> str:
    """Why a run with these node values cannot be batched ("" when it can)."""
    if values["balancer"]["reference_delay_samples"]:
        return "a delayed F^d (balancer.reference_delay_samples)"
    if values["plant_sim"].get("latch_file"):
        return "a latch file (plant_sim.latch_file)"
    rate = values["plant_sim"]["rate_hz"]
    if any(values[n]["rate_hz"] != rate for n in ("balancer", "force_servo")):
        return "nodes at different rates"
    if values["plant_sim"]["command_timeout_s"] * rate < 1.0:
        return "a command timeout shorter than a tick (plant_sim.command_timeout_s)"
    return ""


def _filter_arrays(
    b: np.ndarray, a: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A filter's ``b``, ``a`` and the state its reset scales (``lfilter_zi``)."""
    from hydro_servo.filters import steady_state

    return b, a, steady_state(b, a) if z.size else np.zeros(0)


class PendulumBatch:
    """Runs of the pendulum graph, one per entry of ``values`` (each a setup's node values),
    advanced together. All runs share their array shapes and tick (hose segments, servo
    kind, rate): :func:`run_batch` groups them so."""

    def __init__(self, values: Sequence[dict[str, dict[str, Any]]]) -> None:
        from hydro_pendulum.node import BalancerNode
        from hydro_plant_sim.node import PlantNode
        from hydro_servo.node import ServoNode

        if not values:
            raise ValueError("a batch needs at least one run")
        for v in values:
            why = batch_unsupported(v)
            if why:
                raise ValueError(f"this run cannot be batched: {why}")
        plants = [PlantNode(v["plant_sim"]) for v in values]
        balancers = [BalancerNode(v["balancer"]) for v in values]
        servos = [ServoNode(v["force_servo"]) for v in values]
        self.n = len(values)
        self.period_ns = plants[0].period_ns
        hp = [p.plant for p in plants]
        self._rngs = [p.rng for p in hp]
        sizes = {p.x.size for p in hp}
        kinds = {s.params["servo"] for s in servos}
        ticks = {p.period_ns for p in plants}
        if len(sizes) != 1 or len(kinds) != 1 or len(ticks) != 1:
            raise ValueError(
                f"a batch shares one state size, servo kind and rate: {sizes}, {kinds}, {ticks}"
            )
        self.x = np.stack([p.x for p in hp])
        self.prm = np.stack([p.prm for p in hp])
        self.locked = np.array([p.locked for p in hp])
        self.dt = hp[0].tick_s
        self.substeps = np.array([p.params.substeps for p in hp], dtype=np.int64)
        self.cap_port, self.rod_port = hp[0].cap_port, hp[0].rod_port
        self.sensor_cfg = np.stack([p.sensor_cfg for p in hp])
        bal = [b.balancer for b in balancers]
        self.b_cfg = np.array([b.cfg for b in bal], dtype=float)
        self.b_gain = np.stack([np.asarray(b.gain, dtype=float) for b in bal])
        self.b_state = np.array([b.state for b in bal], dtype=float)
        self.b_nv = np.stack([np.asarray(b.nominal.packed) for b in balancers])
        fs = [s.servo for s in servos]
        self.s_cfg = np.array([f.cfg for f in fs], dtype=float)
        self.s_nv = np.array([f.nv for f in fs], dtype=float)
        ff = [_filter_arrays(f.ff.b, f.ff.a, f.ff.z) for f in fs]
        rm = [_filter_arrays(*f.ref_arrays) for f in fs]
        self.ff_b, self.ff_a, self.ff_zi = (np.stack([t[j] for t in ff]) for j in range(3))
        self.rm_b, self.rm_a, self.rm_zi = (np.stack([t[j] for t in rm]) for j in range(3))
        self.ff_z = np.zeros_like(self.ff_zi)
        self.rm_z = np.zeros_like(self.rm_zi)
        self.s_state = np.array([f.state for f in fs], dtype=float)
        self.enable_ns = np.array([s.enable_ns for s in servos], dtype=np.int64)
        self.limit_m = np.array([p.guard.limit_m for p in plants])
        self.u_held = np.zeros(self.n)
        self.alive = np.ones(self.n, dtype=np.bool_)
        self.saturated = np.zeros(self.n, dtype=np.int64)
        self.ticks = 0

    def run(self, duration_s: float, progress: Callable[[float], None] | None = None) -> np.ndarray:
        """Advance every run ``duration_s`` from the start; the signals, shape
        ``(runs, len(SIGNALS), ticks)`` (a run that left the graph's path: see
        :attr:`alive`, its signals valid up to where it stopped)."""
        n = round(duration_s * 1e9 / self.period_ns)
        if self.ticks:
            raise RuntimeError("a batch runs once, from the start")
        advance = _kernel()
        out = np.zeros((self.n, len(SIGNALS), n))
        noise = np.empty((self.n, _NOISE_BLOCK, 3))
        for k0 in range(0, n, _NOISE_BLOCK):
            for i, rng in enumerate(self._rngs):
                noise[i] = rng.standard_normal((_NOISE_BLOCK, 3))
            advance(
                k0, min(n, k0 + _NOISE_BLOCK), self.x, self.prm, self.locked, self.dt,
                self.substeps, self.cap_port, self.rod_port, self.sensor_cfg, noise,
                self.b_cfg, self.b_gain, self.b_state, self.b_nv,
                self.s_cfg, self.s_nv, self.ff_b, self.ff_a, self.ff_z, self.ff_zi,
                self.rm_b, self.rm_a, self.rm_z, self.rm_zi, self.s_state,
                self.period_ns, self.enable_ns, self.limit_m, self.u_held, self.alive,
                self.saturated, out,
            )  # fmt: skip
            if progress is not None:
                progress(min(n, k0 + _NOISE_BLOCK) / n)
        self.ticks = n
        return out


def series_of(signals: np.ndarray, period_ns: int, custom: dict[str, str]) -> Any:
    """One run's signals as the :class:`~hydro_bringup.analysis.RunSeries` its graph's
    messages would give (stamps ``k * period``, times from the first sample)."""
    from ..analysis import RunSeries

    n = signals.shape[1]
    t = np.arange(n, dtype=np.int64) * period_ns / 1e9
    cap, rod = signals[0], signals[1]
    a_cap = float(custom.get("cap_area_m2", "nan"))
    a_rod = float(custom.get("rod_area_m2", "nan"))
    from hydro_runtime import topics as T

    return RunSeries(
        t, cap, rod, a_cap * cap - a_rod * rod, signals[2], signals[3], signals[4], signals[5],
        t, signals[6], t, signals[7], custom,
        {topic.name: n for topic in T.CONTROL_TOPICS}, [],
    )  # fmt: skip


def run_batch(spec: Any, plans: Sequence[Any], out: str | None = None) -> list[dict[str, Any]]:
    """The sweep's rows for ``plans`` (pendulum runs), batched; a run the batch cannot
    model, or one that leaves the graph's path, is run as a node graph
    (:func:`~hydro_bringup.experiments.sweep.run_one`). Never raises. Picklable."""
    from ..analysis import summarize
    from ..setups import load_setup
    from .runs import _merge, pendulum_overrides, run_metadata
    from .sweep import plan_overrides, result_row, run_one

    rows: dict[str, dict[str, Any]] = {}
    graph: list[Any] = []
    batched: list[tuple[Any, Any]] = []
    for plan in plans:
        try:
            ov = _merge(
                pendulum_overrides(plan.servo, spec.theta0_deg, None), plan_overrides(spec, plan)
            )
            setup = load_setup(None, ov)
        except Exception:
            graph.append(plan)  # the graph run says what is wrong, as without batching
            continue
        if spec.experiment != "pendulum" or spec.record or batch_unsupported(setup.values):
            graph.append(plan)
        else:
            batched.append((plan, setup))
    groups: dict[tuple[Any, ...], list[tuple[Any, Any]]] = {}
    for plan, setup in batched:
        plant = setup.values["plant_sim"]
        key = (plan.servo, plant["hose_segments"], plant["rate_hz"])  # one shape, one tick
        groups.setdefault(key, []).append((plan, setup))
    for members in groups.values():
        t0 = time.perf_counter()
        batch = PendulumBatch([s.values for _, s in members])
        signals = batch.run(spec.duration_s)
        wall = (time.perf_counter() - t0) / len(members)
        for i, (plan, setup) in enumerate(members):
            if not batch.alive[i]:
                graph.append(plan)
                continue
            custom = run_metadata(setup, "pendulum", {"theta0_deg": repr(float(spec.theta0_deg))})
            summary = summarize(
                Path(), spec.duration_s / wall, series_of(signals[i], batch.period_ns, custom),
                with_stats=False,
            )  # fmt: skip
            summary["servo_saturated"] = int(batch.saturated[i])
            summary["safe_cycles"] = 0  # the guard took every command
            rows[plan.run_id] = result_row(plan, summary, wall)
    for plan in graph:
        rows[plan.run_id] = run_one(spec, plan, out)
    return [rows[p.run_id] for p in plans]
