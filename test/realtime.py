"""Real-time tests assert what holds on any machine always, and what depends on the machine's
speed only where the run kept time by its own measured figures (:mod:`hydro_bringup.timing`):
otherwise the test skips and its reason gives those figures. A run that kept time and
still misses fails."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pytest

from hydro_bringup.timing import observer_off_time, off_time, timing_figures

__all__ = ["require_on_time", "require_recorded", "timing_of"]


def timing_of(run: Mapping[str, Any]) -> dict[str, Any]:
    """The timing figures of ``run``: a summary or report that holds them (``timing``), or
    the nodes' statistics (``{node: figures}``)."""
    if "timing" in run:
        return dict(run["timing"])
    return timing_figures(run)


def require_on_time(run: Mapping[str, Any], what: str) -> None:
    """Skip, naming the figures, unless ``run`` kept real time; ``what``: what is then not
    judged."""
    reasons = off_time(timing_of(run))
    if reasons:
        pytest.skip(f"{what}: not judged, the run did not keep real time ({'; '.join(reasons)})")


def require_recorded(run: Mapping[str, Any], what: str, observer: str = "recorder") -> None:
    """Skip, naming the figure, when the recorder (or the viewer) was starved of CPU long
    enough to lose messages; else it must have every message published."""
    reasons = observer_off_time(timing_of(run), observer)
    if reasons:
        pytest.skip(f"{what}: not judged, {'; '.join(reasons)}")
