"""``hydro tune SPEC --servo NAME --out DIR`` (:mod:`hydro_bringup.experiments.tune`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.markup import escape
from rich.table import Table

from ..ui import cell, console

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    from ..experiments.sweep import load_spec
    from ..experiments.tune import TUNED, run_tune

    try:
        spec = load_spec(args.spec)
    except ValueError as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return 2
    if args.servo not in TUNED:
        console.print(f"[red]--servo {escape(args.servo)}: one of {', '.join(TUNED)}[/red]")
        return 2
    console.print(
        f"tune {escape(args.servo)} on {escape(spec.name)}: {', '.join(TUNED[args.servo])}, "
        f"at most {args.budget} candidates of {args.train} plants, then the held-out plants",
        soft_wrap=True,
    )

    def step(i: int, gains: dict[str, float], score: tuple[float, float], taken: bool) -> None:
        text = ", ".join(f"{k} {v:.4g}" for k, v in gains.items())
        mark = "taken" if taken else "     "
        console.print(f"  {i:3d} {mark} {score[0]:6.1%} balanced  {text}", soft_wrap=True)

    try:
        res = run_tune(spec, args.servo, args.out, args.train, args.budget, args.workers, step)
    except ValueError as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return 2
    except KeyboardInterrupt:
        console.print("[yellow]interrupted: nothing written[/yellow]")
        return 130
    if args.json:
        print(json.dumps({k: v for k, v in res.items() if k != "history"}))
        return 0
    table = Table(title=f"hydro tune {spec.name} --servo {args.servo}")
    for col in ("", "configured", "tuned"):
        table.add_column(col, justify="left" if not col else "right")
    for k in res["gains"]:
        table.add_row(k, f"{res['configured'][k]:.4g}", f"{res['tuned'][k]:.4g}")
    table.add_row(
        f"balanced, {res['train_plants']} training plants",
        f"{res['train_balanced_configured']:.1%}",
        f"{res['train_balanced_tuned']:.1%}",
    )
    table.add_row(
        f"balanced, {res['held_out_plants']} held-out plants",
        f"{res['held_out_balanced_configured']:.1%}",
        f"{res['held_out_balanced_tuned']:.1%}",
    )
    table.add_row(
        "500 N step: error after 1 s",
        f"{res['step_error_rel_configured']:.3%}",
        f"{res['step_error_rel_tuned']:.3%}",
    )
    table.add_row(
        "500 N step: rise time 10-90 %",
        cell(res["step_rise_time_s_configured"], 3),
        cell(res["step_rise_time_s_tuned"], 3),
    )
    console.print(table)
    overlay = Path(args.out) / "overlay.yaml"
    console.print(
        f"{res['evaluations']} candidates, {res['runs']} runs in {res['wall_s']:.0f} s; "
        f"overlay {overlay}: --params {overlay} (layered on config/rig.yaml)",
        soft_wrap=True,
    )
    return 0


def register(sub: Any) -> None:
    """``hydro tune`` on the subcommand parser ``sub``."""
    p = sub.add_parser(
        "tune",
        help="search a servo's gains for the largest balanced fraction over a spec's box",
        description="Pattern search in log space from the configured gains (Kp and Tr; Td "
        "for conventional; Ki too for proposed_i) over the first --train plants of the "
        "spec's plan, each candidate run as a batch; then the configured and the tuned "
        "gains on the held-out plants. Writes DIR/tune.json (every candidate), "
        "DIR/overlay.yaml (for --params) and DIR/tune.png.",
    )
    p.add_argument("spec", help="sweep spec (YAML): its plant box and plan")
    p.add_argument("--servo", required=True, help="proposed, conventional or proposed_i")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--train", type=int, default=100, help="training plants (the rest: held out)")
    p.add_argument("--budget", type=int, default=24, help="at most this many candidates")
    p.add_argument("--workers", type=int, default=2, help="local worker processes")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)
