"""Progress for people: a bar on a terminal, lines with an ETA anywhere else."""

from __future__ import annotations

import io
import re
import time

from rich.console import Console

from hydro_bringup.ui import LinesProgress, line_of


def _console(terminal: bool) -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, force_terminal=terminal, width=120), buf


def _work(prog: LinesProgress, steps: int = 6, step_s: float = 0.05) -> None:
    task = prog.add_task("faults", total=steps, failed=0)
    for _ in range(steps):
        time.sleep(step_s)
        prog.advance(task)


def test_off_a_terminal_a_line_comes_every_period_with_count_and_eta():
    console, buf = _console(terminal=False)
    with LinesProgress(console=console, period_s=0.05) as prog:
        task = prog.add_task("faults", total=6, failed=0)
        for _ in range(3):
            time.sleep(0.02)
            prog.advance(task)
        until = time.monotonic() + 10.0  # the ticker's line, however busy the machine
        while time.monotonic() < until and "3/6" not in buf.getvalue():
            time.sleep(0.01)
        prog.advance(task, 3)
    lines = buf.getvalue().splitlines()
    pattern = r"faults \d/6 \(\d+ %\), failed 0, elapsed \d:\d\d:\d\d.*"
    assert lines and all(re.fullmatch(pattern, x) for x in lines), lines
    assert any(x.startswith("faults 3/6 (50 %)") and ", ETA 0:" in x for x in lines), lines
    assert lines[-1].startswith("faults 6/6 (100 %)") and "ETA" not in lines[-1]


def test_on_a_terminal_or_for_quick_work_no_lines():
    console, buf = _console(terminal=True)
    with LinesProgress(console=console, period_s=0.05) as prog:
        _work(prog)
    assert "elapsed" not in buf.getvalue()  # the live bar, which is transient, not lines
    console, buf = _console(terminal=False)
    with LinesProgress(console=console, period_s=10.0) as prog:
        _work(prog, steps=2)
    assert buf.getvalue() == ""  # done before the first period: nothing to say


def test_a_line_without_a_total_gives_no_count():
    console, _ = _console(terminal=False)
    with LinesProgress(console=console) as prog:
        task = prog.add_task("sweep robustness", total=None)
        assert line_of(prog.tasks[task]).startswith("sweep robustness, elapsed 0:00:00")
