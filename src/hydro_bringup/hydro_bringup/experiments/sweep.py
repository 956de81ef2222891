"""Monte Carlo sweeps of lockstep runs over a box of plant uncertainty (``hydro sweep``).

A spec (YAML) names the experiment, the servos, the plant parameters to vary and how,
the sample count and a seed; the servos keep the nominal (Table II) values, only the plant
changes. Every sample is run once per servo with the same draw (paired comparisons). Runs
execute in a local process pool or on a Dask distributed cluster; each finished row (run
id, seed, the varied parameters, the summary metrics, the error text of a failed run) goes
into a Parquet part file under ``DIR/rows/`` (written whole, then renamed: a killed sweep
leaves only complete parts), and a rerun skips the run ids already there.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .runs import _merge

__all__ = [
    "METRICS",
    "Draw",
    "RunPlan",
    "SweepSpec",
    "load_rows",
    "load_spec",
    "plan_overrides",
    "plan_runs",
    "result_row",
    "rows_agree",
    "run_one",
    "run_sweep",
    "run_task",
    "tasks_of",
    "uniform_link",
]

#: summary figures kept per run (missing ones are NaN)
METRICS = (
    "balanced",
    "settle_time_s",
    "oscillations",
    "max_abs_theta_deg_last_1s",
    "max_abs_joint_deg",
    "max_abs_piston_m",
    "steady_state_error_rel",
    "overshoot_rel",
    "servo_saturated",
    "safe_cycles",
)
#: per-run wall-clock figures: kept, but not part of a run's result (they vary by machine)
TIMING = ("wall_s", "realtime_factor")
_EXPERIMENTS = ("pendulum", "step")
_KINDS = ("uniform", "loguniform", "normal", "grid")


@dataclass(frozen=True)
class Draw:
    """How one parameter ``node.key`` varies."""

    key: str
    kind: str  # uniform | loguniform | normal | grid
    args: tuple[float, ...]  # (lo, hi) | (lo, hi) | (mean, sd) | the grid values
    nominal: float | None = None  # marked in the report's figures

    @property
    def column(self) -> str:
        return self.key.replace(".", "__")


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep spec."""

    name: str
    experiment: str
    servos: tuple[str, ...]
    draws: tuple[Draw, ...]
    samples: int
    seed: int
    method: str  # lhs | random (grid draws always cross)
    theta0_deg: float = -16.0
    duration_s: float = 10.0
    force_n: float = 500.0
    record: bool = False
    timeout_s: float = 120.0
    fixed: dict[str, dict[str, Any]] = field(default_factory=dict)
    pairs: tuple[tuple[str, str], ...] = ()  # 2-D maps in the report
    uniform_link: bool = False  # link_com_m = l1/2, link_inertia_kgm2 = m1 l1^2/3 follow


@dataclass(frozen=True)
class RunPlan:
    """One run: its id, servo, sample index, seed and the plant values."""

    run_id: str
    servo: str
    sample: int
    seed: int
    values: dict[str, float]


def _fail(path: Path, msg: str) -> None:
    raise ValueError(f"{path}: {msg}")


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a spec; ValueError says what is wrong and where."""
    from hydro_servo.servo import SERVO_KINDS

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the spec: {exc}") from exc
    if not isinstance(doc, dict):
        _fail(path, "a sweep spec is a mapping (experiment, servos, parameters, samples, seed)")
    known = {
        "name",
        "experiment",
        "servos",
        "parameters",
        "samples",
        "seed",
        "method",
        "theta0_deg",
        "duration_s",
        "force_n",
        "record",
        "timeout_s",
        "fixed",
        "maps",
        "uniform_link",
    }
    unknown = set(doc) - known
    if unknown:
        _fail(path, f"unknown keys {sorted(unknown)}; known: {sorted(known)}")
    exp = doc.get("experiment")
    if exp not in _EXPERIMENTS:
        _fail(path, f"experiment must be one of {_EXPERIMENTS}, got {exp!r}")
    servos = tuple(doc.get("servos") or ())
    bad = [s for s in servos if s not in SERVO_KINDS]
    if not servos or bad:
        _fail(path, f"servos: a list of {SERVO_KINDS} (bad: {bad})")
    params = doc.get("parameters") or {}
    if not isinstance(params, dict) or not params:
        _fail(path, "parameters: a mapping node.key -> {uniform|loguniform|normal|grid: ...}")
    draws = []
    for key, how in params.items():
        if "." not in key:
            _fail(path, f"parameter {key!r}: write it as node.key (plant_sim.hose_length_m)")
        if not key.startswith(("plant_sim.", "balancer.", "force_servo.")):
            _fail(path, f"parameter {key!r}: only plant_sim, balancer or force_servo values vary")
        if not isinstance(how, dict) or len(set(how) & set(_KINDS)) != 1:
            _fail(path, f"parameter {key!r}: give exactly one of {_KINDS}")
        kind = next(k for k in _KINDS if k in how)
        args = tuple(float(a) for a in how[kind])
        if kind in ("uniform", "loguniform") and (len(args) != 2 or not args[0] < args[1]):
            _fail(path, f"parameter {key!r}: {kind}: [lo, hi] with lo < hi")
        if kind == "loguniform" and args[0] <= 0:
            _fail(path, f"parameter {key!r}: loguniform needs lo > 0")
        if kind == "normal" and (len(args) != 2 or args[1] <= 0):
            _fail(path, f"parameter {key!r}: normal: [mean, sd] with sd > 0")
        if kind == "grid" and not args:
            _fail(path, f"parameter {key!r}: grid: a list of values")
        nominal = how.get("nominal")
        draws.append(Draw(key, kind, args, None if nominal is None else float(nominal)))
    samples = int(doc.get("samples", 0))
    if samples < 1:
        _fail(path, "samples: a positive count (runs per servo)")
    method = str(doc.get("method", "lhs"))
    if method not in ("lhs", "random"):
        _fail(path, f"method: lhs or random, got {method!r}")
    maps = tuple(tuple(p) for p in doc.get("maps") or ())
    columns = {d.key for d in draws}
    for pair in maps:
        if len(pair) != 2 or not set(pair) <= columns:
            _fail(path, f"maps: pairs of varied parameters, got {list(pair)}")
    spec = SweepSpec(
        name=str(doc.get("name", path.stem)),
        experiment=exp,
        servos=servos,
        draws=tuple(draws),
        samples=samples,
        seed=int(doc.get("seed", 0)),
        method=method,
        theta0_deg=float(doc.get("theta0_deg", -16.0)),
        duration_s=float(doc.get("duration_s", 10.0 if exp == "pendulum" else 1.0)),
        force_n=float(doc.get("force_n", 500.0)),
        record=bool(doc.get("record", False)),
        timeout_s=float(doc.get("timeout_s", 120.0)),
        fixed={str(k): dict(v) for k, v in (doc.get("fixed") or {}).items()},
        pairs=maps,  # type: ignore[arg-type]
        uniform_link=bool(doc.get("uniform_link", False)),
    )
    _check_values(spec, path)
    return spec


def _check_values(spec: SweepSpec, path: Path) -> None:
    """Every draw's extremes validate as parameters (a typo or a range outside a
    parameter's limits fails here, not in run 417)."""
    from ..setups import load_setup

    for d in spec.draws:
        node, key = d.key.split(".", 1)
        probe = list(d.args) if d.kind != "normal" else [d.args[0]]
        for value in probe:
            try:
                load_setup(None, _merge(spec.fixed, {node: {key: value}}))
            except Exception as exc:
                _fail(path, f"parameter {d.key} = {value:g}: {exc}")


def _unit_samples(n: int, dims: int, method: str, rng: np.random.Generator) -> np.ndarray:
    """``(n, dims)`` points in [0, 1): Latin hypercube (scipy.stats.qmc) or plain random."""
    if dims == 0:
        return np.zeros((n, 0))
    if method == "lhs":
        from scipy.stats import qmc

        return qmc.LatinHypercube(d=dims, seed=rng).random(n)
    return rng.random((n, dims))


def _value(d: Draw, x: float) -> float:
    from scipy.stats import norm

    if d.kind == "uniform":
        return d.args[0] + x * (d.args[1] - d.args[0])
    if d.kind == "loguniform":
        return math.exp(math.log(d.args[0]) + x * (math.log(d.args[1]) - math.log(d.args[0])))
    return float(norm.ppf(min(max(x, 1e-12), 1 - 1e-12), d.args[0], d.args[1]))


def plan_runs(spec: SweepSpec) -> list[RunPlan]:
    """Every run of the spec, in order: the samples (grid values crossed with the drawn
    ones), each once per servo. The same spec always gives the same plan."""
    rng = np.random.default_rng(spec.seed)
    grid = [d for d in spec.draws if d.kind == "grid"]
    drawn = [d for d in spec.draws if d.kind != "grid"]
    combos: list[dict[str, float]] = [{}]
    for d in grid:
        combos = [{**c, d.key: v} for c in combos for v in d.args]
    unit = _unit_samples(spec.samples, len(drawn), spec.method, rng)
    plans = []
    for i in range(spec.samples):
        values = dict(combos[i % len(combos)])
        values.update({d.key: _value(d, float(unit[i, j])) for j, d in enumerate(drawn)})
        seed = (spec.seed * 1_000_003 + i) % (2**31 - 1)
        for servo in spec.servos:
            plans.append(RunPlan(f"{servo}-{i:05d}", servo, i, seed, values))
    return plans


@cache
def _configured_plant() -> dict[str, Any]:
    """The plant's values in config/rig.yaml (read once per process, not once per run)."""
    from ..setups import load_setup

    return dict(load_setup(None).values["plant_sim"])


def uniform_link(plant: Mapping[str, Any]) -> dict[str, float]:
    """A uniform link's centre of mass ``l1/2`` and inertia ``m1 l1^2/3`` about the joint,
    from the drawn (or configured) length and mass."""
    base = _configured_plant()
    length = float(plant.get("link_length_m", base["link_length_m"]))
    mass = float(plant.get("link_mass_kg", base["link_mass_kg"]))
    return {"link_com_m": length / 2.0, "link_inertia_kgm2": mass * length**2 / 3.0}


def plan_overrides(spec: SweepSpec, plan: RunPlan) -> dict[str, dict[str, Any]]:
    """The parameter overrides of one planned run: the spec's fixed values, the plant's
    noise seed and the drawn values (a uniform link's centre and inertia following)."""
    ov: dict[str, dict[str, Any]] = _merge(spec.fixed, {"plant_sim": {"seed": plan.seed}})
    for key, value in plan.values.items():
        node, name = key.split(".", 1)
        ov.setdefault(node, {})[name] = value
    if spec.uniform_link:
        ov.setdefault("plant_sim", {}).update(uniform_link(ov["plant_sim"]))
    return ov


def result_row(
    plan: RunPlan, summary: Mapping[str, Any], wall_s: float, error: str = ""
) -> dict[str, Any]:
    """A result row: the run's identity (run id, servo, sample, seed, the drawn values),
    its error text, wall time, real-time factor and :data:`METRICS` (missing ones NaN)."""
    row: dict[str, Any] = {
        "run_id": plan.run_id,
        "servo": plan.servo,
        "sample": plan.sample,
        "seed": plan.seed,
        **{k.replace(".", "__"): v for k, v in plan.values.items()},
        "error": error,
        "wall_s": wall_s,
        "realtime_factor": float(summary.get("realtime_factor", math.nan)),
    }
    for key in METRICS:
        value = summary.get(key)
        row[key] = math.nan if value is None else float(value)
    return row


def run_one(spec: SweepSpec, plan: RunPlan, out: str | None = None) -> dict[str, Any]:
    """One run of the sweep as a result row; never raises (a failure is a row with its
    error text). Picklable, for the process pool and for Dask workers."""
    from .runs import run_pendulum, run_step

    ov = plan_overrides(spec, plan)
    deadline = time.monotonic() + spec.timeout_s

    def watchdog(_: float) -> None:
        if time.monotonic() > deadline:
            raise TimeoutError(f"run exceeded the sweep's timeout_s = {spec.timeout_s:g} s")

    run_dir = Path(out) / "bags" / plan.run_id if (spec.record and out) else None
    t0 = time.perf_counter()
    try:
        run, arg = (
            (run_pendulum, spec.theta0_deg)
            if spec.experiment == "pendulum"
            else (run_step, spec.force_n)
        )
        res = run(  # type: ignore[operator]
            run_dir,
            plan.servo,
            arg,
            spec.duration_s,
            overrides=ov,
            progress=watchdog,
            record=spec.record,
        )
        summary, error = res.summary, ""
    except Exception as exc:
        summary, error = {}, f"{type(exc).__name__}: {exc}"
    return result_row(plan, summary, time.perf_counter() - t0, error)


def load_rows(out: str | Path) -> list[dict[str, Any]]:
    """Every row written so far (all complete part files), in run-id order; a run that was
    retried counts with its latest row (parts are named by their write time)."""
    import pyarrow.parquet as pq

    parts = sorted((Path(out) / "rows").glob("part-*.parquet"))
    rows: dict[str, dict[str, Any]] = {}
    for part in parts:
        for row in pq.read_table(part).to_pylist():
            rows[row["run_id"]] = row
    return [rows[k] for k in sorted(rows)]


def rows_agree(a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Compare two sweeps' rows run id by run id: ``common`` ids, how many have
    ``identical`` metrics (NaN equal to NaN) and error texts, the ``differing`` ids."""

    def key(row: dict[str, Any]) -> tuple[Any, ...]:
        vals = tuple(None if math.isnan(v := float(row[k])) else v for k in METRICS)
        return (*vals, row["error"])

    by_a = {r["run_id"]: key(r) for r in a}
    by_b = {r["run_id"]: key(r) for r in b}
    common = sorted(by_a.keys() & by_b.keys())
    differing = [k for k in common if by_a[k] != by_b[k]]
    return {"common": len(common), "identical": len(common) - len(differing),
            "differing": differing}  # fmt: skip


def _write_part(out: Path, rows: Sequence[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return
    d = out / "rows"
    d.mkdir(parents=True, exist_ok=True)
    name = f"part-{time.time_ns():020d}-{uuid.uuid4().hex[:6]}"
    tmp = d / f".{name}.tmp"
    pq.write_table(pa.Table.from_pylist(list(rows)), tmp)
    os.replace(tmp, d / f"{name}.parquet")  # atomic: a reader sees a whole part or none


def consolidate(out: Path) -> Path:
    """``DIR/results.parquet``: every row in one file (rewritten atomically)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = load_rows(out)
    target = out / "results.parquet"
    tmp = out / ".results.parquet.tmp"
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    os.replace(tmp, target)
    return target


def run_task(spec: SweepSpec, plans: Sequence[RunPlan], out: str | None) -> list[dict[str, Any]]:
    """The rows of one task: one run as its node graph, or a batch
    (:func:`~hydro_bringup.experiments.batch.run_batch`) for several. Picklable."""
    if len(plans) == 1:
        return [run_one(spec, plans[0], out)]
    from .batch import run_batch

    return run_batch(spec, plans, out)


def tasks_of(todo: Sequence[RunPlan], batch: int) -> list[list[RunPlan]]:
    """The runs in tasks: one each (``batch`` <= 1), else up to ``batch`` runs of one
    servo each, in plan order."""
    if batch <= 1:
        return [[p] for p in todo]
    by_servo: dict[str, list[RunPlan]] = {}
    for p in todo:
        by_servo.setdefault(p.servo, []).append(p)
    return [g[i : i + batch] for g in by_servo.values() for i in range(0, len(g), batch)]


def _local(
    spec: SweepSpec, tasks: Sequence[Sequence[RunPlan]], out: Path, workers: int
) -> Iterable[dict[str, Any]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: no inherited threads or numba state from the parent; each worker imports once
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(run_task, spec, t, str(out)) for t in tasks]
        try:
            for fut in as_completed(futures):
                yield from fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _dask(
    spec: SweepSpec, tasks: Sequence[Sequence[RunPlan]], out: Path, scheduler: str
) -> Iterable[dict[str, Any]]:
    from dask.distributed import Client, as_completed

    with Client(scheduler, timeout="30s") as client:
        n = len(tasks)
        futures = client.map(run_task, [spec] * n, list(tasks), [str(out)] * n, pure=False)
        try:
            for fut in as_completed(futures):
                yield from fut.result()
        finally:
            client.cancel(futures)


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    workers: int = 2,
    scheduler: str | None = None,
    limit: int | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    flush_every: int = 20,
    retry_failed: bool = False,
    announce: Callable[[int, int], None] | None = None,
    batch: int = 1,
    plans: Sequence[RunPlan] | None = None,
) -> dict[str, Any]:
    """Run every planned run not yet in ``out`` (the first ``limit`` of the plan only, if
    given; ``retry_failed``: the failed ones again too); rows stream to part files every
    ``flush_every`` rows. ``announce(planned, to_run)`` comes before the first run.
    ``batch`` > 1: runs of one servo go in batches of that many (:mod:`.batch`), one task
    each. ``plans``: these runs instead of the spec's plan (a sensitivity study's points).
    Returns counts."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "spec.yaml").write_text(yaml.safe_dump(_spec_doc(spec), sort_keys=False))
    plans = list(plans) if plans is not None else plan_runs(spec)
    if limit is not None:
        plans = plans[:limit]
    done = {r["run_id"] for r in load_rows(out) if not (retry_failed and r["error"])}
    todo = [p for p in plans if p.run_id not in done]
    if announce is not None:
        announce(len(plans), len(todo))
    tasks = tasks_of(todo, batch)
    source = _dask(spec, tasks, out, scheduler) if scheduler else _local(spec, tasks, out, workers)
    pending: list[dict[str, Any]] = []
    failed = 0
    t0 = time.perf_counter()
    try:
        for i, row in enumerate(source, 1):
            pending.append(row)
            failed += bool(row["error"])
            if len(pending) >= flush_every:
                _write_part(out, pending)
                pending = []
            if progress is not None:
                progress(i, len(todo), row)
    finally:
        _write_part(out, pending)  # Ctrl-C keeps what finished
    wall = time.perf_counter() - t0
    consolidate(out)
    return {
        "planned": len(plans),
        "skipped_done": len(plans) - len(todo),
        "ran": len(todo),
        "failed": failed,
        "wall_s": wall,
        "runs_per_s": len(todo) / wall if wall > 0 else math.nan,
        "workers": workers if not scheduler else scheduler,
        "batch": batch,
    }


def _spec_doc(spec: SweepSpec) -> dict[str, Any]:
    import json

    return dict(json.loads(json.dumps(asdict(spec))))  # tuples as lists: plain YAML
