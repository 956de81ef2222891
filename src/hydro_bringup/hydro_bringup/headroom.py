"""Real-time headroom (``make bench``, ``--only headroom``): the launched graphs quiet and
beside a CPU hog, in each process layout, with the hypervisor's steal time of every run.

For every repeat, each variant (a layout of this code, or another checkout of the code via
``--headroom-code``) runs once quiet and once loaded, so that all of them see the same phase of
the machine. The hog is one busy loop at normal priority (one core's worth of work), started
before the run and stopped after it, bounded in time. A run whose steal time exceeds
``steal_limit`` of the machine's CPU time is rerun (up to ``max_reruns`` times) and kept
apart, never judged (a case can so end with fewer judged runs than asked): the verdicts are
about the code, not the hypervisor's hour. The quiet targets (:data:`QUIET`) are the SIL
graph's; the emulated rig is judged by :data:`LOADED` in both.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .bench_runs import launch_runs

__all__ = [
    "LOADED",
    "QUIET",
    "Variant",
    "cpu_hog",
    "headroom",
    "judged_loaded",
    "markdown",
    "verdict",
]

#: the real-time targets (docs/realtime.md): a quiet machine (steal under 1 %) and one with
#: a CPU hog beside it
QUIET = {"latency_p99_us": 500.0, "late_fraction": 0.001, "cpu_cores": 0.6}
LOADED = {"late_fraction": 0.01, "settle_time_s": 2.0}

_HOG = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


@dataclass(frozen=True)
class Variant:
    """A way to run the graph: ``hydro launch`` arguments, and optionally another checkout
    of the code. A checkout with its own ``.venv`` (``make venv`` there) runs its own
    ``hydro`` with its own installed packages; otherwise its ``src/*`` packages shadow the
    installed ones in the launched processes (which then share this environment's entry
    points: a checkout whose nodes differ needs its own venv)."""

    label: str
    args: tuple[str, ...] = ()
    code: Path | None = None

    def hydro(self) -> Path | None:
        """The checkout's own ``hydro`` command (None: this environment's)."""
        if self.code is None:
            return None
        own = self.code / ".venv" / "bin" / "hydro"
        return own if own.is_file() else None

    def env(self) -> dict[str, str] | None:
        """The launch's environment (``None``: this process's)."""
        if self.code is None or self.hydro() is not None:
            return None
        paths = sorted(str(p) for p in (self.code / "src").iterdir() if (p / "setup.py").is_file())
        return dict(os.environ, PYTHONPATH=os.pathsep.join(paths))


@contextmanager
def cpu_hog(max_s: float) -> Iterator[subprocess.Popen[bytes]]:
    """One busy loop at normal priority for at most ``max_s`` seconds (stopped on exit)."""
    proc = subprocess.Popen([sys.executable, "-c", _HOG.format(s=max_s)])
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait()


def _cpu_cores(run: dict[str, Any]) -> float | None:
    cpu = run.get("cpu_percent")
    return sum(cpu.values()) / 100.0 if cpu else None


def judged_loaded(target: Sequence[str], loaded: bool) -> bool:
    """Whether a run of ``hydro launch TARGET`` is judged by the loaded targets: every run
    beside the hog, and every run of the emulated rig (its emulator alone takes 0.4 core:
    the quiet targets are the SIL graph's)."""
    return loaded or target[0] != "sim"


def verdict(run: dict[str, Any], loaded: bool) -> list[str]:
    """What a run missed of its scenario's targets (empty: it met them all)."""
    miss = []
    if run.get("error"):
        return [f"failed: {run['error']}"[:200]]
    late = run.get("late_fraction")
    if late is None or late > (LOADED if loaded else QUIET)["late_fraction"]:
        miss.append(f"late {late}")
    if loaded:
        settle = run.get("settle_time_s")
        if not run.get("balanced") or settle is None or settle > LOADED["settle_time_s"]:
            miss.append(f"balanced {run.get('balanced')}, settle {settle}")
        return miss
    p99 = run.get("latency_p99_us")
    if p99 is None or p99 > QUIET["latency_p99_us"]:
        miss.append(f"p99 {p99}")
    cores = _cpu_cores(run)
    if cores is None or cores > QUIET["cpu_cores"]:
        miss.append(f"cpu {cores}")
    expected = run.get("expected_samples") or 0
    if (run.get("plant_ticks") or 0) < expected:
        miss.append(f"valve side sampled {run.get('plant_ticks')} < {expected}")
    lost = run.get("control_lost")
    if lost:  # published by a node, missing in the bag
        miss.append(f"control messages lost {lost}")
    elif lost is None and run.get("min_control_topic_count", 0) < expected:
        # code that does not report its publications: every topic should hold every sample
        miss.append(f"control samples {run.get('min_control_topic_count')} < {expected}")
    return miss


def headroom(
    out: Path,
    variants: Sequence[Variant],
    targets: Sequence[tuple[str, ...]] = (("sim",), ("rig", "--emulate")),
    repeats: int = 3,
    duration_s: float = 10.0,
    steal_limit: float = 0.01,
    max_reruns: int = 2,
    say: Any = print,
) -> dict[str, Any]:
    """Every target x variant x {quiet, loaded}, ``repeats`` judged runs each; medians and
    the count of runs that met the targets."""
    res: dict[str, Any] = {"targets": {"quiet": QUIET, "loaded": LOADED}, "cases": {}}
    for i in range(repeats):
        for target in targets:
            for v in variants:
                for loaded in (False, True):
                    key = f"{' '.join(target)} | {v.label} | {'loaded' if loaded else 'quiet'}"
                    case = res["cases"].setdefault(key, {"runs": [], "steal_phase_runs": []})
                    for attempt in range(max_reruns + 1):
                        name = f"headroom_{'_'.join(target)}_{v.label}_{int(loaded)}_{i}_{attempt}"
                        args = [*target, *v.args]
                        with cpu_hog(duration_s + 300) if loaded else nullcontext():
                            ran = launch_runs(out, args, name, 1, duration_s, v.env(), v.hydro())
                        run = ran["runs"][0]
                        run["cpu_cores"] = _cpu_cores(run)
                        run["missed"] = verdict(run, judged_loaded(target, loaded))
                        steal = run.get("steal_fraction")
                        say(f"{key} #{i}: late {run.get('late_fraction')}, p99 "
                            f"{_r(run.get('latency_p99_us'))} us, cpu {_r(run['cpu_cores'])}, "
                            f"settle {run.get('settle_time_s')}, steal {_r(steal)}")  # fmt: skip
                        if steal is not None and steal > steal_limit:
                            case["steal_phase_runs"].append(run)  # rerun, never judged
                            continue
                        case["runs"].append(run)
                        break
    for case in res["cases"].values():
        runs = case["runs"]
        case["met"] = f"{sum(not r['missed'] for r in runs)} of {len(runs)}"
        if len(runs) < repeats:
            case["met"] += f" judged ({repeats - len(runs)} lost to steal)"
        for k in (
            "late_fraction",
            "latency_p99_us",
            "cpu_cores",
            "settle_time_s",
            "steal_fraction",
        ):
            vals = [r[k] for r in runs if isinstance(r.get(k), int | float)]
            case[f"{k}_median"] = statistics.median(vals) if vals else None
    return res


def _r(x: Any) -> Any:
    return round(x, 4) if isinstance(x, float) else x


def markdown(res: dict[str, Any]) -> str:
    """The cases as a markdown table: every judged run's figures, and the verdict."""

    def fmt(x: Any, nd: int = 0) -> str:
        if x is None:
            return "-"
        return f"{x:.{nd}f}" if isinstance(x, float) else str(x)

    lines = [
        "| graph | layout | load | met | late [%] per run | p99 [us] per run | CPU [cores] "
        "per run | settle [s] per run | steal [%] per run | steal-phase reruns |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, case in res["cases"].items():
        runs = case["runs"]

        def col(k: str, scale: float = 1.0, nd: int = 0, runs: list[Any] = runs) -> str:
            return " / ".join(
                fmt(r.get(k) * scale if isinstance(r.get(k), int | float) else None, nd)
                for r in runs
            )

        graph, layout, load = (part.strip() for part in key.split("|"))
        lines.append(
            f"| {graph} | {layout} | {load} | {case['met']} | {col('late_fraction', 100, 2)} | "
            f"{col('latency_p99_us')} | {col('cpu_cores', 1, 2)} | {col('settle_time_s', 1, 2)} "
            f"| {col('steal_fraction', 100, 2)} | {len(case['steal_phase_runs'])} |"
        )
    return "\n".join(lines) + "\n"
