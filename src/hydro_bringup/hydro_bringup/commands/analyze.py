"""``hydro analyze BAG``: a run's summary and figures recomputed from its bag."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.markup import escape

from ..ui import console
from .common import (
    _fresh_out,
    find_bag,
    print_summary,
    say_damaged,
)

__all__ = ["register"]


def cmd_analyze(args: argparse.Namespace) -> int:
    from ..analysis import load_series, summarize
    from ..plots import run_figures

    bag, why = find_bag(Path(args.bag))
    if bag is None:
        console.print(f"[red]{escape(why)}[/red]", soft_wrap=True)
        return 2
    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    series = load_series(bag)
    summary = summarize(bag, series=series)
    say_damaged(series.damaged)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figures = run_figures(series, out, summary)
    if args.json:
        print(json.dumps(summary))
    else:
        print_summary(summary, f"analysis of {bag}")
        console.print(f"summary: {out / 'summary.json'}", soft_wrap=True)
        for fig in figures:
            console.print(f"figure:  {fig}", soft_wrap=True)
    return 0


def register(sub: Any) -> None:
    """``hydro analyze`` on the subcommand parser ``sub``."""
    p = sub.add_parser("analyze", help="recompute a run's summary and figures from its bag")
    p.add_argument("bag", help="rosbag2 directory written by hydro, or the run directory of it")
    p.add_argument(
        "--out", required=True, help="new (or empty) directory for summary.json and figures"
    )
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_analyze)
