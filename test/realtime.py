"""Real-time tests assert what holds on any machine always, and what depends on the machine's
speed inside :func:`judged_on_time` (:func:`judged_recorded`): where such an assertion misses
and the run did not keep time by its own measured figures (:mod:`hydro_bringup.timing`), the
test skips and its reason gives the miss and those figures. A run that kept time and still
misses fails; one that held passes, off time or not."""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from hydro_bringup.commands.launch import EXIT_BAG_INCOMPLETE
from hydro_bringup.timing import observer_off_time, off_time, timing_figures

__all__ = ["FINISHED_CODES", "judged_on_time", "judged_recorded", "read_stats", "timing_of"]

#: ``hydro launch``'s exit codes of a run that finished: 0, 1 (a verdict against it: the
#: problems say which), 4 (the bag missed samples: a starved recorder, the machine's)
FINISHED_CODES = (0, 1, EXIT_BAG_INCOMPLETE)


def read_stats(folder: Path) -> dict[str, dict[str, Any]]:
    """The nodes' statistics files of a run (``DIR/NAME.json``: ``hydro launch``'s
    ``OUT/stats``, ``stats_dir:=`` of the ROS 2 launch files)."""
    return {f.stem: json.loads(f.read_text()) for f in sorted(Path(folder).glob("*.json"))}


def timing_of(run: Mapping[str, Any]) -> dict[str, Any]:
    """The timing figures of ``run``: a summary or report that holds them (``timing``), or
    the nodes' statistics (``{node: figures}``)."""
    if "timing" in run:
        return dict(run["timing"])
    return timing_figures(run)


def _judged(what: str, reasons: list[str]) -> Iterator[None]:
    """Run the block's assertions; a miss skips with ``reasons`` when there are any (the
    machine's, not the code's), else it fails. A block that holds passes, with a warning
    when it held on a run that ``reasons`` say was off time."""
    try:
        yield
    except AssertionError as miss:
        if not reasons:
            raise
        said = (str(miss).strip().splitlines() or ["?"])[0][:300]  # the message, not pytest's
        # explanation of the expression after it
        pytest.skip(f"{what}: not judged ({said}), {'; '.join(reasons)}")
    if reasons:
        warnings.warn(f"{what}: held although {'; '.join(reasons)}", stacklevel=4)


@contextmanager
def judged_on_time(run: Mapping[str, Any], what: str) -> Iterator[None]:
    """Assertions that hold where ``run`` kept real time: a miss on a run that did not keep
    it skips, naming the miss and the figures; a miss on time fails; ``what``: what the
    block judges."""
    figures = timing_of(run)
    assert "late_fraction" in figures, f"no valve-side timing figures in the run: {figures}"
    reasons = off_time(figures)
    if reasons:
        reasons = [f"the run did not keep real time ({'; '.join(reasons)})"]
    yield from _judged(what, reasons)


@contextmanager
def judged_recorded(
    run: Mapping[str, Any], what: str, observer: str = "recorder"
) -> Iterator[None]:
    """Assertions that hold where the recorder (or the viewer) kept up: a miss skips when it
    was starved of CPU long enough to lose messages, naming the figure; else it fails."""
    yield from _judged(what, observer_off_time(timing_of(run), observer))
