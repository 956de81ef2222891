"""The benchmarks' launched runs: ``hydro launch`` in a subprocess, its JSON summary, and
the hypervisor's steal time during it (on a shared VM the best single predictor of a bad
run)."""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["launch_runs", "steal_s"]


def steal_s() -> float | None:
    """CPU time the hypervisor took from this VM so far (``/proc/stat``), all CPUs [s]."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def launch_runs(
    out: Path,
    target: Sequence[str],
    name: str,
    repeats: int,
    duration_s: float,
    env: dict[str, str] | None = None,
    hydro: Path | None = None,
) -> dict[str, Any]:
    """``hydro launch TARGET`` for ``duration_s``, ``repeats`` times, with the steal time;
    ``hydro``: the command to run (default: this environment's)."""
    import subprocess

    runs = []
    for i in range(repeats):
        d = out / f"{name}_{i}"
        shutil.rmtree(d, ignore_errors=True)
        steal0 = steal_s()
        t0 = time.monotonic()
        proc = subprocess.run(
            [
                str(hydro or Path(sys.executable).with_name("hydro")),
                "launch",
                *target,
                "--duration",
                str(duration_s),
                "--out",
                str(d),
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=duration_s + 600,
            env=env,
        )
        steal1 = steal_s()
        wall = time.monotonic() - t0
        d.mkdir(parents=True, exist_ok=True)
        (d / "console.err").write_text(proc.stderr)  # what hydro launch said, for a failed run
        try:
            s = json.loads(proc.stdout.strip().splitlines()[-1])
        except (json.JSONDecodeError, IndexError):
            s = {"error": f"hydro launch exited {proc.returncode}: {proc.stderr[-500:]}"}
        counts = s.get("message_counts", {})
        runs.append(
            {
                "balanced": s.get("balanced"),
                "settle_time_s": s.get("settle_time_s"),
                "late_fraction": s.get("late_fraction"),
                "latency_p50_us": s.get("latency_p50_us"),
                "latency_p99_us": s.get("latency_p99_us"),
                "latency_max_us": s.get("latency_max_us"),
                "min_control_topic_count": min(counts.values()) if counts else 0,
                "expected_samples": s.get("expected_samples"),
                "plant_ticks": s.get("plant_ticks"),
                "control_lost": s.get("control_lost"),
                "cpu_percent": s.get("cpu_percent"),
                "rss_mb": s.get("rss_mb"),
                "rss_trace_mb": s.get("rss_trace_mb"),
                "period_jitter_p99_us": s.get("period_jitter_p99_us"),
                "steal_s": None if steal0 is None or steal1 is None else steal1 - steal0,
                # of all CPUs' time during the run (the launch's start-up and shutdown included)
                "steal_fraction": None
                if steal0 is None or steal1 is None
                else (steal1 - steal0) / (wall * (os.cpu_count() or 1)),
                "wall_s": wall,
                "error": s.get("error"),
                "problems": s.get("problems"),
                "off_time": s.get("off_time"),
            }
        )
    return {"runs": runs, "balanced": sum(bool(r["balanced"]) for r in runs)}
