"""``hydro results``: paper versus SIL for both servos and both experiments, plus the sweep.

Every figure in the README's "Results" section comes from one run of this module.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..ui import cell
from .runs import run_pendulum, run_step

__all__ = [
    "PAPER",
    "ResultsReport",
    "comparison_markdown",
    "delay_margin",
    "delay_markdown",
    "k_theta_markdown",
    "k_theta_sweep",
    "run_results",
]

# what the paper reports (experiment, Sec. IV-B)
PAPER: dict[str, dict[str, Any]] = {
    "step/proposed": {"steady_state_error_n": 28.0, "steady_state_error_rel": 0.056},
    "step/conventional": {"steady_state_error_n": 230.0, "steady_state_error_rel": 0.46},
    "pendulum/proposed": {"balanced": True, "settle_time_s": 1.5, "oscillations": "3 (swings)"},
    "pendulum/conventional": {"balanced": False},
    "pendulum-unfiltered/proposed": {},
    "pendulum-unfiltered/conventional": {},
}

#: the balancer without its rate and output filters (velocity 20 Hz, F^d unfiltered)
UNFILTERED = {"balancer": {"velocity_cutoff_hz": 20.0, "output_cutoff_hz": 0.0}}


@dataclass(frozen=True)
class ResultsReport:
    """Summaries of every run and the markdown written from them."""

    summaries: dict[str, dict[str, Any]]
    sweep: list[dict[str, Any]]
    markdown: str


def k_theta_sweep(
    out: Path,
    gains: list[float],
    laws: tuple[str, ...] = ("paper", "paper_pd"),
    duration_s: float = 10.0,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Pendulum runs over ``K_theta`` for the paper's law and its damped extension."""
    rows = []
    for law in laws:
        for k in gains:
            if progress:
                progress(f"sweep {law} K_theta = {k:g} N/deg")
            d = out / f"{law}_k{k:g}"
            r = run_pendulum(
                d,
                "proposed",
                duration_s=duration_s,
                law=law,
                overrides={"balancer": {"k_theta_n_deg": k}},
            )
            s = r.summary
            rows.append(
                {
                    "law": law,
                    "k_theta_n_deg": k,
                    "balanced": s["balanced"],
                    "settle_time_s": s["settle_time_s"],
                    "max_abs_theta_deg_last_1s": s["max_abs_theta_deg_last_1s"],
                    "max_abs_joint_deg": s["max_abs_joint_deg"],
                    "gave_up": s.get("balancer_gave_up"),
                }
            )
            shutil.rmtree(d / "bag")  # keep summaries and figures, not 20 bags
    return rows


def delay_margin(
    out: Path,
    delays: tuple[int, ...] = (0, 1, 2, 3, 4, 5),
    servos: tuple[str, ...] = ("proposed", "conventional"),
    overrides: dict[str, dict[str, Any]] | None = None,
    duration_s: float = 10.0,
    params: Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Pendulum runs with ``F^d`` reaching the servo ``d`` samples later than in lockstep.

    Over DDS the servo pairs sample ``k`` with the newest reference, the one from ``k - 1``
    or older when the balancer is late: this says how many samples of such lateness the loop
    takes before it stops balancing.
    """
    rows = []
    for servo in servos:
        for d in delays:
            if progress:
                progress(f"delay margin: {servo}, F^d {d} samples late")
            ov = {k: dict(v) for k, v in (overrides or {}).items()}
            ov.setdefault("balancer", {})["reference_delay_samples"] = d
            # the servo must accept a reference d samples old
            ov.setdefault("force_servo", {})["input_timeout_s"] = max(0.005, (d + 2) * 1e-3)
            run_dir = out / f"{servo}_d{d}"
            s = run_pendulum(
                run_dir, servo, duration_s=duration_s, overrides=ov, params=params
            ).summary
            rows.append(
                {
                    "servo": servo,
                    "delay_samples": d,
                    "balanced": s["balanced"],
                    "settle_time_s": s["settle_time_s"],
                    "max_abs_theta_deg_last_1s": s["max_abs_theta_deg_last_1s"],
                    "spool_command_std_m_second_half": s["spool_command_std_m_second_half"],
                }
            )
            shutil.rmtree(run_dir / "bag")
    return rows


def delay_markdown(rows: list[dict[str, Any]]) -> str:
    """The delay-margin table."""
    lines = [
        "| servo | F^d late [samples] | balanced | settle [s] | max abs theta last 1 s [deg] "
        "| spool command std, 2nd half [um] |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        std = r["spool_command_std_m_second_half"]
        lines.append(
            f"| {r['servo']} | {r['delay_samples']} | {_cell(r['balanced'])} | "
            f"{_cell(r['settle_time_s'])} | {_cell(r['max_abs_theta_deg_last_1s'])} | "
            f"{_cell(None if std is None else std * 1e6)} |"
        )
    return "\n".join(lines) + "\n"


def _cell(v: Any) -> str:
    return cell(v, 3)


def comparison_markdown(summaries: dict[str, dict[str, Any]]) -> str:
    """The paper against the SIL: each experiment's figures beside the paper's (the
    real-time factor, a figure of the machine, is the benchmarks')."""
    lines = ["| experiment | servo | figure | paper | SIL |", "|---|---|---|---|---|"]
    keys = {
        "step": ("steady_state_error_n", "steady_state_error_rel", "rise_time_s", "overshoot_rel"),
        "pendulum": (
            "balanced",
            "settle_time_s",
            "oscillations",
            "max_abs_theta_deg_last_1s",
            "max_abs_joint_deg",
            "spool_command_std_m_second_half",
        ),
    }
    for name, s in summaries.items():
        exp, servo = name.split("/")
        for k in keys[exp.split("-")[0]]:
            lines.append(
                f"| {exp} | {servo} | `{k}` | {_cell(PAPER[name].get(k))} | {_cell(s.get(k))} |"
            )
    return "\n".join(lines) + "\n"


def k_theta_markdown(sweep: list[dict[str, Any]]) -> str:
    """The paper's balancer law over K_theta."""
    lines = [
        "| law | K_theta [N/deg] | balanced | settle [s] | max abs theta last 1 s "
        "[deg] | max abs joint [deg] | gave up |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in sweep:
        lines.append(
            f"| {row['law']} | {row['k_theta_n_deg']:g} | {_cell(row['balanced'])} | "
            f"{_cell(row['settle_time_s'])} | "
            f"{_cell(row['max_abs_theta_deg_last_1s'])} | "
            f"{_cell(row['max_abs_joint_deg'])} | {_cell(row['gave_up'])} |"
        )
    return "\n".join(lines) + "\n"


def run_results(
    out: Path,
    sweep_gains: list[float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> ResultsReport:
    """Run everything into ``out`` (the caller's to make fresh) and write ``results.md``."""
    out = Path(out)
    summaries: dict[str, dict[str, Any]] = {}
    for servo in ("proposed", "conventional"):
        if progress:
            progress(f"step, {servo}")
        summaries[f"step/{servo}"] = run_step(out / f"step_{servo}", servo).summary
    for servo in ("proposed", "conventional"):
        if progress:
            progress(f"pendulum, {servo}")
        summaries[f"pendulum/{servo}"] = run_pendulum(
            out / f"pendulum_{servo}", servo, duration_s=20.0
        ).summary
    for servo in ("proposed", "conventional"):
        if progress:
            progress(f"pendulum, {servo}, unfiltered balancer")
        summaries[f"pendulum-unfiltered/{servo}"] = run_pendulum(
            out / f"pendulum_unfiltered_{servo}", servo, duration_s=20.0, overrides=UNFILTERED
        ).summary
    gains = sweep_gains if sweep_gains is not None else list(np.geomspace(0.5, 64, 8))
    sweep = k_theta_sweep(out / "sweep", [float(round(g, 3)) for g in gains], progress=progress)
    delays = delay_margin(out / "delay", progress=progress)
    md = "\n".join(
        (comparison_markdown(summaries), k_theta_markdown(sweep), delay_markdown(delays))
    )
    (out / "results.md").write_text(md)
    (out / "results.json").write_text(
        json.dumps({"runs": summaries, "sweep": sweep, "delay_margin": delays}, indent=2) + "\n"
    )
    return ResultsReport(summaries, sweep, md)
