"""The ``hydro`` console script: Ctrl-C is an ordinary "interrupted" even while the CLI's
libraries are still importing (the first second of every command); the operator's
commands (``hydro estop``, ``hydro arm``, ``hydro operator``) start without importing the
rest of the CLI (the models, numba, scipy): an e-stop must not wait seconds for imports on
a busy rig PC."""

from __future__ import annotations

import sys
from collections.abc import Sequence

__all__ = ["QUICK_COMMANDS", "main"]

#: commands parsed and run by their own module alone
QUICK_COMMANDS = ("estop", "arm", "operator")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI (the quick path for :data:`QUICK_COMMANDS`); 130 on Ctrl-C at any point,
    2 where a command would join a DDS Security graph on hydro's own transport."""
    from hydro_runtime.dds.config import SecurityUnavailable

    args = list(sys.argv[1:] if argv is None else argv)
    try:
        return _run(args)
    except SecurityUnavailable as exc:
        sys.stderr.write(f"hydro {args[0] if args else ''}: {exc}\n")
        return 2


def _run(args: list[str]) -> int:
    try:
        if args and args[0] in QUICK_COMMANDS:
            return _quick(args)
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return cli_main(args)


def _quick(args: list[str]) -> int:
    from .cli_parser import HydroParser
    from .commands import estop, operator

    parser = HydroParser(prog="hydro")
    sub = parser.add_subparsers(dest="command", required=True)
    estop.register(sub)
    operator.register(sub)
    ns = parser.parse_args(args)
    return int(ns.func(ns))
