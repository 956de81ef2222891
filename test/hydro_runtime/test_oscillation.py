"""The sustained-oscillation detector the CAN driver's envelope and the run analysis share."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_runtime.oscillation import SWINGS, OscillationWatch, SwingCounter, episodes

RATE = 1000.0


def _signal(seconds: float, parts) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(round(seconds * RATE)) / RATE
    x = np.zeros_like(t)
    for start, stop, amp, hz in parts:
        on = (t >= start) & (t < stop)
        x[on] += amp * np.sin(2 * np.pi * hz * (t[on] - start))
    return t, x


def test_a_12_s_swing_of_3_deg_is_one_episode_with_its_figures():
    t, x = _signal(20.0, [(4.0, 16.0, 3.0, 1.2)])
    x += np.random.default_rng(1).normal(0, 0.2, t.size)  # sensor noise does not split it
    (ep,) = episodes(t, x, 1.5, 6.0, RATE)
    assert ep.start_s == pytest.approx(4.0, abs=1 / 1.2)
    assert ep.duration_s == pytest.approx(12.0, abs=2 / 1.2)
    assert ep.frequency_hz == pytest.approx(1.2, rel=0.1)
    assert 2.5 < ep.amplitude < 4.0 and ep.swings >= SWINGS


def test_noise_a_single_excursion_or_a_slow_swing_are_no_oscillation():
    rng = np.random.default_rng(2)
    t, x = _signal(20.0, [(5.0, 5.4, 6.0, 1.25)])  # one disturbance, 6 deg
    assert episodes(t, x + rng.normal(0, 0.2, t.size), 1.5, 6.0, RATE) == []
    t, x = _signal(30.0, [(0.0, 30.0, 3.0, 0.5)])  # 6 swings per 6 s: fewer than 10
    assert episodes(t, x, 1.5, 6.0, RATE) == []
    t, x = _signal(20.0, [(2.0, 18.0, 1.0, 2.0)])  # within +-1.5: not past the threshold
    assert episodes(t, x, 1.5, 6.0, RATE) == []


def test_two_oscillations_apart_are_two_episodes_and_the_counter_agrees_online():
    t, x = _signal(40.0, [(2.0, 12.0, 3.0, 2.0), (25.0, 35.0, 1500.0 / 800 * 2, 2.0)])
    eps = episodes(t, x, 1.5, 6.0, RATE)
    assert len(eps) == 2 and eps[0].end_s < 13.0 < 24.0 < eps[1].start_s
    counter = SwingCounter(1.5, 6_000_000_000, RATE)
    peak = max(counter.add(round(ti * 1e9), float(xi)) for ti, xi in zip(t, x, strict=True))
    assert peak >= SWINGS  # what the envelope would latch on


def test_the_live_watch_says_once_when_it_begins_with_its_figures_and_once_when_it_ends():
    t, x = _signal(30.0, [(4.0, 16.0, 3.0, 1.2)])
    x += np.random.default_rng(3).normal(0, 0.2, t.size)
    watch = OscillationWatch("pendulum angle", "deg", 1.5, 6_000_000_000, RATE)
    said = [(ti, s) for ti, xi in zip(t, x, strict=True) if (s := watch.add(round(ti * 1e9), xi))]
    assert len(said) == 2, said
    (t_on, on), (t_off, off) = said
    assert 4.0 < t_on < 4.0 + SWINGS / 2 / 1.2 + 1.0  # once the swings count SWINGS
    assert on.startswith("sustained oscillation of the pendulum angle: +-")
    amp = float(on.split("+-")[1].split(" deg")[0])
    hz = float(on.split(" at ")[1].split(" Hz")[0])
    assert 2.5 < amp < 4.0 and hz == pytest.approx(1.2, rel=0.15)
    assert 16.0 < t_off < 16.0 + 7.0 and off == "the oscillation of the pendulum angle has ended"
    quiet = OscillationWatch("force", "N", 1.5, 6_000_000_000, RATE)
    t, x = _signal(20.0, [(2.0, 18.0, 1.0, 2.0)])  # within the threshold
    assert not any(quiet.add(round(ti * 1e9), xi) for ti, xi in zip(t, x, strict=True))
