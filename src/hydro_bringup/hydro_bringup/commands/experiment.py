"""``hydro experiment``: excite the graph, record a bag
(:mod:`hydro_bringup.experiments.excite`)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.markup import escape
from rich.table import Table

from ..ui import console, progress
from .common import _fmt, _fresh_out, _overrides, _positive

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    from ..experiments.excite import run_experiment, run_experiment_dds

    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    ov = _overrides(args.set)
    if args.excitation_s is not None:
        ov.setdefault("experiment", {})["excitation_s"] = args.excitation_s
    if args.graph in ("dds", "rig"):
        valve = "plant" if args.graph == "dds" else ("rig-emulated" if args.emulate else "rig")
        res = run_experiment_dds(
            out,
            args.name,
            not args.free,
            ov,
            args.params,
            say=lambda t: console.print(escape(t)),
            valve=valve,
            container=args.container,
        )
        return _said(args, res)
    with progress() as prog:
        task = prog.add_task(f"experiment {args.name}", total=1.0)
        try:
            res = run_experiment(
                out,
                args.name,
                locked=not args.free,
                overrides=ov,
                params=args.params,
                progress=lambda x: prog.update(task, completed=x),
                can=args.emulate,
            )
        except KeyboardInterrupt:
            console.print(f"[yellow]interrupted: the bag in {out / 'bag'} is readable[/yellow]")
            return 130
    return _said(args, res)


def _said(args: argparse.Namespace, res: Any) -> int:
    """The experiment's table, paths and exit code (1: aborted)."""
    out = res.out
    r = res.report
    if args.json:
        print(json.dumps(r))
    table = Table(title=f"hydro experiment {args.name} ({r['graph']})")
    table.add_column("")
    table.add_column("value", justify="right")
    for key in ("mode", "excitation", "lock_piston", "amplitude", "excitation_s", "samples"):
        table.add_row(key, _fmt(r[key]))
    table.add_row("aborted", r["aborted"] or "no")
    console.print(table)
    console.print(f"bag: {res.bag}\nreport: {out / 'experiment.json'}", soft_wrap=True)
    if r["aborted"]:
        at = r["abort_time_s"]
        when = f" at {at:.3f} s" if at is not None else ""
        console.print(f"[red]aborted{when}: {escape(r['aborted'])}[/red]")
        return 130 if r["aborted"] == "interrupted" else 1
    return 0


def register(
    sub: Any, add_setup_args: Callable[[argparse.ArgumentParser], None]
) -> argparse.ArgumentParser:
    """``hydro experiment`` on the subcommand parser ``sub``."""
    from ..experiments.experiment_kinds import EXPERIMENTS

    p = sub.add_parser(
        "experiment",
        help="identification experiment on the node graph (bag + experiment.json)",
    )
    p.add_argument(
        "name",
        choices=sorted(EXPERIMENTS),
        help="what is excited (balance: the pendulum catch, piston free: tells b from Cc)",
    )
    p.add_argument(
        "--graph",
        choices=("lockstep", "dds", "rig"),
        default="lockstep",
        help="which graph runs it",
    )
    p.add_argument("--emulate", action="store_true", help="the CAN path (emulated rig)")
    p.add_argument("--free", action="store_true", help="piston free (default: locked)")
    p.add_argument(
        "--no-container",
        dest="container",
        action="store_false",
        help="--graph dds|rig: every node its own process (default: the valve side, the "
        "experiment node and the controllers in one process, as hydro launch)",
    )
    p.add_argument("--out", required=True, help="output directory (bag, experiment.json)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument(
        "--excitation-s",
        type=_positive,
        default=None,
        help="length of the excitation [s] (default: the params file)",
    )
    p.add_argument("--json", action="store_true", help="print experiment.json as JSON too")
    add_setup_args(p)
    p.set_defaults(func=run)
    return p
