"""``hydro calibrate sensors|null``: measure the sensors' offsets or the valve's null and
write them into a parameter overlay for the CAN driver
(:mod:`hydro_bringup.experiments.calibrate`)."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.markup import escape
from rich.table import Table

from ..ui import console
from .common import _add_setup_args, _overrides

__all__ = ["register"]

#: how each value is shown: (unit, scale from SI)
_SHOWN: dict[str, tuple[str, Callable[[float], float]]] = {
    "_pa": ("kPa", lambda x: x / 1e3),
    "_m": ("um", lambda x: x * 1e6),
    "_rad": ("deg", math.degrees),
}


def _shown(key: str, value: float) -> str:
    for suffix, (unit, scale) in _SHOWN.items():
        if key.endswith(suffix):
            return f"{scale(value):.3f} {unit}"
    return f"{value:.6g}"


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Run one step; on success merge its values into ``--out``."""
    from ..experiments.calibrate import CONDITIONS, run_calibration, write_overlay

    if not args.json:
        where = "the emulated rig" if args.emulate else "the rig's bus"
        console.print(f"calibrate {args.step} on {where}: needs {CONDITIONS[args.step]}")
    with console.status(f"calibrating ({args.step})...", spinner="dots"):
        out = run_calibration(args.step, args.params, _overrides(args.set), args.emulate)
    error = out["calibration_error"]
    if not error:
        out["overlay"] = str(write_overlay(args.out, args.step, out["calibration_result"]))
    if args.json:
        print(json.dumps(out))
        return 1 if error else 0
    table = Table(title=f"hydro calibrate {args.step}")
    table.add_column("parameter (can_driver)")
    table.add_column("measured", justify="right")
    for key, value in out["calibration_result"].items():
        table.add_row(key, _shown(key, value))
    for key, value in out["calibration_report"].items():
        table.add_row(f"[dim]{key}[/dim]", f"[dim]{_shown(key, value)}[/dim]")
    console.print(table)
    if error:
        console.print(f"[red]calibration failed, nothing written:[/red] {escape(error)}")
        return 1
    console.print(
        f"written to {out['overlay']}; run with --params config/rig.yaml --params {out['overlay']}",
        soft_wrap=True,
    )
    return 0


def register(sub: Any) -> None:
    """Add ``hydro calibrate`` to the CLI's subparsers."""
    p = sub.add_parser(
        "calibrate",
        help="measure the pressure sensors' and encoders' offsets (pump off) or the valve's "
        "null (pump on), into a params overlay for the CAN driver",
        description="sensors: pump off and vented, joint pinned, pendulum upright in its jig; "
        "the valve stays disarmed while the readings are averaged. null: pump on, joint still "
        "pinned; the valve is armed and its setpoint swept slowly while the load pressure "
        "p+ - p- crosses zero. Each value is checked against its plausible range "
        "(config/rig.yaml, section calibrate); a failed step writes nothing.",
    )
    p.add_argument("step", choices=("sensors", "null"), help="what to measure")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/calibration.yaml"),
        help="the overlay to write or update",
    )
    p.add_argument(
        "--emulate",
        action="store_true",
        help="against the emulated rig (in one process); its offsets: --set rig_emulator.KEY=V",
    )
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    _add_setup_args(p)
    p.set_defaults(func=cmd_calibrate)
