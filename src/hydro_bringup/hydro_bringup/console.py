"""The ``hydro`` console script: Ctrl-C is an ordinary "interrupted" even while the CLI's
libraries are still importing (the first second of every command)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Import the CLI and run it; exit code 130 on Ctrl-C at any point."""
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return cli_main(argv)
