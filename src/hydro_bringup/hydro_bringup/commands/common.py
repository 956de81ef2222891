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

from ..ui import cell, console

__all__ = [
    "RUN_MARKER",
    "_add_setup_args",
    "_fmt",
    "_fresh_out",
    "_overrides",
    "_positive",
    "find_bag",
    "is_run_dir",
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
    from ..setups import parse_set_args

    return parse_set_args(items)


def _add_setup_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        type=Path,
        action="append",
        default=None,
        metavar="FILE",
        help="ROS 2 params file layered on config/rig.yaml (or $HYDRO_PARAMS); repeat to "
        "layer more, later files win",
    )
    p.add_argument(
        "--params-base",
        choices=("rig", "none"),
        default="rig",
        help="what --params files layer on: rig = config/rig.yaml (default), none = "
        "the --params files alone",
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


#: the file a command leaves in each output directory it creates: ``--overwrite`` replaces
#: only a directory that has it (or a run directory written before it existed)
RUN_MARKER = ".hydro-run"
_RUN_OUTPUTS = ("summary.json", "experiment.json", "faults.json", "bag/metadata.yaml")


def find_bag(path: Path) -> tuple[Path | None, str]:
    """The bag ``path`` names: a rosbag2 directory, or a run directory holding ``bag/``
    (what ``--out`` of a run wrote); else None and why, for the user."""
    if not path.exists():
        return None, f"{path}: no such file or directory"
    if (path / "metadata.yaml").is_file():
        return path, ""
    if (path / "bag" / "metadata.yaml").is_file():
        return path / "bag", ""
    if path.is_dir():
        return None, (
            f"{path} is neither a rosbag2 directory (no metadata.yaml) nor a run directory "
            "holding bag/"
        )
    return None, f"{path} is a file, not a rosbag2 directory"


def is_run_dir(out: Path) -> bool:
    """``out`` is a directory a ``hydro`` command wrote."""
    return out.is_dir() and any((out / name).is_file() for name in (RUN_MARKER, *_RUN_OUTPUTS))


def _fresh_out(out: Path, overwrite: bool) -> None:
    """``--out`` must be new or empty; ``--overwrite`` replaces it only when a ``hydro``
    command wrote it (:func:`is_run_dir`): nothing else is ever removed. Creates ``out``
    with its :data:`RUN_MARKER`."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} is a file, not a directory: choose another --out")
    if out.is_dir() and any(out.iterdir()):
        if not is_run_dir(out):
            raise FileExistsError(
                f"--out {out} holds files that no hydro command wrote (no {RUN_MARKER}): "
                "choose another --out; --overwrite replaces only a run directory"
            )
        if not overwrite:
            raise FileExistsError(
                f"{out} holds an earlier run: choose another --out, or pass --overwrite to "
                "replace it"
            )
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / RUN_MARKER).write_text("written by hydro; --overwrite may replace this directory\n")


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
    if summary.get("oscillation"):
        from ..analysis import oscillation_line

        table.add_row("oscillation", oscillation_line(summary["oscillation"]))
    if summary.get("parameter_changes"):
        from ..analysis import retune_line

        for change in summary["parameter_changes"]:
            table.add_row("retuned", retune_line(change))
    Console().print(table)


def say_damaged(damaged: Sequence[Any]) -> None:
    """One line per bag file that did not read to its end."""
    for d in damaged:
        console.print(
            f"[yellow]damaged bag file {escape(d.path)}: {escape(d.reason)}; "
            f"{d.messages_read} of its messages used, the other files read on[/yellow]",
            soft_wrap=True,  # one line: rich would break the path itself at the width
        )
