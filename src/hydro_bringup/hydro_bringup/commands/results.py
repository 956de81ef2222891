"""``hydro results`` (paper against SIL) and ``hydro delay-margin``
(:mod:`hydro_bringup.experiments.results`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from ..ui import console, progress
from .common import (
    _add_setup_args,
    _fmt,
    _fresh_out,
    _overrides,
    _positive,
)

__all__ = ["register"]


def cmd_results(args: argparse.Namespace) -> int:
    from ..experiments.results import run_results

    _fresh_out(Path(args.out), args.overwrite)
    with console.status("running") as status:
        rep = run_results(Path(args.out), progress=lambda text: status.update(text))
    from rich.markdown import Markdown

    Console().print(Markdown(rep.markdown))  # rendered: tables, not raw markdown
    console.print(f"written: {Path(args.out) / 'results.md'} and the runs under {args.out}")
    return 0


def cmd_delay_margin(args: argparse.Namespace) -> int:
    from ..experiments.results import delay_margin, delay_markdown

    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    delays = tuple(range(args.max_delay + 1))
    total = len(delays) * len(args.servo)
    with progress(count=True) as prog:
        task = prog.add_task("delay margin", total=total)

        runs = {"n": 0}

        def tick(text: str) -> None:
            prog.update(task, description=text, completed=runs["n"])
            runs["n"] += 1

        rows = delay_margin(
            out,
            delays,
            tuple(args.servo),
            _overrides(args.set),
            args.duration,
            args.params,
            progress=tick,
        )
        prog.update(task, completed=total)
    md = delay_markdown(rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / "delay_margin.md").write_text(md)
    (out / "delay_margin.json").write_text(json.dumps(rows, indent=2) + "\n")
    table = Table(title="delay margin: F^d reaching the servo late (lockstep pendulum runs)")
    for col in ("servo", "F^d late [samples]", "balanced", "settle [s]", "spool std [um]"):
        table.add_column(col.replace("[", "\\["), justify="right")
    for r in rows:
        std = r["spool_command_std_m_second_half"]
        table.add_row(
            r["servo"],
            str(r["delay_samples"]),
            "yes" if r["balanced"] else "NO",
            _fmt(r["settle_time_s"]),
            _fmt(None if std is None else std * 1e6),
        )
    Console().print(table)
    console.print(f"written: {out / 'delay_margin.md'}")
    return 0


def register(sub: Any) -> None:
    """``hydro results`` and ``hydro delay-margin`` on the subcommand parser ``sub``."""
    p = sub.add_parser("results", help="paper vs SIL: both servos, both experiments, sweep")
    p.add_argument("--out", default="runs/results", help="output directory (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=cmd_results)

    p = sub.add_parser(
        "delay-margin",
        help="pendulum runs with F^d reaching the servo 0..N samples late (lockstep)",
    )
    p.add_argument("--out", default="runs/delay_margin", help="output directory (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--max-delay", type=int, default=5, help="largest delay [samples]")
    p.add_argument(
        "--servo",
        nargs="+",
        default=["proposed", "conventional"],
        choices=["proposed", "conventional"],
        help="servos to run",
    )
    p.add_argument("--duration", type=_positive, default=10.0, help="run length [s]")
    _add_setup_args(p)
    p.set_defaults(func=cmd_delay_margin)
