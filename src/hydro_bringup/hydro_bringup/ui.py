"""What the ``hydro`` commands share for people: the console (stderr) and progress bars."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

__all__ = ["cell", "console", "progress"]

#: messages for people go to stderr; stdout carries results (tables, --json)
console = Console(stderr=True)


def progress(count: bool = False) -> Progress:
    """A transient progress bar; ``count``: show ``n/N`` as well."""
    columns = [TextColumn("[bold]{task.description}"), BarColumn()]
    columns.append(MofNCompleteColumn() if count else TextColumn("{task.percentage:>3.0f}%"))
    return Progress(*columns, TimeRemainingColumn(), console=console, transient=True)


def cell(value: object, digits: int = 4, no: str = "no") -> str:
    """One table cell for people: ``-`` for a missing figure, yes/``no`` for a flag, floats
    to ``digits`` significant digits."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else no
    if isinstance(value, float):
        if value.is_integer() and abs(value) < 10**15:  # 1000, not 1e+03
            return str(int(value))
        return f"{value:.{digits}g}"
    return str(value)
