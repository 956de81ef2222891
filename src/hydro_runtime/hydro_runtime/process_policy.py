"""Scheduling of a node's process: SCHED_FIFO priority, CPU wake-up latency, CPU affinity and
niceness.

Applied by the real-time transports (DDS, rclpy) before their middleware starts, so that its
receive threads inherit the policy. The priority and the wake-up latency are the node
parameters ``rt_priority`` and ``cpu_wakeup_latency_us`` (config/rig.yaml; a process that
hosts several nodes takes the highest priority and the smallest latency);
``HYDRO_CPUS`` and ``HYDRO_NICE`` come from the supervisor.

The wake-up latency is a Linux PM QoS request (``/dev/cpu_dma_latency``, held open while the
process lives): an idle CPU then stays in idle states it can leave within that time (0: it
polls instead of halting), so a tick that sleeps until its deadline wakes without the exit
from a deep idle state (on a virtual machine: without giving the physical CPU back). The
price is power (on a virtual machine, the host's CPU time), not the graph's own CPU time
(docs/realtime.md has the measurements).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["apply_process_policy", "process_settings"]

_PM_QOS = "/dev/cpu_dma_latency"
_held: list[int] = []  # the PM QoS request's descriptor: the request lasts while it is open


def process_settings(params: Iterable[Mapping[str, Any]]) -> tuple[int, int]:
    """``(rt_priority, cpu_wakeup_latency_us)`` for a process hosting nodes with ``params``:
    the highest priority, the smallest latency asked for (-1: none asked)."""
    prio, latency = 0, -1
    for p in params:
        prio = max(prio, int(p.get("rt_priority", 0)))
        asked = int(p.get("cpu_wakeup_latency_us", -1))
        if asked >= 0:
            latency = asked if latency < 0 else min(latency, asked)
    return prio, latency


def _request_wakeup_latency(latency_us: int) -> None:
    """Hold a PM QoS CPU latency request of ``latency_us`` for the process's lifetime."""
    fd = os.open(_PM_QOS, os.O_WRONLY)
    try:
        os.write(fd, struct.pack("i", latency_us))
    except OSError:
        os.close(fd)
        raise
    while _held:  # a second call replaces the first request
        os.close(_held.pop())
    _held.append(fd)


def apply_process_policy(name: str, rt_priority: int, wakeup_latency_us: int = -1) -> list[str]:
    """Set affinity ``HYDRO_CPUS``, niceness ``HYDRO_NICE``, SCHED_FIFO ``rt_priority``
    (0: normal scheduling) and the CPU wake-up latency request ``wakeup_latency_us`` (-1:
    none); returns warnings for what was not granted (also printed)."""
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
    if wakeup_latency_us >= 0:
        try:
            _request_wakeup_latency(wakeup_latency_us)
        except OSError as exc:
            warnings.append(
                f"CPU wake-up latency {wakeup_latency_us} us not requested ({_PM_QOS}): {exc}"
            )
    for w in warnings:
        print(f"[warn] [{name}] {w}", flush=True)
    return warnings
