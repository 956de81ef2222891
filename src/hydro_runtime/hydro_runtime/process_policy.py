"""Scheduling of a node's process: SCHED_FIFO priority, CPU affinity and niceness.

Applied by the real-time transports (DDS, rclpy) before their middleware starts, so that its
receive threads inherit the policy. The priority is the node parameter ``rt_priority``
(config/rig.yaml); ``HYDRO_CPUS`` and ``HYDRO_NICE`` come from the supervisor.
"""

from __future__ import annotations

import os

__all__ = ["apply_process_policy"]


def apply_process_policy(name: str, rt_priority: int) -> list[str]:
    """Set affinity ``HYDRO_CPUS``, niceness ``HYDRO_NICE`` and SCHED_FIFO ``rt_priority``
    (0: normal scheduling); returns warnings for what was not granted (also printed)."""
    warnings: list[str] = []
    cpus = os.environ.get("HYDRO_CPUS")
    if cpus:
        try:
            os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})
        except (OSError, ValueError) as exc:
            warnings.append(f"CPU affinity {cpus} not set: {exc}")
    nice = int(os.environ.get("HYDRO_NICE", "0") or 0)
    if nice:
        os.nice(nice)
    if rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except (PermissionError, OSError) as exc:
            warnings.append(f"real-time priority {rt_priority} not granted: {exc}")
    for w in warnings:
        print(f"[warn] [{name}] {w}", flush=True)
    return warnings
