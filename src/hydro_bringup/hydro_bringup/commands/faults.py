"""``hydro faults``: the fault campaign in lockstep (:mod:`hydro_bringup.experiments.faults`)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rich.table import Table

from ..ui import cell, console, progress
from .common import _fresh_out

__all__ = ["register"]


def _fmt(x: Any) -> str:
    return cell(x, 3, no="NO")


def run(args: argparse.Namespace) -> int:
    from ..experiments.faults import run_campaign
    from ..setups import parse_set_args

    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    if args.graph == "rig" and not (args.realtime and args.emulate):
        console.print(
            "[red]--graph rig runs on the emulated rig in real time: add --realtime --emulate "
            "(the lockstep campaign's CAN faults: --only CAN)[/red]"
        )
        return 2
    if args.realtime and args.graph == "rig":
        return _realtime_rig(args, out)
    if args.realtime:
        return _realtime(args, out)
    with progress(count=True) as prog:
        task = prog.add_task("faults", total=None)

        def tick(i: int, n: int, name: str) -> None:
            prog.update(task, total=n, completed=i, description=name)

        rows = run_campaign(out, args.only, args.params, tick, parse_set_args(args.set))
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=2))
    else:
        table = Table(title="fault campaign (lockstep, proposed servo, pendulum balancing)")
        for col in (
            "fault",
            "detected",
            "to safe \\[ms]",
            "limit \\[ms]",
            "max spool after \\[m]",
            "lost",
            "bag ok",
            "recovered",
            "pass",
        ):
            table.add_column(col, justify="left" if col == "fault" else "right")
        for r in rows:
            table.add_row(
                r.fault,
                _fmt(r.detected),
                _fmt(r.time_to_safe_ms),
                _fmt(r.limit_ms),
                _fmt(r.max_spool_after_fault_m),
                _fmt(r.messages_lost),
                _fmt(r.bag_readable),
                _fmt(r.recovered_after_reset),
                _fmt(r.passed),
            )
        print_table(table)
    failed = [r.fault for r in rows if not r.passed]
    console.print(f"written: {out / 'faults.json'}")
    if failed:
        console.print(f"[red]{len(failed)} of {len(rows)} faults failed: {', '.join(failed)}[/red]")
        return 1
    console.print(f"all {len(rows)} faults handled")
    return 0


def _realtime(args: argparse.Namespace, out: Path) -> int:
    from ..experiments.faults_realtime import BACK_WITHIN_MS, SAFE_WITHIN_MS, run_realtime_faults

    rows = _with_progress(
        "real-time faults",
        lambda tick: run_realtime_faults(out, args.runs, args.freeze_ms or 50.0, args.params, tick),
    )
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=2))
    else:
        table = Table(title="real-time faults (DDS graph, one process per node)")
        for col in (
            "fault",
            "run",
            f"safe after last command \\[ms] (<= {SAFE_WITHIN_MS:g})",
            f"back after resume \\[ms] (<= {BACK_WITHIN_MS:g})",
            "safe in all \\[ms]",
            "pass",
        ):
            table.add_column(col, justify="left" if col == "fault" else "right")
        for r in rows:
            table.add_row(
                r.fault,
                str(r.run + 1),
                _fmt(r.safe_after_last_command_ms),
                _fmt(r.back_after_resume_ms),
                _fmt(r.safe_total_ms),
                _fmt(r.passed),
            )
        print_table(table)
    return _verdict(rows, out / "faults_realtime.json")


def _realtime_rig(args: argparse.Namespace, out: Path) -> int:
    from ..experiments.faults_rig import BACK_WITHIN_MS, run_rig_faults
    from ..setups import parse_set_args

    only = tuple(filter(None, [args.only])) if args.only else ()
    freeze = args.freeze_ms if args.freeze_ms is not None else 200.0
    ov = parse_set_args(args.set)
    rows = _with_progress(
        "real-time faults, emulated rig",
        lambda tick: run_rig_faults(out, args.runs, freeze, args.params, tick, only, ov),
    )
    if args.json:
        print(json.dumps([asdict(r) for r in rows], indent=2))
    else:
        table = Table(title="real-time faults on the emulated rig, seen on the bus")
        for col in (
            "fault",
            "run",
            "to safe \\[ms]",
            "limit \\[ms]",
            "spool at fail-safe \\[ms]",
            f"back after resume \\[ms] (<= {BACK_WITHIN_MS:g})",
            "pass",
            "note",
        ):
            table.add_column(col, justify="left" if col in ("fault", "note") else "right")
        for r in rows:
            table.add_row(
                r.fault,
                str(r.run + 1),
                _fmt(r.to_safe_ms),
                _fmt(r.limit_ms),
                _fmt(r.spool_at_fail_safe_ms),
                _fmt(r.back_after_resume_ms),
                _fmt(r.passed),
                r.note,
            )
        print_table(table)
    return _verdict(rows, out / "faults_rig.json")


def _with_progress(title: str, run: Callable[[Callable[[int, int, str], None]], Any]) -> Any:
    """``run(tick)`` under a progress bar that ``tick(done, total, name)`` moves."""
    with progress(count=True) as prog:
        task = prog.add_task(title, total=None)

        def tick(i: int, n: int, name: str) -> None:
            prog.update(task, total=n, completed=i, description=name)

        return run(tick)


def _verdict(rows: Sequence[Any], written: Path) -> int:
    """Where the rows went, and exit 1 if a run failed."""
    console.print(f"written: {written}")
    failed = [r for r in rows if not r.passed]
    if failed:
        console.print(f"[red]{len(failed)} of {len(rows)} runs failed[/red]")
        return 1
    console.print(f"all {len(rows)} runs within the limits")
    return 0


def print_table(table: Table) -> None:
    """Tables are results: stdout (wide enough to read when redirected to a file)."""
    import sys

    from rich.console import Console

    Console(width=None if sys.stdout.isatty() else 140).print(table)


def register(sub: Any, add_setup_args: Any) -> None:
    """Add ``hydro faults`` to the CLI's subparsers."""
    p = sub.add_parser(
        "faults",
        help="fault campaign: every fault against the full graph in lockstep",
        description="Balances the pendulum, injects each fault for 50 ms at t = 2 s, clears "
        "it, resets the e-stop and checks the valve side: detected, time to the safe spool, "
        "spool held safe, messages lost, bag readable, recovered after the reset. Writes "
        "OUT/faults.json and one bag per fault; exit code 1 if any fault fails.",
    )
    p.add_argument("--out", required=True, help="output directory (one bag per fault)")
    p.add_argument("--only", default=None, help="only faults whose name contains this text")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="instead: the DDS graph in real time, the servo SIGKILLed and frozen (with "
        "--graph rig --emulate: the driver, the container and the servo, judged on the bus)",
    )
    p.add_argument(
        "--graph",
        choices=("sim", "rig"),
        default="sim",
        help="--realtime: the SIL graph, or the CAN rig (needs --emulate)",
    )
    p.add_argument(
        "--emulate", action="store_true", help="--graph rig: on the emulated CANopen rig"
    )
    p.add_argument("--runs", type=int, default=5, help="--realtime: runs of each fault")
    p.add_argument(
        "--freeze-ms",
        type=float,
        default=None,
        help="--realtime: how long a process is frozen [ms] (default 50 for the servo on the "
        "SIL graph, 200 on the rig: longer than the valve's timeouts)",
    )
    add_setup_args(p)
    p.set_defaults(func=run)
