"""What the ``hydro`` commands share for people: the console (stderr) and progress bars."""

from __future__ import annotations

import threading
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeRemainingColumn,
)

__all__ = ["LinesProgress", "cell", "console", "progress"]

#: messages for people go to stderr; stdout carries results (tables, --json)
console = Console(stderr=True)

#: off a terminal (a pipe, a log file, CI): a progress line this often [s]
LINE_PERIOD_S = 10.0


class LinesProgress(Progress):
    """Rich's transient progress bar on a terminal; anywhere else, where the bar would show
    nothing, a plain line per task every ``period_s`` (description, n/N or %, elapsed, ETA),
    and a last one at the end of work that printed any."""

    def __init__(
        self, *columns: str | ProgressColumn, console: Console, period_s: float = LINE_PERIOD_S
    ) -> None:
        self._lines = not console.is_terminal
        super().__init__(*columns, console=console, transient=True, disable=self._lines)
        self._period_s = period_s
        self._done = threading.Event()
        self._ticker: threading.Thread | None = None
        self._said = False

    def start(self) -> None:
        super().start()
        if self._lines and self._ticker is None:
            self._ticker = threading.Thread(target=self._tick, name="progress lines", daemon=True)
            self._ticker.start()

    def stop(self) -> None:
        if self._ticker is not None:
            self._done.set()
            self._ticker.join()
            self._ticker = None
            if self._said:
                self._say()
        super().stop()

    def _tick(self) -> None:
        while not self._done.wait(self._period_s):
            self._say()

    def _say(self) -> None:
        with self._lock:
            lines = [line_of(task) for task in self.tasks if task.visible]
        for line in lines:
            self.console.print(line, markup=True, highlight=False, soft_wrap=True)
        self._said = self._said or bool(lines)


def _clock(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def line_of(task: Task) -> str:
    """One progress line: ``DESCRIPTION n/N (P %), elapsed H:MM:SS, ETA H:MM:SS`` and the
    task's fields (``failed 0``)."""
    parts = [task.description]
    if task.total:
        parts.append(
            f"{task.completed:g}/{task.total:g} ({100.0 * task.completed / task.total:.0f} %)"
        )
    text = " ".join(parts)
    text += "".join(f", {key} {value}" for key, value in task.fields.items())
    text += f", elapsed {_clock(task.elapsed or 0.0)}"
    remaining = task.time_remaining
    if remaining is not None and not task.finished:
        text += f", ETA {_clock(remaining)}"
    return text


def progress(count: bool = False) -> Progress:
    """A transient progress bar (lines off a terminal: :class:`LinesProgress`); ``count``:
    show ``n/N`` as well."""
    columns: list[Any] = [TextColumn("[bold]{task.description}"), BarColumn()]
    columns.append(MofNCompleteColumn() if count else TextColumn("{task.percentage:>3.0f}%"))
    return LinesProgress(*columns, TimeRemainingColumn(), console=console)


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
