"""Timing of a node's tick loop on a real-time transport (DDS, rclpy)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["LoopStats"]


@dataclass
class LoopStats:
    """Ticks run and skipped, and each tick's lateness against its deadline [ns]."""

    ticks: int = 0
    skipped: int = 0
    jitter_ns: list[int] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """Percentiles in microseconds."""
        import numpy as np

        j = np.asarray(self.jitter_ns, dtype=float) / 1e3
        return {
            "ticks": self.ticks,
            "skipped_ticks": self.skipped,
            "period_jitter_p50_us": float(np.percentile(j, 50)) if j.size else math.nan,
            "period_jitter_p99_us": float(np.percentile(j, 99)) if j.size else math.nan,
            "period_jitter_max_us": float(j.max()) if j.size else math.nan,
        }
