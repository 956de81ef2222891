"""The ``hydro`` command: experiments, identification, analysis and launch without ROS."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from rich.markup import escape

from hydro_runtime.version import HYDRO_VERSION

from .cli_parser import HydroParser
from .commands import (
    analyze,
    calibrate,
    can,
    estop,
    experiment,
    export,
    faults,
    identify,
    keystore,
    launch,
    operator,
    params,
    replay,
    results,
    sim,
    sweep,
    tune,
    tune_live,
    view,
)
from .commands.common import _add_setup_args
from .ui import console

__all__ = ["main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hydro`` (all subcommands)."""
    parser = HydroParser(
        prog="hydro", description="hydro rig: SIL experiments, identification, analysis."
    )
    parser.add_argument(
        "--version", action="version", version=f"hydro {HYDRO_VERSION}", help="print the version"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    params.register(sub)
    identify.register(sub)
    sim.register(sub)

    launch.register(sub)
    estop.register(sub)
    keystore.register(sub)
    operator.register(sub)
    calibrate.register(sub)
    experiment.register(sub, _add_setup_args)
    faults.register(sub, _add_setup_args)
    sweep.register(sub)
    tune.register(sub)
    tune_live.register(sub)
    view.register(sub, _add_setup_args)
    replay.register(sub)
    results.register(sub)
    analyze.register(sub)
    can.register(sub)
    export.register(sub)

    return parser


def _is_param_error(exc: Exception) -> bool:
    """A parameter error (checked here: the model is imported only by commands that use it)."""
    model = sys.modules.get("hydro_model")
    return model is not None and isinstance(exc, model.ParamError)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hydro`` console script."""
    args = build_parser().parse_args(argv)
    try:
        if getattr(args, "params", None) and getattr(args, "params_base", "none") == "rig":
            from .setups import on_base

            args.params = on_base(args.params)
        return int(args.func(args))
    except FileExistsError as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return 2
    except Exception as exc:
        if not _is_param_error(exc):
            raise
        console.print(f"[red]parameter error:[/red] {escape(str(exc))}")
        return 2
    except KeyboardInterrupt:
        console.print("[yellow]interrupted[/yellow]")
        return 130


if __name__ == "__main__":
    sys.exit(main())
