"""``hydro sweep SPEC.yaml --out DIR``, ``hydro sensitivity SPEC --out DIR`` and
``hydro sweep-report DIR`` (:mod:`hydro_bringup.experiments.sweep`, ``.sensitivity``,
``.sweep_report``)."""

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


class SweepProgress:
    """Progress of a sweep's runs on the console: a bar with runs/s and failures, the plan
    announced before the first run, an estimate of the time left after the first wave."""

    def __init__(self, name: str, args: argparse.Namespace) -> None:
        columns = (
            TextColumn("[bold]sweep {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]} runs/s, {task.fields[failed]} failed"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
        )
        self.name = name
        self.args = args
        self.failed = 0
        self._estimated = False
        self.where = args.scheduler or f"{args.workers} local worker(s)"
        if args.batch > 1:
            self.where += f", in batches of {args.batch} runs"
        self.prog = LinesProgress(*columns, console=console)
        self._task = self.prog.add_task(name, total=None, rate="-", failed=0)

    def announce(self, planned: int, to_run: int) -> None:
        """Before the first run: what is planned, done and to run where."""
        console.print(
            f"sweep {escape(self.name)}: {planned} runs planned, {planned - to_run} "
            f"already in {escape(str(self.args.out))}, {to_run} to run on {escape(self.where)}",
            soft_wrap=True,
        )

    def tick(self, i: int, n: int, row: dict[str, Any]) -> None:
        """Run ``i`` of ``n`` finished with ``row``."""
        self.failed += bool(row["error"])
        t = self.prog.tasks[0]
        rate = f"{i / t.elapsed:.2f}" if t.elapsed else "-"
        self.prog.update(self._task, total=n, completed=i, rate=rate, failed=self.failed)
        wave = min(self.args.workers * max(1, self.args.batch), n)  # the first wave: a rate
        if not self._estimated and i >= wave and t.elapsed and i < n:
            self._estimated = True
            left_s = (n - i) * t.elapsed / i
            console.print(
                f"estimated from the first {i} run(s): {left_s / 60:.1f} min more for {n - i} runs",
                soft_wrap=True,
            )


def _interrupted(out: str) -> int:
    console.print(
        f"[yellow]interrupted: finished rows are in {out}/rows; the same command resumes[/yellow]"
    )
    return 130


def _spec(path: str) -> Any:
    from ..experiments.sweep import load_spec

    try:
        return load_spec(path)
    except ValueError as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return None


def run(args: argparse.Namespace) -> int:
    from ..experiments.sweep import run_sweep

    spec = _spec(args.spec)
    if spec is None:
        return 2
    progress = SweepProgress(spec.name, args)
    with progress.prog:
        try:
            res = run_sweep(
                spec,
                args.out,
                args.workers,
                args.scheduler,
                args.limit,
                progress.tick,
                retry_failed=args.retry_failed,
                announce=progress.announce,
                batch=args.batch,
            )
        except KeyboardInterrupt:
            return _interrupted(args.out)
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


def sensitivity(args: argparse.Namespace) -> int:
    from ..experiments.sensitivity import OUTCOMES, run_sensitivity

    spec = _spec(args.spec)
    if spec is None:
        return 2
    servos = args.servo or list(spec.servos)
    progress = SweepProgress(spec.name, args)
    with progress.prog:
        try:
            res = run_sensitivity(
                spec,
                args.out,
                servos,
                n=args.n,
                workers=args.workers,
                scheduler=args.scheduler,
                batch=args.batch,
                progress=progress.tick,
                announce=progress.announce,
            )
        except KeyboardInterrupt:
            return _interrupted(args.out)
        except ValueError as exc:
            console.print(f"[red]{escape(str(exc))}[/red]")
            return 2
    if args.json:
        print(json.dumps(res))
        return 0
    for servo in servos:
        for name in OUTCOMES:
            idx = res["servos"][servo][name]
            table = Table(title=f"{servo}: Sobol' indices of {name} (95 % interval)")
            if "constant" in idx:
                console.print(f"{servo}: {name} is {idx['constant']:g} over the whole box")
                continue
            for col in ("parameter", "total ST", "first order S1"):
                table.add_column(col, justify="left" if col == "parameter" else "right")
            for p in sorted(idx, key=lambda k: -idx[k]["ST"]):
                v = idx[p]
                table.add_row(
                    p,
                    f"{v['ST']:.3f} +- {v['ST_conf']:.3f}",
                    f"{v['S1']:.3f} +- {v['S1_conf']:.3f}",
                )
            console.print(table)
    console.print(f"report: {Path(args.out) / 'sensitivity.md'}; figures sensitivity_*.png")
    return 1 if any(res["failed"].values()) else 0


def _workers(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError("at least 1 worker")
    return n


def _batch_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--batch",
        type=_workers,
        default=1,
        metavar="K",
        help="advance K runs of one servo together in compiled code, one task per batch "
        "(pendulum sweeps without bags; a run the batch does not model runs as its node "
        "graph; the rows are the same); 1: every run its own node graph",
    )


def register(sub: Any) -> None:
    """``hydro sweep``, ``hydro sensitivity`` and ``hydro sweep-report`` on ``sub``."""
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
        "--retry-failed", action="store_true", help="run the failed rows of DIR again too"
    )
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    p.set_defaults(func=run)
    _batch_arg(p)
    z = sub.add_parser(
        "sensitivity",
        help="Sobol' indices of the balance over a sweep spec's box (SALib, Saltelli points)",
        description="Runs N (D + 2) lockstep runs per servo at Saltelli's points of the spec's "
        "D varied parameters (the same plant noise for every run), then prints and writes "
        "(DIR/sensitivity.json, .md, one bar chart per servo) the first-order and total "
        "Sobol' indices of 'balanced' (1/0) and the settle time (the run's duration where "
        "it never settled), with 95 % bootstrap intervals. The rows go under DIR/rows: a "
        "rerun resumes.",
    )
    z.add_argument("spec", help="sweep spec (YAML) whose parameters span the box")
    z.add_argument("--out", required=True, help="study directory (a rerun resumes it)")
    z.add_argument(
        "--servo",
        action="append",
        default=None,
        help="a servo of the spec (repeat; default: every servo of the spec)",
    )
    z.add_argument("--n", type=int, default=1024, help="Sobol' base sample N, a power of 2")
    z.add_argument("--workers", type=_workers, default=2, help="local worker processes")
    z.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run on this Dask distributed scheduler instead of local processes",
    )
    z.add_argument(
        "--batch",
        type=_workers,
        default=50,
        metavar="K",
        help="runs per batch (as hydro sweep --batch)",
    )
    z.add_argument("--json", action="store_true", help="print the indices as JSON")
    z.set_defaults(func=sensitivity)
    r = sub.add_parser("sweep-report", help="robustness maps and tables of a sweep directory")
    r.add_argument("dir", help="the sweep's --out directory")
    r.add_argument("--json", action="store_true", help="print the tables as JSON")
    r.set_defaults(func=report)
