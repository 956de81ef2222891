"""Parameters every node shares (declared once, set under ``/**`` or per node)."""

from __future__ import annotations

from hydro_model.paramspec import ParamSpec

__all__ = ["COMMON_SPECS"]

COMMON_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("rate_hz", "float", "Hz", "node rate: sample, control and command period", 10.0, 1e5),
    ParamSpec(
        "rt_priority",
        "int",
        "",
        "SCHED_FIFO priority of the node's process on real-time transports, where permitted "
        "(0: normal scheduling)",
        0,
        99,
        default=0,
    ),
    ParamSpec(
        "cpu_wakeup_latency_us",
        "int",
        "us",
        "on real-time transports, keep idle CPUs in states they leave within this time "
        "(Linux PM QoS, /dev/cpu_dma_latency; 0: poll instead of halting; -1: no request)",
        -1,
        1_000_000,
        default=-1,
    ),
)
