"""The argument parser class of every ``hydro`` (sub)command: plain argparse, light to
import (the e-stop's quick path uses it without the rest of the CLI)."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["DefaultsFormatter", "HydroParser"]


class DefaultsFormatter(argparse.HelpFormatter):
    """Help lines end in "(default: X)" where there is a default worth saying: not for
    required options, flags, empty values or help that already says its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (
            "default" in text
            or action.required
            or d in (None, False, [], "", argparse.SUPPRESS)
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)".lstrip()


class HydroParser(argparse.ArgumentParser):
    """Every (sub)command's ``--help`` shows the defaults (subparsers share the class)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)
