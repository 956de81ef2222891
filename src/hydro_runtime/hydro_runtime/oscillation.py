"""Sustained oscillation: a signal swinging past +-amplitude around its slow mean
:data:`SWINGS` times or more within a window.

One detector, three users: the CAN driver's envelope counts swings online and latches the
safe state; the SIL plant reports them live (:class:`OscillationWatch`); the run analysis
finds the episodes in a bag (reported, and a run that oscillates after it settled is not
balanced)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hydro_model import ParamSpec

__all__ = [
    "OSCILLATION_SPECS",
    "SWINGS",
    "Episode",
    "OscillationWatch",
    "SwingCounter",
    "episodes",
    "set_limits",
    "watches",
]

#: swings within ``oscillation_s`` that make an oscillation sustained
SWINGS = 10

OSCILLATION_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "oscillation_force_n",
        "float",
        "N",
        "a force swinging by more than this either side of its mean ...",
        1.0,
        1e6,
        default=800.0,
    ),
    ParamSpec(
        "oscillation_angle_deg",
        "float",
        "deg",
        "... or the pendulum by more than this ...",
        0.01,
        180.0,
        default=1.5,
    ),
    ParamSpec(
        "oscillation_s",
        "float",
        "s",
        f"... with {SWINGS} swings or more within this window is a "
        "sustained oscillation: the safe state latches (0: off)",
        0.0,
        600.0,
        default=6.0,
    ),
)


class SwingCounter:
    """Counts a signal's swings past +-``amplitude`` around its slow mean (a 2 s
    exponential mean) within a window of ``window_ns``."""

    def __init__(self, amplitude: float, window_ns: int, rate_hz: float) -> None:
        self.amplitude = amplitude
        self.window_ns = window_ns
        self._mean: float | None = None
        self._alpha = 1.0 / max(1.0, 2.0 * rate_hz)
        self._side = 0
        self.swings: deque[int] = deque()
        #: the last sample's distance from the slow mean
        self.deviation = 0.0

    def add(self, t_ns: int, x: float) -> int:
        """Take a sample; the swings within the window so far."""
        if not math.isfinite(x):
            return len(self.swings)
        self._mean = x if self._mean is None else self._mean + self._alpha * (x - self._mean)
        dev = self.deviation = x - self._mean
        side = 1 if dev > self.amplitude else -1 if dev < -self.amplitude else 0
        if side and side != self._side:
            if self._side:
                self.swings.append(t_ns)
            self._side = side
        while self.swings and t_ns - self.swings[0] > self.window_ns:
            self.swings.popleft()
        return len(self.swings)


class OscillationWatch:
    """A signal watched live (the SIL plant's report on the console): says once when its
    swings become a sustained oscillation, with the amplitude, frequency and span so far,
    and once when it has ended."""

    def __init__(
        self, what: str, unit: str, amplitude: float, window_ns: int, rate_hz: float,
        scale: float = 1.0,
    ) -> None:  # fmt: skip
        self.what, self.unit, self.scale = what, unit, scale
        self.counter = SwingCounter(amplitude, window_ns, rate_hz)
        self._peak = 0.0  # the largest distance from the mean since the last swing
        self._peaks: deque[tuple[int, float]] = deque()  # (swing time, peak before it)
        self.active = False

    def add(self, t_ns: int, x: float) -> str:
        """Take a sample; what to report now ("": nothing)."""
        counter = self.counter
        n = counter.add(t_ns, x)
        self._peak = max(self._peak, abs(counter.deviation))
        if counter.swings and counter.swings[-1] == t_ns:
            self._peaks.append((t_ns, self._peak))
            self._peak = 0.0
        while self._peaks and t_ns - self._peaks[0][0] > counter.window_ns:
            self._peaks.popleft()
        if n >= SWINGS and not self.active:
            self.active = True
            span_s = (counter.swings[-1] - counter.swings[0]) / 1e9
            amp = self.scale * max(peak for _, peak in self._peaks)
            return (
                f"sustained oscillation of the {self.what}: +-{amp:.4g} {self.unit} at "
                f"{(n - 1) / 2 / span_s:.2g} Hz, {n} swings in {span_s:.1f} s"
            )
        if n < SWINGS and self.active:
            self.active = False
            return f"the oscillation of the {self.what} has ended"
        return ""


def watches(p: Mapping[str, Any], rate_hz: float) -> tuple[OscillationWatch, OscillationWatch]:
    """The driving force's [N] and the pendulum angle's [rad] watches, limits from the
    ``oscillation_*`` parameters ``p`` (:func:`set_limits`)."""
    pair = (
        OscillationWatch("driving force", "N", 0.0, 0, rate_hz),
        OscillationWatch("pendulum angle", "deg", 0.0, 0, rate_hz, scale=180.0 / math.pi),
    )
    set_limits(pair, p)
    return pair


def set_limits(pair: Sequence[OscillationWatch], p: Mapping[str, Any]) -> None:
    """New amplitudes and window for :func:`watches`' pair (live tuning: swings kept)."""
    force, angle = pair
    force.counter.amplitude = float(p["oscillation_force_n"])
    angle.counter.amplitude = math.radians(p["oscillation_angle_deg"])
    force.counter.window_ns = angle.counter.window_ns = round(p["oscillation_s"] * 1e9)


@dataclass(frozen=True)
class Episode:
    """A sustained oscillation: from its first to its last swing."""

    start_s: float
    end_s: float
    swings: int
    amplitude: float  # the largest distance from the slow mean within it (signal's unit)
    frequency_hz: float

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def episodes(
    t_s: Sequence[float], x: Sequence[float], amplitude: float, window_s: float, rate_hz: float
) -> list[Episode]:
    """The sustained oscillations of ``x`` sampled at ``t_s`` [s] (:class:`SwingCounter`
    run over it): each maximal stretch in which every :data:`SWINGS` consecutive swings lie
    within ``window_s``."""
    counter = SwingCounter(amplitude, round(window_s * 1e9), rate_hz)
    at: list[int] = []  # the sample index of each swing
    devs: list[float] = []
    for i, (t, v) in enumerate(zip(t_s, x, strict=True)):
        t_ns = round(t * 1e9)
        counter.add(t_ns, float(v))
        devs.append(abs(counter.deviation))
        if counter.swings and counter.swings[-1] == t_ns:
            at.append(i)
    times = [float(t_s[i]) for i in at]
    out: list[Episode] = []
    k, n = 0, len(times)
    while k + SWINGS <= n:
        if times[k + SWINGS - 1] - times[k] > window_s:
            k += 1
            continue
        end = k + SWINGS - 1
        while end + 1 < n and times[end + 1] - times[end + 2 - SWINGS] <= window_s:
            end += 1
        swings = end - k + 1
        span = times[end] - times[k]
        out.append(
            Episode(times[k], times[end], swings, max(devs[at[k] : at[end] + 1]),
                    (swings - 1) / 2 / span)
        )  # fmt: skip
        k = end + 1
    return out
