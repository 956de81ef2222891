"""``hydro params check``: validate the layered parameter files."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..ui import console
from .common import (
    _add_setup_args,
    _overrides,
)

__all__ = ["register"]


def cmd_params_check(args: argparse.Namespace) -> int:
    from ..setups import load_setup, on_base

    files = args.params
    if args.file:  # as --params: on config/rig.yaml unless --params-base none
        files = on_base([args.file]) if args.params_base == "rig" else [args.file]
    setup = load_setup(files, _overrides(args.set))
    names = ", ".join(str(p) for p in setup.paths)
    extra = f" with {len(args.set)} --set override(s)" if args.set else ""
    console.print(  # paths stay whole: copied, grepped
        f"[green]ok[/green] {names}{extra}: {len(setup.values)} nodes valid", soft_wrap=True
    )
    return 0


def register(sub: Any) -> None:
    """``hydro params check`` on the subcommand parser ``sub``."""
    p = sub.add_parser("params", help="parameter files")
    psub = p.add_subparsers(dest="params_command", required=True)
    pc = psub.add_parser("check", help="validate a params file (every node section)")
    pc.add_argument("file", nargs="?", type=Path, default=None)
    _add_setup_args(pc)
    pc.set_defaults(func=cmd_params_check)
