"""What the ``hydro`` commands share: the parameter arguments, argument types, the output
directory rule, the summary table and the damaged-bag line."""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from ..setups import parse_set_args
from ..ui import cell, console

__all__ = [
    "_add_setup_args",
    "_fmt",
    "_fresh_out",
    "_overrides",
    "_positive",
    "print_summary",
    "say_damaged",
]

_SUMMARY_ORDER = (
    "experiment",
    "servo",
    "balancer_law",
    "rate_hz",
    "duration_s",
    "realtime_factor",
    "force_ref_n",
    "steady_state_error_n",
    "steady_state_error_rel",
    "rise_time_s",
    "overshoot_rel",
    "balanced",
    "settle_time_s",
    "max_abs_theta_deg_last_1s",
    "oscillations",
    "max_abs_joint_deg",
    "late_ticks",
    "safe_cycles",
)


def _overrides(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    return parse_set_args(items)


def _add_setup_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        type=Path,
        action="append",
        default=None,
        metavar="FILE",
        help="ROS 2 params file; repeat to layer overlays, later files win "
        "(%(default)s: config/rig.yaml)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.KEY=VALUE",
        help="override one parameter, e.g. plant_sim.seed=3 (repeatable)",
    )


def _positive(text: str) -> float:
    """argparse type: a duration or rate > 0."""
    try:
        x = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from exc
    if not x > 0 or x != x or x == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return x


def _fresh_out(out: Path, overwrite: bool) -> None:
    """``--out`` must be new or empty; ``--overwrite`` replaces it (nothing else ever is)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise FileExistsError(
                f"{out} exists and is not empty: choose another --out, or pass --overwrite "
                "to replace it"
            )
        shutil.rmtree(out) if out.is_dir() else out.unlink()


# --- hydro params check ----------------------------------------------------------------


def _fmt(value: Any) -> str:
    return cell(value, 4)


def print_summary(summary: dict[str, Any], title: str) -> None:
    """The summary as a table on stdout."""
    table = Table(title=title)
    table.add_column("key")
    table.add_column("value", justify="right")
    for key in _SUMMARY_ORDER:
        if key in summary:
            table.add_row(key, _fmt(summary[key]))
    Console().print(table)


def say_damaged(damaged: Sequence[Any]) -> None:
    """One line per bag file that did not read to its end."""
    for d in damaged:
        console.print(
            f"[yellow]damaged bag file {escape(d.path)}: {escape(d.reason)}; "
            f"{d.messages_read} of its messages used, the other files read on[/yellow]",
            soft_wrap=True,  # one line: rich would break the path itself at the width
        )
