"""Streaming statistics in constant memory: a run until Ctrl-C must not grow.

:class:`Histogram` keeps log-spaced bins (1 % wide) from 10 ns to 1000 s, so percentiles
are exact to 1 % whatever the run's length; the maximum and minimum are exact.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Histogram"]

_LO_NS, _HI_NS = 10.0, 1e12
_BINS_PER_DECADE = 231  # ln(1.01) per bin: 1 % wide
_N = int(math.log10(_HI_NS / _LO_NS) * _BINS_PER_DECADE) + 1
_SCALE = _BINS_PER_DECADE / math.log(10.0)


class Histogram:
    """Durations [ns] (latencies, lateness): count, exact min/max, percentiles to 1 %.

    Values below 10 ns (zero, or negative from clock skew) count in the lowest bin.
    """

    def __init__(self) -> None:
        self.counts = np.zeros(_N + 1, dtype=np.int64)
        self.n = 0
        self.min_ns = math.inf
        self.max_ns = -math.inf

    def add(self, value_ns: float) -> None:
        """Count one value."""
        self.n += 1
        if value_ns < self.min_ns:
            self.min_ns = value_ns
        if value_ns > self.max_ns:
            self.max_ns = value_ns
        if value_ns <= _LO_NS:
            self.counts[0] += 1
        else:
            self.counts[min(_N, int(math.log(value_ns / _LO_NS) * _SCALE) + 1)] += 1

    def __len__(self) -> int:
        return self.n

    def percentile(self, q: float) -> float | None:
        """The ``q``-th percentile [ns], numpy's ``method="lower"`` to 1 % (``None`` when
        empty); 0 and 100 give the exact min and max."""
        if self.n == 0:
            return None
        if q >= 100.0:
            return float(self.max_ns)
        if q <= 0.0:
            return float(self.min_ns)
        # the value of rank floor(q (n - 1)), as numpy's "lower" percentile
        k = int(q / 100.0 * (self.n - 1) + 1e-9) + 1
        cum = np.cumsum(self.counts)
        i = int(np.searchsorted(cum, k))
        if i == 0:
            value = _LO_NS
        else:  # the bin's geometric centre
            value = _LO_NS * math.exp((i - 0.5) / _SCALE)
        return float(min(max(value, self.min_ns), self.max_ns))

    def summary_us(self, prefix: str) -> dict[str, float | None]:
        """``{prefix}_p50_us``, ``_p99_us``, ``_max_us``."""

        def us(x: float | None) -> float | None:
            return None if x is None else x / 1e3

        return {
            f"{prefix}_p50_us": us(self.percentile(50)),
            f"{prefix}_p99_us": us(self.percentile(99)),
            f"{prefix}_max_us": us(self.percentile(100)),
        }
