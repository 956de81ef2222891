"""Timing of a node's tick loop on a real-time transport (DDS, rclpy), in constant memory."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .stats import Histogram

__all__ = ["LoopStats"]


@dataclass
class LoopStats:
    """Ticks run and skipped, and a histogram of each tick's lateness [ns]."""

    ticks: int = 0
    skipped: int = 0
    jitter: Histogram = field(default_factory=Histogram)

    def summary(self) -> dict[str, Any]:
        """Percentiles in microseconds."""
        return {
            "ticks": self.ticks,
            "skipped_ticks": self.skipped,
            **self.jitter.summary_us("period_jitter"),
        }
