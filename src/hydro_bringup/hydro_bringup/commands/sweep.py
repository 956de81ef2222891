"""``hydro sweep SPEC.yaml --out DIR`` and ``hydro sweep-report DIR``
(:mod:`hydro_bringup.experiments.sweep`, ``.sweep_report``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from ..ui import LinesProgress, cell, console

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    from ..experiments.sweep import load_spec, run_sweep

    try:
        spec = load_spec(args.spec)
    except ValueError as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return 2
    columns = (
        TextColumn("[bold]sweep {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]} runs/s, {task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    failed = 0
    estimated = False
    where = args.scheduler or f"{args.workers} local worker(s)"
    if args.batch > 1:
        where += f", in batches of {args.batch} runs"
    with LinesProgress(*columns, console=console) as prog:
        task = prog.add_task(spec.name, total=None, rate="-", failed=0)

        def announce(planned: int, to_run: int) -> None:
            console.print(
                f"sweep {escape(spec.name)}: {planned} runs planned, {planned - to_run} "
                f"already in {escape(str(args.out))}, {to_run} to run on {escape(where)}",
                soft_wrap=True,
            )

        def tick(i: int, n: int, row: dict[str, Any]) -> None:
            nonlocal failed, estimated
            failed += bool(row["error"])
            t = prog.tasks[0]
            rate = f"{i / t.elapsed:.2f}" if t.elapsed else "-"
            prog.update(task, total=n, completed=i, rate=rate, failed=failed)
            wave = min(args.workers * max(1, args.batch), n)  # the first wave: a rate
            if not estimated and i >= wave and t.elapsed and i < n:
                estimated = True
                left_s = (n - i) * t.elapsed / i
                console.print(
                    f"estimated from the first {i} run(s): {left_s / 60:.1f} min more "
                    f"for {n - i} runs",
                    soft_wrap=True,
                )

        try:
            res = run_sweep(
                spec,
                args.out,
                args.workers,
                args.scheduler,
                args.limit,
                tick,
                retry_failed=args.retry_failed,
                announce=announce,
                batch=args.batch,
            )
        except KeyboardInterrupt:
            console.print(
                f"[yellow]interrupted: finished rows are in {args.out}/rows; "
                "the same command resumes[/yellow]"
            )
            return 130
    if args.json:
        print(json.dumps(res))
        return 0
    table = Table(title=f"hydro sweep {spec.name} ({spec.experiment})")
    table.add_column("")
    table.add_column("value", justify="right")
    for key, value in res.items():
        table.add_row(key, cell(value))
    console.print(table)
    console.print(f"rows: {Path(args.out) / 'results.parquet'}")
    return 1 if res["failed"] else 0


def report(args: argparse.Namespace) -> int:
    from ..experiments.sweep_report import sweep_report

    try:
        res = sweep_report(args.dir)
    except (FileNotFoundError, ValueError) as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return 2
    if args.json:
        print(json.dumps(res))
        return 0
    table = Table(title=f"sweep {args.dir}")
    for col in ("servo", "runs", "failed", "balanced", "settle median [s]", "settle p90 [s]"):
        table.add_column(col, justify="right")
    for t in res["servos"]:
        table.add_row(
            t["servo"],
            str(t["runs"]),
            str(t["failed"]),
            f"{t['balanced_fraction']:.1%}",
            cell(t["settle_median_s"], 3),
            cell(t["settle_p90_s"], 3),
        )
    console.print(table)
    console.print(f"report: {res['report']}")
    return 0


def _workers(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError("at least 1 worker")
    return n


def register(sub: Any) -> None:
    """``hydro sweep`` and ``hydro sweep-report`` on the subcommand parser ``sub``."""
    p = sub.add_parser(
        "sweep",
        help="Monte Carlo sweep of lockstep runs over plant uncertainty (Parquet rows)",
    )
    p.add_argument("spec", help="sweep spec (YAML), e.g. config/sweeps/robustness.yaml")
    p.add_argument("--out", required=True, help="sweep directory (a rerun resumes it)")
    p.add_argument("--workers", type=_workers, default=2, help="local worker processes")
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run on this Dask distributed scheduler instead of local processes",
    )
    p.add_argument("--limit", type=int, default=None, help="only the first N runs of the plan")
    p.add_argument(
        "--batch",
        type=_workers,
        default=1,
        metavar="K",
        help="advance K runs of one servo together in compiled code, one task per batch "
        "(pendulum sweeps without bags; a run the batch does not model runs as its node "
        "graph; the rows are the same); 1: every run its own node graph",
    )
    p.add_argument(
        "--retry-failed", action="store_true", help="run the failed rows of DIR again too"
    )
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    p.set_defaults(func=run)
    r = sub.add_parser("sweep-report", help="robustness maps and tables of a sweep directory")
    r.add_argument("dir", help="the sweep's --out directory")
    r.add_argument("--json", action="store_true", help="print the tables as JSON")
    r.set_defaults(func=report)
