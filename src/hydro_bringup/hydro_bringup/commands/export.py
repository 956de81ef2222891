"""``hydro export BAG --to DIR --format csv|parquet|mat``: a bag's topics as tables for
pandas, MATLAB or a spreadsheet (:mod:`hydro_bringup.export`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rich.markup import escape

from ..ui import console

__all__ = ["register"]


def cmd_export(args: argparse.Namespace) -> int:
    """Write the tables; print what went where."""
    from ..export import export_bag, parse_rate_hz
    from .common import find_bag

    bag, why = find_bag(Path(args.bag))
    if bag is None:
        console.print(f"[red]{escape(why)}[/red]")
        return 2
    try:
        rate = parse_rate_hz(args.resample) if args.resample else None
    except ValueError as exc:
        console.print(f"[red]--resample: {escape(str(exc))}[/red]")
        return 2
    out = Path(args.to)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not args.overwrite)):
        console.print(f"[red]--to {escape(str(out))} exists and is not empty: --overwrite "
                      "replaces the files of the same names[/red]")  # fmt: skip
        return 2
    with console.status(f"reading {bag}"):
        paths = export_bag(bag, out, args.format, rate, say=lambda t: console.print(escape(t)))
    for p in paths:
        console.print(f"{p}  ({p.stat().st_size / 1e6:.2f} MB)")
    return 0


def register(sub: Any) -> None:
    """Add ``hydro export`` to the CLI's subparsers."""
    p = sub.add_parser(
        "export",
        help="a bag's topics as CSV, Parquet or MATLAB tables, columns named with units",
        description="One table per topic (DIR/<topic>.csv|.parquet, or one DIR/<run>.mat "
        "with a struct per topic), columns named with their SI unit (cap_pressure_pa, "
        "spool_m, force_ref_n), t_s = the sample's stamp and receive_t_s = when the "
        "recorder got it, both [s] from the bag's start. --resample puts the signals on "
        "one uniform grid (each value held to the next sample). A .mat of an "
        "identification experiment also holds u = v [N/s], y = C_f [N] and Ts [s] for "
        "MATLAB's iddata(y, u, Ts).",
    )
    p.add_argument("bag", help="rosbag2 directory, or a run directory holding bag/")
    p.add_argument("--to", required=True, metavar="DIR", help="folder for the tables")
    p.add_argument("--format", choices=("csv", "parquet", "mat"), default="csv",
                   help="csv (one file per table), parquet (pyarrow) or mat (scipy.io, "
                   "MATLAB 5 format)")  # fmt: skip
    p.add_argument(
        "--resample",
        metavar="RATE",
        default=None,
        help="one table of the signals on a uniform grid at RATE (1kHz, 500Hz)",
    )
    p.add_argument("--overwrite", action="store_true", help="write into a DIR that has files")
    p.set_defaults(func=cmd_export)
