"""Streaming statistics: percentiles within 1 % of numpy's, memory independent of the count."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_runtime.stats import Histogram


def test_percentiles_match_numpy_to_one_percent():
    rng = np.random.default_rng(7)
    x = rng.lognormal(mean=np.log(450e3), sigma=0.4, size=50_000)  # latencies ~450 us
    x[:50] = 150e6  # a few stalls
    h = Histogram()
    for v in x:
        h.add(float(v))
    for q in (1, 50, 90, 99, 99.9):
        lower = np.percentile(x, q, method="lower")
        assert h.percentile(q) == pytest.approx(lower, rel=0.01), q
    assert h.percentile(100) == x.max() and h.percentile(0) == x.min()
    s = h.summary_us("latency")
    assert s["latency_p50_us"] == pytest.approx(np.percentile(x, 50) / 1e3, rel=0.01)


def test_memory_does_not_grow_and_odd_values_are_counted():
    h = Histogram()
    size = h.counts.nbytes
    for v in (-5.0, 0.0, 3.0, 2e12):  # clock skew, zero, tiny, beyond the last bin
        h.add(v)
    for _ in range(200_000):
        h.add(1e6)
    assert h.counts.nbytes == size and len(h) == 200_004
    assert h.percentile(0) == -5.0 and h.percentile(100) == 2e12
    assert h.percentile(50) == pytest.approx(1e6, rel=0.01)
    assert Histogram().percentile(50) is None
