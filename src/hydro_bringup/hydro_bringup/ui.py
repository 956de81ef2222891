"""What the ``hydro`` commands share for people: the console (stderr) and progress bars."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

__all__ = ["console", "progress"]

#: messages for people go to stderr; stdout carries results (tables, --json)
console = Console(stderr=True)


def progress(count: bool = False) -> Progress:
    """A transient progress bar; ``count``: show ``n/N`` as well."""
    columns = [TextColumn("[bold]{task.description}"), BarColumn()]
    columns.append(MofNCompleteColumn() if count else TextColumn("{task.percentage:>3.0f}%"))
    return Progress(*columns, TimeRemainingColumn(), console=console, transient=True)
