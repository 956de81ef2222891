"""Timing of a node's tick loop on a real-time transport (DDS, rclpy), in constant memory."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .stats import Histogram

__all__ = ["LoopStats"]


@dataclass
class LoopStats:
    """Ticks run and skipped, a histogram of each tick's lateness [ns] (after a skip: from
    the deadline skipped to) and the largest lateness before any skip (a stall)."""

    ticks: int = 0
    skipped: int = 0
    jitter: Histogram = field(default_factory=Histogram)
    late_max_ns: int = 0

    def late(self, late_ns: int) -> None:
        """A tick is due ``late_ns`` past its deadline (before the loop skips ahead)."""
        if late_ns > self.late_max_ns:
            self.late_max_ns = late_ns

    def summary(self) -> dict[str, Any]:
        """Percentiles in microseconds."""
        return {
            "ticks": self.ticks,
            "skipped_ticks": self.skipped,
            "late_max_us": self.late_max_ns / 1e3,
            **self.jitter.summary_us("period_jitter"),
        }
