"""Global sensitivity of a sweep spec's outcome to each varied parameter (``hydro
sensitivity``): Sobol' first-order and total indices with confidence intervals (SALib).

The spec's box is sampled with Saltelli's extension of the Sobol' sequence
(``N (D + 2)`` points for ``D`` parameters, no second-order terms), mapped through each
draw's distribution as :func:`~hydro_bringup.experiments.sweep.plan_runs` maps its
Latin hypercube; every run uses the same plant noise seed, so the outcome is a function of
the drawn values alone. The runs go through :func:`~.sweep.run_sweep` (local processes or
Dask, batched or not, resumable by run id). Outcomes:

* ``balanced``: 1 for a balanced run, 0 otherwise (a failed run counts as 0, and is
  counted);
* ``settle_time_s``: the settle time, the run's duration where the pendulum never settled.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .sweep import RunPlan, SweepSpec, _value, load_rows, run_sweep

__all__ = ["OUTCOMES", "analyze", "run_sensitivity", "sobol_plans"]

OUTCOMES = ("balanced", "settle_time_s")


def _problem(spec: SweepSpec) -> dict[str, Any]:
    drawn = [d for d in spec.draws if d.kind != "grid"]
    if len(drawn) != len(spec.draws):
        raise ValueError(f"{spec.name}: Sobol indices need drawn parameters, not grid ones")
    if not drawn:
        raise ValueError(f"{spec.name}: no parameter varies")
    names = [d.key for d in drawn]
    return {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names)}


def sobol_plans(spec: SweepSpec, servo: str, n: int) -> tuple[dict[str, Any], list[RunPlan]]:
    """SALib's problem (on the unit cube) and one run per Saltelli point for ``servo``
    (``n``: the base sample, a power of 2)."""
    from SALib.sample import sobol as saltelli

    if n < 2 or n & (n - 1):
        raise ValueError(f"--n {n}: the base sample of Sobol' points is a power of 2")
    problem = _problem(spec)
    unit = saltelli.sample(problem, n, calc_second_order=False, seed=spec.seed)
    seed = (spec.seed * 1_000_003) % (2**31 - 1)  # one noise stream for every point
    draws = spec.draws
    plans = [
        RunPlan(
            f"{servo}-sobol-{i:06d}",
            servo,
            i,
            seed,
            {d.key: _value(d, float(x[j])) for j, d in enumerate(draws)},
        )
        for i, x in enumerate(unit)
    ]
    return problem, plans


def outcome(rows: Sequence[dict[str, Any]], name: str, duration_s: float) -> np.ndarray:
    """One outcome per row, in row order (see the module docstring)."""
    if name == "balanced":
        return np.array([1.0 if r["balanced"] == 1.0 and not r["error"] else 0.0 for r in rows])
    settle = np.array([float(r["settle_time_s"]) for r in rows])
    return np.where(np.isfinite(settle), settle, duration_s)


def analyze(
    problem: dict[str, Any], rows: Sequence[dict[str, Any]], duration_s: float, seed: int
) -> dict[str, Any]:
    """Sobol' indices of every outcome: per parameter S1, ST and their 95 % intervals'
    half widths (bootstrap)."""
    from SALib.analyze import sobol

    out: dict[str, Any] = {}
    for name in OUTCOMES:
        y = outcome(rows, name, duration_s)
        if float(np.var(y)) == 0.0:
            out[name] = {"constant": float(y[0])}  # no variance to apportion
            continue
        si = sobol.analyze(
            problem, y, calc_second_order=False, conf_level=0.95, seed=seed, print_to_console=False
        )
        out[name] = {
            p: {k: float(si[k][j]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
            for j, p in enumerate(problem["names"])
        }
    return out


def _figure(result: dict[str, Any], servo: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = result["parameters"]
    fig, axes = plt.subplots(
        1, len(OUTCOMES), figsize=(5.5 * len(OUTCOMES), 0.5 * len(names) + 1.8)
    )
    y = np.arange(len(names))
    for ax, name in zip(np.atleast_1d(axes), OUTCOMES, strict=True):
        idx = result["servos"][servo][name]
        ax.set_title(f"{servo}: {name}")
        if "constant" in idx:
            ax.text(0.5, 0.5, f"constant: {idx['constant']:g}", ha="center", transform=ax.transAxes)
        else:
            for off, key, label in ((-0.2, "ST", "total ST"), (0.2, "S1", "first order S1")):
                values = [idx[p][key] for p in names]
                errors = [idx[p][key + "_conf"] for p in names]
                ax.barh(y + off, values, 0.4, xerr=errors, label=label, capsize=2)
            ax.legend(loc="lower right", fontsize=8)
        ax.set_yticks(y, [p.split(".", 1)[1] for p in names], fontsize=8)
        ax.set_xlabel("Sobol' index (95 % interval)")
        ax.invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(result: dict[str, Any]) -> str:
    """The indices as a table per servo and outcome (ranked by ST)."""
    lines = [
        f"# Sobol' indices: {result['spec']}, N = {result['n']} "
        f"({result['runs_per_servo']} runs per servo)",
        "",
    ]
    for servo, outcomes in result["servos"].items():
        for name in OUTCOMES:
            idx = outcomes[name]
            lines.append(f"## {servo}: {name}")
            lines.append("")
            if "constant" in idx:
                lines += [f"constant over the box ({idx['constant']:g}): no index", ""]
                continue
            lines += ["| parameter | ST | S1 |", "|---|---|---|"]
            for p in sorted(idx, key=lambda k: -idx[k]["ST"]):
                v = idx[p]
                lines.append(
                    f"| {p} | {v['ST']:.3f} +- {v['ST_conf']:.3f} | "
                    f"{v['S1']:.3f} +- {v['S1_conf']:.3f} |"
                )
            lines.append("")
    return "\n".join(lines)


def run_sensitivity(
    spec: SweepSpec,
    out: str | Path,
    servos: Sequence[str],
    n: int = 1024,
    workers: int = 2,
    scheduler: str | None = None,
    batch: int = 50,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    announce: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run every Saltelli point for each servo (rows under ``out/rows``, resumable) and
    write ``sensitivity.json``, ``sensitivity.md`` and one bar chart per servo."""
    if spec.experiment != "pendulum":
        raise ValueError(f"{spec.name}: sensitivity of the pendulum experiment only")
    out = Path(out)
    plans: list[RunPlan] = []
    problem: dict[str, Any] = {}
    for servo in servos:
        problem, ps = sobol_plans(spec, servo, n)
        plans += ps
    counts = run_sweep(
        spec, out, workers, scheduler, progress=progress, announce=announce, batch=batch,
        plans=plans,
    )  # fmt: skip
    by_id = {r["run_id"]: r for r in load_rows(out)}
    result: dict[str, Any] = {
        "spec": spec.name,
        "n": n,
        "parameters": problem["names"],
        "runs_per_servo": len(plans) // len(servos),
        "wall_s": counts["wall_s"],
        "ran": counts["ran"],
        "batch": batch,
        "servos": {},
        "failed": {},
        "balanced_fraction": {},
    }
    for servo in servos:
        rows = [by_id[p.run_id] for p in plans if p.servo == servo]
        result["failed"][servo] = sum(bool(r["error"]) for r in rows)
        result["balanced_fraction"][servo] = float(np.mean(outcome(rows, "balanced", 0.0)))
        result["servos"][servo] = analyze(problem, rows, spec.duration_s, spec.seed)
    result["most_sensitive"] = {
        servo: {
            name: max(idx, key=lambda k: idx[k]["ST"]) if "constant" not in idx else None
            for name, idx in outcomes.items()
        }
        for servo, outcomes in result["servos"].items()
    }
    (out / "sensitivity.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "sensitivity.md").write_text(markdown(result) + "\n")
    for servo in servos:
        _figure(result, servo, out / f"sensitivity_{servo}.png")
    return result
