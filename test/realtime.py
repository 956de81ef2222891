"""Real-time tests assert what holds on any machine always, and what depends on the machine's
speed only where the run kept time by its own measured figures (:mod:`hydro_bringup.timing`):
otherwise the test skips and its reason gives those figures. A run that kept time and
still misses fails."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from hydro_bringup.commands.launch import EXIT_BAG_INCOMPLETE
from hydro_bringup.timing import observer_off_time, off_time, timing_figures

__all__ = ["FINISHED_CODES", "read_stats", "require_on_time", "require_recorded", "timing_of"]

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


def require_on_time(run: Mapping[str, Any], what: str) -> None:
    """Skip, naming the figures, unless ``run`` kept real time; ``what``: what is then not
    judged."""
    figures = timing_of(run)
    assert "late_fraction" in figures, f"no valve-side timing figures in the run: {figures}"
    reasons = off_time(figures)
    if reasons:
        pytest.skip(f"{what}: not judged, the run did not keep real time ({'; '.join(reasons)})")


def require_recorded(run: Mapping[str, Any], what: str, observer: str = "recorder") -> None:
    """Skip, naming the figure, when the recorder (or the viewer) was starved of CPU long
    enough to lose messages; else it must have every message published."""
    reasons = observer_off_time(timing_of(run), observer)
    if reasons:
        pytest.skip(f"{what}: not judged, {'; '.join(reasons)}")
