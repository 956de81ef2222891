"""Timing of a node's tick loop on a real-time transport (DDS, rclpy), in constant memory."""

from __future__ import annotations

from collections.abc import Callable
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
    malformed: dict[str, int] = field(default_factory=dict)  # per topic: samples not decoded
    #: per topic: samples older than the subscription's ``max_age_s`` when taken, dropped
    too_old: dict[str, int] = field(default_factory=dict)

    def malformed_handler(
        self,
        topic: str,
        log: Callable[[str, str], None],
        on_malformed: Callable[[Exception], None] | None,
    ) -> Callable[[Exception], None]:
        """What a transport calls for a sample of ``topic`` that does not decode: counted,
        logged (the first and every 1000th), then the node's ``on_malformed``."""

        def handle(exc: Exception) -> None:
            n = self.malformed.get(topic, 0) + 1
            self.malformed[topic] = n
            if n == 1 or n % 1000 == 0:
                log("warn", f"malformed sample on {topic} ({n} so far, dropped): "
                            f"{type(exc).__name__}: {exc}")  # fmt: skip
            if on_malformed is not None:
                on_malformed(exc)

        return handle

    def restart(self) -> None:
        """The run starts now: its timing figures from here (the malformed counts stay)."""
        self.ticks = self.skipped = self.late_max_ns = 0
        self.jitter = Histogram()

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
            "malformed_samples": dict(self.malformed),
            "samples_too_old": dict(self.too_old),
            **self.jitter.summary_us("period_jitter"),
        }
