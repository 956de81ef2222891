"""``hydro tune SPEC --servo NAME``: the servo's gains that balance the most of a spec's box.

The spec's plan for the servo is split: its first ``train`` samples are the training set,
the rest the held-out set. A pattern search in log space (:func:`search`) starts from the
configured gains (the paper's) and moves one gain at a time by a factor, halving the
factor's exponent when no move improves; a candidate's score is its balanced fraction over
the training set, then the lower median settle time. Every candidate runs as a batch
(:mod:`.batch`) on a pool of processes kept for the whole search. The best gains are then
run, with the configured ones, on the held-out set, and written as a parameter overlay
(``--params DIR/overlay.yaml``, layered on config/rig.yaml). ``tr_s`` is the force loop's
time constant for the servo and for the balancer's model of it alike.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .sweep import RunPlan, SweepSpec, plan_runs, run_task

__all__ = ["TUNED", "Score", "evaluate_rows", "run_tune", "search"]

#: the gains searched per servo (``force_servo`` parameters; ``tr_s`` for both nodes)
TUNED: dict[str, tuple[str, ...]] = {
    "proposed": ("kp_1_s", "tr_s"),
    "conventional": ("kp_1_s", "td_s"),
    "proposed_i": ("kp_1_s", "tr_s", "ki_1_s2"),
}
Score = tuple[float, float]  # (balanced fraction, -median settle time [s])


def evaluate_rows(rows: Sequence[Mapping[str, Any]]) -> Score:
    """A candidate's score from its runs' rows."""
    bal = [r["balanced"] == 1.0 and not r["error"] for r in rows]
    settle = [float(r["settle_time_s"]) for r, b in zip(rows, bal, strict=True) if b]
    return float(np.mean(bal)), -float(np.median(settle)) if settle else -math.inf


def search(
    evaluate: Callable[[dict[str, float]], Score],
    start: Mapping[str, float],
    limits: Mapping[str, tuple[float, float]],
    budget: int,
    factor: float = 2.0,
    on_step: Callable[[int, dict[str, float], Score, bool], None] | None = None,
) -> tuple[dict[str, float], Score, list[dict[str, Any]]]:
    """Pattern search in log space: the best values, their score and every evaluation
    (values, score, taken). At most ``budget`` evaluations; stops once the factor is below
    1.1. ``limits``: each value's (lo, hi)."""
    best = dict(start)
    best_score = evaluate(best)
    history = [{"values": dict(best), "score": best_score, "taken": True}]
    if on_step is not None:
        on_step(1, best, best_score, True)
    seen = {tuple(sorted(best.items()))}
    while len(history) < budget and factor >= 1.1:
        moved = False
        for key in start:
            for f in (factor, 1.0 / factor):
                if len(history) >= budget:
                    break
                lo, hi = limits[key]
                cand = {**best, key: min(hi, max(lo, best[key] * f))}
                sig = tuple(sorted(cand.items()))
                if sig in seen:
                    continue
                seen.add(sig)
                score = evaluate(cand)
                taken = score > best_score
                history.append({"values": cand, "score": score, "taken": taken})
                if on_step is not None:
                    on_step(len(history), cand, score, taken)
                if taken:
                    best, best_score, moved = cand, score, True
                    break  # the next key from the new point
        if not moved:
            factor = math.sqrt(factor)
    return best, best_score, history


class _Runner:
    """Runs a candidate's plans as batches on a process pool kept for the whole search."""

    def __init__(self, spec: SweepSpec, workers: int) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.spec = spec
        self.workers = workers
        self.pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
        self.runs = 0

    def rows(self, gains: Mapping[str, float], plans: Sequence[RunPlan]) -> list[dict[str, Any]]:
        spec = dataclasses.replace(self.spec, fixed=_gain_overrides(gains, self.spec.fixed))
        size = math.ceil(len(plans) / self.workers)
        chunks = [list(plans[i : i + size]) for i in range(0, len(plans), size)]
        futures = [self.pool.submit(run_task, spec, c, None) for c in chunks]
        self.runs += len(plans)
        return [row for f in futures for row in f.result()]

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


def _gain_overrides(gains: Mapping[str, float], fixed: Mapping[str, Any]) -> dict[str, Any]:
    """The parameter overrides that run ``gains`` (``tr_s``: servo and balancer)."""
    ov: dict[str, Any] = {k: dict(v) for k, v in fixed.items()}
    for key, value in gains.items():
        ov.setdefault("force_servo", {})[key] = value
        if key == "tr_s":
            ov.setdefault("balancer", {})[key] = value
    return ov


def step_figures(servo: str, gains: Mapping[str, float], spec: SweepSpec) -> dict[str, Any]:
    """The paper's force step with ``gains`` (500 N, piston locked, 1 s, the configured
    plant): the static error (last 0.2 s), rise time and overshoot, what tuning for the
    pendulum costs the force servo."""
    from .runs import run_step

    ov = _gain_overrides(gains, {k: v for k, v in spec.fixed.items() if k != "plant_sim"})
    s = run_step(None, servo, 500.0, 1.0, overrides=ov, record=False).summary
    return {
        "error_rel": s["steady_state_error_rel"],
        "rise_time_s": s["rise_time_s"],
        "overshoot_rel": s["overshoot_rel"],
    }


def _limits(keys: Sequence[str]) -> dict[str, tuple[float, float]]:
    from hydro_servo.node import SERVO_SPECS

    by_name = {s.name: s for s in SERVO_SPECS}
    return {k: (float(by_name[k].lo), float(by_name[k].hi)) for k in keys}  # type: ignore[arg-type]


def _overlay(servo: str, gains: Mapping[str, float], spec: SweepSpec) -> str:
    import yaml

    doc: dict[str, Any] = {"force_servo": {"ros__parameters": {"servo": servo, **gains}}}
    if "tr_s" in gains:
        doc["balancer"] = {"ros__parameters": {"tr_s": gains["tr_s"]}}
    head = (
        f"# hydro tune {spec.name} --servo {servo}: the gains with the largest balanced\n"
        "# fraction over the spec's training plants, layered on config/rig.yaml:\n"
        f"#   hydro sim pendulum --servo {servo} --params THIS_FILE\n"
    )
    return head + yaml.safe_dump(doc, sort_keys=False)


def run_tune(
    spec: SweepSpec,
    servo: str,
    out: str | Path,
    train: int = 100,
    budget: int = 24,
    workers: int = 2,
    on_step: Callable[[int, dict[str, float], Score, bool], None] | None = None,
) -> dict[str, Any]:
    """Search ``servo``'s gains over the first ``train`` samples of ``spec``, check the
    result on the rest and on the force step (:func:`step_figures`); write ``tune.json``,
    ``overlay.yaml`` and ``tune.png``."""
    from ..setups import load_setup

    if servo not in TUNED:
        raise ValueError(f"servo {servo!r}; tunable: {', '.join(TUNED)}")
    if spec.experiment != "pendulum":
        raise ValueError(f"{spec.name}: tuning balances the pendulum (experiment: pendulum)")
    plans = plan_runs(dataclasses.replace(spec, servos=(servo,)))
    if not 0 < train < len(plans):
        raise ValueError(f"--train {train}: between 1 and {len(plans) - 1} of {len(plans)} plants")
    training, held_out = plans[:train], plans[train:]
    keys = TUNED[servo]
    configured = load_setup(None, spec.fixed).values["force_servo"]
    start = {k: float(configured[k]) for k in keys}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runner = _Runner(spec, workers)
    try:
        best, score, history = search(
            lambda g: evaluate_rows(runner.rows(g, training)), start, _limits(keys), budget,
            on_step=on_step,
        )  # fmt: skip
        nominal_held = evaluate_rows(runner.rows(start, held_out))
        tuned_held = evaluate_rows(runner.rows(best, held_out))
    finally:
        runner.close()
    steps = {
        name: step_figures(servo, g, spec) for name, g in (("configured", start), ("tuned", best))
    }
    result: dict[str, Any] = {
        "spec": spec.name,
        "servo": servo,
        "gains": list(keys),
        "configured": start,
        "tuned": best,
        "train_plants": len(training),
        "held_out_plants": len(held_out),
        "train_balanced_configured": history[0]["score"][0],
        "train_balanced_tuned": score[0],
        "held_out_balanced_configured": nominal_held[0],
        "held_out_balanced_tuned": tuned_held[0],
        "held_out_settle_median_configured_s": -nominal_held[1],
        "held_out_settle_median_tuned_s": -tuned_held[1],
        **{f"step_{k}_{name}": v for name, fig in steps.items() for k, v in fig.items()},
        "evaluations": len(history),
        "runs": runner.runs,
        "wall_s": time.perf_counter() - t0,
        "history": history,
    }
    (out / "tune.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "overlay.yaml").write_text(_overlay(servo, best, spec))
    _figure(result, out / "tune.png")
    return result


def _figure(result: Mapping[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist = result["history"]
    k = np.arange(1, len(hist) + 1)
    frac = np.array([h["score"][0] for h in hist])
    taken = np.array([h["taken"] for h in hist])
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(k, 100 * frac, ".", color="0.6", label="candidate")
    ax.plot(k[taken], 100 * frac[taken], "o-", label="taken")
    ax.axhline(100 * result["held_out_balanced_configured"], ls=":", color="k",
               label="held out, configured")  # fmt: skip
    ax.axhline(100 * result["held_out_balanced_tuned"], ls="--", color="C3",
               label="held out, tuned")  # fmt: skip
    ax.set_xlabel("evaluation")
    ax.set_ylabel("balanced [%]")
    ax.set_title(f"hydro tune {result['spec']} --servo {result['servo']}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
