"""The figures the docs report, from the files the benchmarks and experiments wrote.

``docs/data/NAME.json`` keeps every published run of one command: the JSON the command
wrote, its command line, when it ran, the commit it ran and how fast the machine was,
newest last. README's "Results at a glance" and the measurement tables of ``docs/*.md``
are rendered from those files between ``<!-- data: VIEW -->`` and ``<!-- /data -->``; each
view reports the range over every published run, not the best one.

    python -m hydro_bringup.docs_data publish faults runs/faults/faults.json \\
        --command "hydro faults --out runs/faults"
    python -m hydro_bringup.docs_data render     # rewrite every block from docs/data
    python -m hydro_bringup.docs_data check      # exit 1 naming each block that differs

A block whose data is not published yet stays as it is; ``render`` and ``check`` name it.

``make docs-data`` runs the commands and publishes what they wrote (docs/data/README.md).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from .ui import cell

__all__ = ["VIEWS", "check", "load", "main", "publish", "render_text"]

_BLOCK = re.compile(r"(<!-- data: (?P<view>[\w.-]+) -->\n)(?P<body>.*?)(<!-- /data -->)", re.S)


def _repo(start: Path | None = None) -> Path:
    """The repository holding ``docs/data`` (the working directory or one above it)."""
    here = (start or Path.cwd()).resolve()
    for d in (here, *here.parents):
        if (d / "docs" / "data").is_dir() or ((d / ".git").exists() and (d / "docs").is_dir()):
            return d
    raise FileNotFoundError(f"no repository with docs/ at or above {here}")


def _machine() -> dict[str, Any]:
    """What the run's figures depend on: processor, cores, and the seconds of 10^6 Python
    additions (a speed figure to compare machines by)."""
    t0 = time.perf_counter()
    acc = 0
    for i in range(1_000_000):
        acc += i
    loop_s = time.perf_counter() - t0
    cpu = ""
    try:
        cpu = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        cpu = platform.processor()
    return {"cpu": cpu, "cores": os.cpu_count(), "python_1e6_additions_s": round(loop_s, 3)}


def _commit(repo: Path) -> str:
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "src", "config"],
            cwd=repo,
            capture_output=True,
            text=True,
        ).stdout.strip()
    except OSError:
        return ""
    return head + ("+changes" if dirty else "")


def publish(
    name: str,
    source: Path,
    command: str,
    repo: Path | None = None,
    replace: bool = False,
    extract: str | None = None,
) -> Path:
    """Add the JSON ``source`` (``extract``: only its key of that name) as a run of ``name``
    to ``docs/data/NAME.json`` (``replace``: as its only run)."""
    root = _repo(repo)
    path = root / "docs" / "data" / f"{name}.json"
    result = json.loads(Path(source).read_text())
    if extract is not None:
        result = result[extract]
    when = dt.datetime.fromtimestamp(Path(source).stat().st_mtime, dt.UTC)
    run = {
        "command": command,
        "date": when.strftime("%Y-%m-%d %H:%M UTC"),
        "commit": _commit(root),
        "machine": _machine(),
        "result": result,
    }
    doc = {"name": name, "runs": []}
    if path.is_file() and not replace:
        doc = json.loads(path.read_text())
    doc["runs"].append(run)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1, allow_nan=True) + "\n")
    return path


#: each data file's command: (the words after ``hydro`` or ``python -m hydro_bringup.bench``
#: with OUT for its output directory, the JSON it writes under OUT, the key to keep)
SOURCES: dict[str, tuple[tuple[str, ...], str, str | None]] = {
    "faults": (("hydro", "faults", "--out", "OUT"), "faults.json", None),
    "faults_rig": (
        (
            "hydro",
            "faults",
            "--realtime",
            "--graph",
            "rig",
            "--emulate",
            "--runs",
            "10",
            "--out",
            "OUT",
        ),
        "faults_rig.json",
        None,
    ),
    "results": (("hydro", "results", "--out", "OUT"), "results.json", None),
    "identify": (
        ("hydro", "identify", "--sim", "--builtin", "--out", "OUT"),
        "identify.json",
        None,
    ),
    "identify_10khz": (
        ("hydro", "identify", "--sim", "--builtin", "--rate-hz", "10000", "--out", "OUT"),
        "identify.json",
        None,
    ),
    "identify_steady_friction": (
        (
            "hydro",
            "identify",
            "--sim",
            "--builtin",
            "--out",
            "OUT",
            "--set",
            "plant_sim.hose_unsteady_friction_scale=0.0",
        ),
        "identify.json",
        None,
    ),
    "identify_flow_gain_1": (
        (
            "hydro",
            "identify",
            "--sim",
            "--builtin",
            "--out",
            "OUT",
            "--set",
            "plant_sim.valve_flow_gain_scale=1.0",
        ),
        "identify.json",
        None,
    ),
    "robustness": (
        (
            "hydro",
            "sweep",
            "config/sweeps/robustness.yaml",
            "--out",
            "OUT",
            "&&",
            "hydro",
            "sweep-report",
            "OUT",
        ),
        "report/report.json",
        None,
    ),
    "sensitivity": (
        (
            "hydro",
            "sensitivity",
            "config/sweeps/robustness.yaml",
            "--out",
            "OUT",
            "--n",
            "256",
        ),
        "sensitivity.json",
        None,
    ),
    **{
        f"tune_{servo}": (
            ("hydro", "tune", "config/sweeps/robustness.yaml", "--servo", servo, "--out", "OUT"),
            "tune.json",
            None,
        )
        for servo in ("proposed", "proposed_i")
    },
    "paper_law": (
        (
            "hydro",
            "sweep",
            "config/sweeps/paper_law.yaml",
            "--out",
            "OUT",
            "&&",
            "hydro",
            "sweep-report",
            "OUT",
        ),
        "report/report.json",
        None,
    ),
    **{
        name: (("bench", "--only", name, "--out", "OUT"), "bench.json", name)
        for name in (
            "lockstep",
            "can",
            "dds",
            "rig",
            "headroom",
            "commissioning",
            "soak",
            "bag-memory",
            "transports",
            "view",
            "sweep",
            "batch",
            "plant",
        )
    },
}


def _shell(words: Sequence[str], out: Path) -> list[list[str]]:
    """The argv of each command of a source (``&&`` separates them)."""
    hydro = str(Path(sys.executable).with_name("hydro"))
    cmds, cur = [], []
    for w in [*words, "&&"]:
        if w == "&&":
            if cur[0] == "bench":
                cur = [sys.executable, "-m", "hydro_bringup.bench", *cur[1:]]
            elif cur[0] == "hydro":
                cur = [hydro, *cur[1:]]
            cmds.append(cur)
            cur = []
        else:
            cur.append(str(out) if w == "OUT" else w)
    return cmds


#: figures the docs show, copied from a source's output into docs/figures
FIGURES: dict[str, dict[str, str]] = {
    "robustness": {
        "report/sweep_parameters.png": "robustness_parameters.png",
        "report/map_plant_sim__hose_length_m__vs__plant_sim__valve_flow_gain_scale.png": (
            "robustness_map_hose_flow_gain.png"
        ),
        "report/map_plant_sim__valve_natural_frequency_hz__vs__plant_sim__cap_bulk_modulus_pa"
        ".png": "robustness_map_valve_bulk.png",
    },
    "sensitivity": {
        f"sensitivity_{servo}.png": f"sensitivity_{servo}.png"
        for servo in ("proposed", "conventional", "proposed_i")
    },
    "tune_proposed": {"tune.png": "tune_proposed.png"},
    "tune_proposed_i": {"tune.png": "tune_proposed_i.png"},
    "paper_law": {
        "report/map_plant_sim__link_length_m__vs__balancer__k_theta_n_deg.png": (
            "paper_law_map_length_gain.png"
        ),
    },
}


def run_sources(names: Sequence[str], out: Path, repo: Path | None = None) -> None:
    """Run each source's command into ``out/NAME``, publish what it wrote and copy the
    figures the docs show."""
    import shutil

    root = _repo(repo)
    for name in names:
        words, result, key = SOURCES[name]
        d = out / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        shown = " ".join(words).replace("OUT", f"runs/{name}")
        shown = shown.replace("bench ", "python -m hydro_bringup.bench ")
        for argv in _shell(words, d if words[0] == "bench" else d / "out"):
            print("$", " ".join(argv), flush=True)
            subprocess.run(argv, cwd=root, check=True)
        base = d if words[0] == "bench" else d / "out"
        publish(name.replace("-", "_"), base / result, shown, root, extract=key)
        for rel, dest in FIGURES.get(name, {}).items():
            shutil.copyfile(base / rel, root / "docs" / "figures" / dest)


def load(name: str, repo: Path | None = None) -> list[dict[str, Any]]:
    """Every published run of ``name`` (oldest first)."""
    path = _repo(repo) / "docs" / "data" / f"{name}.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: nothing published (python -m hydro_bringup.docs_data publish)"
        )
    return list(json.loads(path.read_text())["runs"])


# --- formatting ------------------------------------------------------------------------


def _g(x: Any, nd: int = 3) -> str:
    if isinstance(x, float) and x != x:
        return "-"
    return cell(x, nd)


def _span(values: Iterable[float | None], fmt: Callable[[float], str] = _g) -> str:
    """``lo-hi`` of the finite values (one value: itself; none: -)."""
    vals = sorted(v for v in values if v is not None and v == v)
    if not vals:
        return "-"
    lo, hi = fmt(vals[0]), fmt(vals[-1])
    return lo if lo == hi else f"{lo} to {hi}" if vals[0] < 0 else f"{lo}-{hi}"


def _source(runs: Sequence[dict[str, Any]]) -> str:
    """The line under each rendered block: the command, when, the commit, the machine."""
    last = runs[-1]
    dates = sorted({r["date"][:10] for r in runs})
    when = dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}"
    speed = _span(r["machine"]["python_1e6_additions_s"] for r in runs)
    return (
        f"_{len(runs)} run{'s' if len(runs) > 1 else ''} of `{last['command']}`, {when}, "
        f"commit {last['commit']}; machine: {last['machine']['cores']} cores, 10^6 Python "
        f"additions in {speed} s._"
    )


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += [
        "| " + " | ".join(_g(c) if not isinstance(c, str) else c for c in r) + " |" for r in rows
    ]
    return "\n".join(lines)


# --- views -----------------------------------------------------------------------------


def faults_table(repo: Path | None = None) -> str:
    """The lockstep fault campaign's table: the newest run's rows, the time to safe as
    the range over every run."""
    runs = load("faults", repo)
    rows = runs[-1]["result"]
    to_safe = {r["fault"]: [] for r in rows}
    for run in runs:
        for r in run["result"]:
            if r["fault"] in to_safe:
                to_safe[r["fault"]].append(r["time_to_safe_ms"])
    body = _table(
        (
            "fault",
            "detected",
            "to safe [ms]",
            "limit [ms]",
            "max spool after [m]",
            "lost",
            "bag ok",
            "recovered",
            "pass",
        ),
        (
            (
                r["fault"],
                r["detected"],
                _span(to_safe[r["fault"]]),
                r["limit_ms"],
                r["max_spool_after_fault_m"],
                r["messages_lost"],
                r["bag_readable"],
                r["recovered_after_reset"],
                r["passed"],
            )
            for r in rows
        ),
    )
    return body + "\n\n" + _source(runs)


def _faults_rig_table(repo: Path | None) -> str:
    """The real-time rig campaign, every published run together: per fault the runs that
    could be judged, those within the limit, and the range of the time to safe (the servo's
    freeze: back on its commands after SIGCONT); each run's command below."""
    from .experiments.faults_rig import BACK_WITHIN_MS, is_judged

    runs = load("faults_rig", repo)
    by_fault: dict[str, list[dict[str, Any]]] = {}
    for run in runs:
        for row in run["result"]:
            by_fault.setdefault(row["fault"], []).append(row)
    rows = []
    for fault, rs in by_fault.items():
        judged = [r for r in rs if is_judged(r["note"])]
        back = fault.startswith("servo")
        key = "back_after_resume_ms" if back else "to_safe_ms"
        limit = BACK_WITHIN_MS if back else max(r["limit_ms"] for r in rs)
        within = sum(1 for r in judged if r[key] is not None and r[key] <= limit)
        rows.append((fault, f"{len(judged)} of {len(rs)}", str(within),
                     _span(r[key] for r in judged), _g(limit)))  # fmt: skip
    header = ("fault", "runs judged", "within the limit", "to safe [ms] (servo: back)",
              "limit [ms]")  # fmt: skip
    commands = "; ".join(f"`{r['command']}`" for r in runs)
    return _table(header, rows) + "\n\n" + _source(runs) + f" _Commands: {commands}._"


def _faults_glance(repo: Path | None) -> str:
    runs = load("faults", repo)
    last = runs[-1]["result"]
    timed = [
        r["time_to_safe_ms"] / r["limit_ms"]
        for run in runs
        for r in run["result"]
        if r["time_to_safe_ms"] is not None and r["limit_ms"]
    ]
    bags = "every bag readable" if all(r["bag_readable"] for r in last) else "a bag unreadable"
    return (
        f"{sum(r['detected'] for r in last)} of {len(last)} injected faults detected, "
        f"{sum(r['passed'] for r in last)} passed (the valve safe within each fault's limit, "
        f"the slowest at {100 * max(timed):.0f} % of it over {len(runs)} run"
        f"{'s' if len(runs) > 1 else ''}), {bags}"
    )


def _results(repo: Path | None, part: str) -> str:
    """A table of ``hydro results`` (lockstep: every run of one code gives the same)."""
    from .experiments.results import comparison_markdown, delay_markdown, k_theta_markdown

    runs = load("results", repo)
    res = runs[-1]["result"]
    md = {
        "comparison": lambda: comparison_markdown(res["runs"]),
        "k_theta": lambda: k_theta_markdown(res["sweep"]),
        "delay_margin": lambda: delay_markdown(res["delay_margin"]),
    }[part]()
    return md.rstrip() + "\n\n" + _source(runs)


def _sweep_servos(repo: Path | None, name: str) -> str:
    """A sweep's per-servo table (``hydro sweep-report``'s report.json), every run."""
    runs = load(name, repo)
    rows = []
    for run in runs:
        for t in run["result"]["servos"]:
            rows.append(
                (
                    t["servo"],
                    t["runs"],
                    t["failed"],
                    f"{100 * t['balanced_fraction']:.1f} %",
                    t["settle_median_s"],
                    t["settle_p90_s"],
                    t["step_error_median"],
                    t["step_error_p90"],
                )
            )
    body = _table(
        (
            "servo",
            "runs",
            "failed",
            "balanced",
            "settle median [s]",
            "settle p90 [s]",
            "step error median",
            "step error p90",
        ),
        rows,
    )
    return body + "\n\n" + _source(runs)


def _sweep_thirds(repo: Path | None, name: str) -> str:
    """A sweep's balanced fraction in the lowest and highest third of each parameter."""
    runs = load(name, repo)
    res = runs[-1]["result"]
    servos = [t["servo"] for t in res["servos"]]
    rows = [
        (
            col.split("__", 1)[1],
            *(f"{100 * by[s][0]:.0f} % / {100 * by[s][1]:.0f} %" for s in servos),
        )
        for col, by in res["thirds"].items()
    ]
    body = _table(("parameter", *(f"{s}: low / high third" for s in servos)), rows)
    return body + "\n\n" + _source(runs[-1:])


def _soak_table(repo: Path | None) -> str:
    """Resident memory of every process over each soak: growth from start to end and after
    the fifth minute, every run (``bench --only soak``)."""
    runs = load("soak", repo)
    rows = []
    for graph in ("sim", "rig"):
        procs: dict[str, list[tuple[float | None, float | None]]] = {}
        for run in runs:
            g = run["result"].get(graph)
            if not g:
                continue
            after5 = g.get("rss_growth_after_5_min_mb") or {}
            for proc, growth in (g.get("rss_growth_mb") or {}).items():
                procs.setdefault(proc, []).append((growth, after5.get(proc)))
        for proc, vals in procs.items():
            rows.append(
                (
                    "sim" if graph == "sim" else "emulated rig",
                    proc,
                    " / ".join(f"{v:+.2f}" if v is not None else "-" for v, _ in vals),
                    " / ".join(f"{v:+.2f}" if v is not None else "-" for _, v in vals),
                )
            )
    header = ("graph", "process", "growth [MB] per run", "after minute 5 [MB] per run")
    lines = [_table(header, rows), ""]
    for run in runs:
        r = run["result"]
        for graph in ("sim", "rig"):
            g = r.get(graph)
            if g:
                lines.append(
                    f"* {run['date']}, {graph}: {r['duration_s'] / 60:g} min"
                    f"{', both graphs at once' if r.get('parallel') else ''}, balanced "
                    f"{_g(g['balanced'])}, late {_g(100 * (g['late_fraction'] or 0))} %, "
                    f"steal {_g(g.get('steal_s'))} s"
                )
    return "\n".join(lines) + "\n\n" + _source(runs)


def _soak_glance(repo: Path | None) -> str:
    runs = load("soak", repo)
    control, recorder = [], {"sim": [], "rig": []}
    for run in runs:
        for graph in ("sim", "rig"):
            g = run["result"].get(graph) or {}
            for proc, growth in (g.get("rss_growth_mb") or {}).items():
                if growth is None:
                    continue
                (recorder[graph] if proc == "recorder" else control).append(growth)
    minutes = _span(r["result"]["duration_s"] / 60 for r in runs)
    return (
        f"{len(runs)} soak{'s' if len(runs) > 1 else ''} of {minutes} min: every control "
        f"process grows {_span(control, lambda x: f'{x:+.1f}')} MB, the recorder "
        f"{_span(recorder['sim'], lambda x: f'{x:+.1f}')} MB (sim graph) and "
        f"{_span(recorder['rig'], lambda x: f'{x:+.1f}')} MB (emulated rig); target 5 MB"
    )


def _bag_memory_table(repo: Path | None) -> str:
    runs = load("bag_memory", repo)
    rows = [
        (
            r["date"],
            r["result"]["minutes"],
            r["result"]["files"],
            r["result"]["messages_per_s"],
            f"{r['result']['rss_growth_mb']:+.2f}",
        )
        for r in runs
    ]
    header = ("run", "minutes of data", "files", "messages/s", "writer growth [MB]")
    return _table(header, rows) + "\n\n" + _source(runs)


def _headroom_merged(repo: Path | None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Every published headroom run's cases, their judged runs pooled per case."""
    runs = load("headroom", repo)
    merged: dict[str, Any] = {"cases": {}}
    for run in runs:
        for key, case in run["result"]["cases"].items():
            into = merged["cases"].setdefault(key, {"runs": [], "steal_phase_runs": []})
            into["runs"] += case["runs"]
            into["steal_phase_runs"] += case["steal_phase_runs"]
    for case in merged["cases"].values():
        case["met"] = f"{sum(not r['missed'] for r in case['runs'])} of {len(case['runs'])}"
    return merged, runs


def _headroom_table(repo: Path | None) -> str:
    from .headroom import markdown

    merged, runs = _headroom_merged(repo)
    return markdown(merged).rstrip() + "\n\n" + _source(runs)


def _headroom_glance(repo: Path | None) -> str:
    merged, _ = _headroom_merged(repo)

    def pick(graph: str, layout: str, load: str, key: str) -> list[Any]:
        case = merged["cases"].get(f"{graph} | {layout} | {load}", {"runs": []})
        return [r.get(key) for r in case["runs"]]

    cores = pick("sim", "container", "quiet", "cpu_cores")
    p99 = [v / 1e3 for v in pick("sim", "container", "quiet", "latency_p99_us") if v]
    late_sim = [
        100 * v for v in pick("sim", "container", "loaded", "late_fraction") if v is not None
    ]
    late_rig = [
        100 * v
        for v in pick("rig --emulate", "container", "loaded", "late_fraction")
        if v is not None
    ]
    met = {k: c["met"] for k, c in merged["cases"].items() if "container" in k}
    return (
        f"sim graph in the container {_span(cores, lambda x: f'{x:.2f}')} core, p99 "
        f"{_span(p99, lambda x: f'{x:.2f}')} ms (target 0.5); beside a CPU hog late "
        f"{_span(late_sim, lambda x: f'{x:.2f}')} % (sim), {_span(late_rig, lambda x: f'{x:.2f}')}"
        f" % (emulated rig); targets met: "
        + ", ".join(f"{k.replace(' | container | ', ' ')} {v}" for k, v in met.items())
    )


def _launch_runs_table(repo: Path | None, name: str) -> str:
    """``bench --only dds|rig``: every launched run."""
    runs = load(name, repo)
    rows = []
    for run in runs:
        for r in run["result"]["runs"]:
            cpu = r.get("cpu_percent") or {}
            rows.append(
                (
                    run["date"][:10],
                    _g(r["balanced"]),
                    r["settle_time_s"],
                    _g(100 * r["late_fraction"]) if r["late_fraction"] is not None else "-",
                    f"{_g(r['latency_p50_us'])} / {_g(r['latency_p99_us'])}",
                    r["min_control_topic_count"],
                    _g(r["steal_s"], 2),
                    " / ".join(f"{k} {v:.0f}" for k, v in sorted(cpu.items())),
                    "; ".join(r.get("off_time") or []) or "-",
                )
            )
    header = (
        "run",
        "balanced",
        "settle [s]",
        "late [%]",
        "latency p50 / p99 [us]",
        "fewest on a control topic",
        "steal [s]",
        "CPU per process [%]",
        "off time",
    )
    return _table(header, rows) + "\n\n" + _source(runs)


def _figures_table(repo: Path | None, name: str, keys: Sequence[tuple[str, str]]) -> str:
    """A bench part's scalar figures, the range over every run."""
    runs = load(name, repo)
    rows = [(label, _span(r["result"].get(key) for r in runs)) for key, label in keys]
    return _table(("figure", "value"), rows) + "\n\n" + _source(runs)


_LOCKSTEP_FIGURES = (
    ("pendulum_realtime_factor_best", "pendulum run, recorder on: real-time factor, best of 3"),
    ("pendulum_realtime_factor_no_recorder_best", "the same, summaries only: best of 3"),
    ("sweep_runs_per_s_per_worker", "robustness sweep, 40 runs on 2 workers: runs/s per worker"),
)
_CAN_FIGURES = (
    ("frames_per_s_one_core", "CAN driver: frames per second on one core"),
    ("cpu_share_at_rig_rate", "CAN driver: CPU share at the rig's frame rate"),
    ("rig_frame_rate_per_s", "the rig's frame rate [frames/s]"),
)

_CHAMBER_KEYS = ("cap_bulk_modulus_pa", "rod_bulk_modulus_pa", "cap_flow_gain", "rod_flow_gain")


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:+.2f} %"


def _commissioning_errors(repo: Path | None) -> str:
    """The identified b+-, Cc+- against the SIL plant's truth, every run of the study."""
    runs = load("commissioning", repo)
    rows = []
    for case in ("configured", "perturbed"):
        last = runs[-1]["result"][case]
        for seed, errors in last["errors_by_seed"].items():
            rows.append(
                (
                    f"{case}, lockstep, sensor-noise seed {seed}",
                    *(_pct(errors.get(k)) for k in _CHAMBER_KEYS),
                )
            )
        for run in runs:
            rig = run["result"][case].get("rig_errors")
            if rig is not None:
                rows.append(
                    (
                        f"{case}, emulated CAN rig, real time ({run['date'][:10]})",
                        *(_pct(rig.get(k)) for k in _CHAMBER_KEYS),
                    )
                )
    return _table(("", "b+", "b-", "Cc+", "Cc-"), rows) + "\n\n" + _source(runs)


def _commissioning_factor(repo: Path | None) -> str:
    """Eq. (8) in the study: u1, and u3 against Table II, the identified chambers and the
    overlay's re-identification; on the emulated rig every run."""
    runs = load("commissioning", repo)
    rows = []
    for case in ("configured", "perturbed"):
        c = runs[-1]["result"][case]
        rows.append(
            (
                f"{case}, lockstep",
                _g(c.get("u1_against_identified"), 4),
                _g(c.get("u3_against_table2"), 4),
                _g(c.get("u3_against_identified"), 4),
                _g(c.get("u3_reidentified_with_overlay"), 4),
            )
        )
        for run in runs:
            r = run["result"][case]
            if "rig_u1_against_identified" in r:
                rows.append(
                    (
                        f"{case}, emulated CAN rig ({run['date'][:10]})",
                        _g(r["rig_u1_against_identified"], 4),
                        "-",
                        _g(r["rig_u3_against_identified"], 4),
                        "-",
                    )
                )
    header = (
        "",
        "u1 [s]",
        "u3 against Table II",
        "u3 against the identified b, Cc",
        "u3 of a chirp with the overlay",
    )
    return _table(header, rows) + "\n\n" + _source(runs)


def _commissioning_pendulum(repo: Path | None) -> str:
    runs = load("commissioning", repo)
    rows = []
    for case in ("configured", "perturbed"):
        for on, key in (("Table II", "pendulum_table2"), ("overlay", "pendulum_overlay")):
            p = runs[-1]["result"][case][key]
            piston = p.get("max_abs_piston_m")
            rows.append(
                (
                    case,
                    on,
                    p["balanced"],
                    p["settle_time_s"],
                    p["oscillations"],
                    _g(None if piston is None else 1e3 * piston),
                )
            )
    header = ("plant", "servo on", "balanced", "settle [s]", "oscillations", "max piston [mm]")
    return _table(header, rows) + "\n\n" + _source(runs[-1:])


def _commissioning_glance(repo: Path | None) -> str:
    runs = load("commissioning", repo)
    b, cc, rig_dev, u1_dev = [], [], [], []
    for run in runs:
        for case in ("configured", "perturbed"):
            c = run["result"][case]
            for errors in c["errors_by_seed"].values():
                b += [abs(errors[k]) for k in _CHAMBER_KEYS[:2] if k in errors]
                cc += [abs(errors[k]) for k in _CHAMBER_KEYS[2:] if k in errors]
            if "rig_errors" in c:
                rig_dev += [abs(c["rig_errors"][k] - c["errors"][k]) for k in c["rig_errors"]]
                u1_dev.append(abs(c["rig_u1_against_identified"] / c["u1_against_identified"] - 1))
    seeds = len(runs[-1]["result"]["configured"]["errors_by_seed"])
    line = (
        f"b+- within {100 * max(b):.1f} %, Cc+- within {100 * max(cc):.1f} % of the SIL's "
        f"truth (lockstep, {seeds} sensor-noise seeds, configured and perturbed plant)"
    )
    if rig_dev:
        line += (
            f"; on the emulated CAN rig in real time b and Cc within {100 * max(rig_dev):.2f}"
            f" points and u1 within {100 * max(u1_dev):.1f} % of lockstep ({len(runs)} run"
            f"{'s' if len(runs) > 1 else ''})"
        )
    return line


_IDENTIFY = (
    ("identify", "calibrated plant, 1 kHz"),
    ("identify_10khz", "calibrated plant, 10 kHz"),
    ("identify_steady_friction", "steady hose friction only"),
    ("identify_flow_gain_1", "flow gain scale 1.0"),
)


def _identify_table(repo: Path | None) -> str:
    """The built-in chirp's fit against Table II: the calibrated plant at 1 kHz and 10 kHz,
    and without each of the two calibrated values."""
    rows = []
    sources = []
    for name, label in _IDENTIFY:
        runs = load(name, repo)
        sources.append(_source(runs))
        r = runs[-1]["result"]
        t2 = r["table2"]
        cells = []
        for key in ("u1", "u2", "u3"):
            if key == "u2" and r[key] <= 1.001e-4:
                cells.append(f"{_g(r[key])} (lower bound: not resolved)")
            else:
                cells.append(f"{_g(r[key])} ({100 * (r[key] / t2[key] - 1):+.1f} %)")
        rows.append((label, *cells, _g(r["leak_rate_1_s"])))
    t2 = load("identify", repo)[-1]["result"]["table2"]
    rows.insert(0, ("Table II", _g(t2["u1"]), _g(t2["u2"]), _g(t2["u3"]), "-"))
    body = _table(("", "u1 [s]", "u2", "u3", "leak rate [1/s]"), rows)
    return body + "\n\n" + "\n".join(sources)


def _sweep_bench(repo: Path | None) -> str:
    """The shipped robustness spec on local processes and through Dask (``--only sweep``)."""
    runs = load("sweep", repo)
    rows = [
        (
            r["date"][:10],
            r["result"]["local_runs"],
            _g(r["result"]["local_wall_s"], 4),
            _g(r["result"]["dask_wall_s"], 4),
            r["result"]["run_ids_in_both"],
            r["result"]["identical_metrics"],
        )
        for r in runs
    ]
    header = (
        "run",
        "runs",
        "2 local processes [s]",
        "Dask, 2 workers [s]",
        "run ids in both",
        "identical metrics",
    )
    return _table(header, rows) + "\n\n" + _source(runs)


def _batch_bench(repo: Path | None) -> str:
    """The shipped robustness spec as node graphs and batched (``--only batch``), and the
    plant's tick alone (``--only plant``) when published."""
    runs = load("batch", repo)
    try:
        plant = load("plant", repo)
    except FileNotFoundError:
        plant = []
    rows = [
        (
            r["date"][:10],
            r["result"]["runs"],
            _g(r["result"]["graph_wall_s"], 4),
            f"{r['result']['batch']}: {_g(r['result']['batched_wall_s'], 4)}",
            _g(r["result"]["speedup"], 3),
            _g(r["result"]["batched_us_per_run_tick"], 3),
            r["result"]["identical_metrics"],
            r["result"]["identical_balanced"],
        )
        for r in runs
    ]
    header = (
        "run",
        "runs",
        "node graphs [s]",
        "batched (runs per batch: s)",
        "speed-up",
        "batched [us per run and tick]",
        "identical metrics",
        "identical balanced",
    )
    text = _table(header, rows) + "\n\n" + _source(runs)
    if plant:
        p = plant[-1]["result"]
        text += (
            f"\n\nThe plant's compiled tick alone (`dynamics.rk4_tick`, {p['substeps']} RK4 "
            f"substeps of {p['states']} states): {_span(r['result']['rk4_tick_us'] for r in plant)}"
            " us a call, best of 5 x 5000. " + _source(plant)
        )
    return text


def _sensitivity_table(repo: Path | None) -> str:
    """Sobol' indices of the balanced flag per servo, the newest run (``hydro
    sensitivity``): each parameter's total and first-order index, ranked by the total."""
    runs = load("sensitivity", repo)
    res = runs[-1]["result"]
    names = res["parameters"]
    servos = list(res["servos"])
    header = ["parameter", *(f"{s}: ST / S1 (+-95 %)" for s in servos)]

    def one(servo: str, p: str) -> str:
        idx = res["servos"][servo]["balanced"]
        if "constant" in idx:
            return "constant"
        v = idx[p]
        return f"{v['ST']:.2f}+-{v['ST_conf']:.2f} / {v['S1']:.2f}+-{v['S1_conf']:.2f}"

    first = res["servos"][servos[0]]["balanced"]
    order = sorted(names, key=lambda p: -first[p]["ST"]) if "constant" not in first else names
    rows = [(p.split(".", 1)[1], *(one(s, p) for s in servos)) for p in order]
    note = f"N = {res['n']}: {res['runs_per_servo']} runs per servo, {res['wall_s']:.0f} s"
    return _table(header, rows) + f"\n\n{note}. " + _source(runs)


def _tune_table(repo: Path | None) -> str:
    """``hydro tune`` per servo, the newest run of each: the gains and both fractions."""

    def _share(x: float) -> str:
        return f"{100 * x:.1f} %"

    blocks = []
    for servo in ("proposed", "proposed_i"):
        try:
            runs = load(f"tune_{servo}", repo)
        except FileNotFoundError:
            continue
        r = runs[-1]["result"]
        gains = ", ".join(
            f"{k} {r['configured'][k]:.4g} -> {r['tuned'][k]:.4g}" for k in r["gains"]
        )
        blocks.append(
            (
                servo,
                gains,
                f"{_share(r['train_balanced_configured'])} -> {_share(r['train_balanced_tuned'])}",
                f"{_share(r['held_out_balanced_configured'])} -> "
                f"{_share(r['held_out_balanced_tuned'])}",
                f"{100 * r['step_error_rel_configured']:.3f} % -> "
                f"{100 * r['step_error_rel_tuned']:.3f} %",
                f"{1e3 * r['step_rise_time_s_configured']:.0f} -> "
                f"{1e3 * r['step_rise_time_s_tuned']:.0f}",
                f"{r['evaluations']} / {r['wall_s']:.0f} s",
                _source(runs),
            )
        )
    header = ("servo", "gains (configured -> tuned)", "balanced, training plants",
              "balanced, held-out plants", "500 N step: error after 1 s",
              "step rise [ms]", "candidates / time")  # fmt: skip
    return _table(header, [b[:-1] for b in blocks]) + "\n\n" + " ".join(b[-1] for b in blocks)


def _transports_table(repo: Path | None) -> str:
    """The sim graph on hydro's DDS transport and on rclpy, alternating (``--only
    transports``), every run."""
    runs = load("transports", repo)
    rows = []
    for run in runs:
        res = run["result"]
        if "skipped" in res:
            continue
        for transport in ("dds", "rclpy"):
            for i, r in enumerate(res[transport]["runs"]):
                cpu = r.get("cpu_percent") or {}
                rows.append(
                    (
                        transport,
                        f"{run['date'][:10]} #{i + 1}",
                        _g(r["balanced"]),
                        _g(100 * r["late_fraction"]) if r["late_fraction"] is not None else "-",
                        f"{_g(r['latency_p50_us'])} / {_g(r['latency_p99_us'])}",
                        r["min_control_topic_count"],
                        _g(r["steal_s"], 2),
                        " / ".join(f"{k} {v:.0f}" for k, v in sorted(cpu.items())),
                    )
                )
    header = (
        "transport",
        "run",
        "balanced",
        "late [%]",
        "latency p50 / p99 [us]",
        "fewest on a control topic",
        "steal [s]",
        "CPU per process [%]",
    )
    return _table(header, rows) + "\n\n" + _source(runs)


def _view_table(repo: Path | None) -> str:
    """``hydro launch sim`` without and with ``--view`` and a client, alternately."""
    runs = load("view", repo)
    rows = []
    for run in runs:
        res = run["result"]
        for side in ("without", "with"):
            for r in res[side]:
                rows.append(
                    (
                        side,
                        run["date"][:10],
                        _g(100 * r["late_fraction"]) if r["late_fraction"] is not None else "-",
                        _g(r["latency_p99_us"]),
                        _g(r.get("view_messages_received")),
                    )
                )
    header = ("viewer", "run", "late [%]", "latency p99 [us]", "messages the client got")
    return _table(header, rows) + "\n\n" + _source(runs)


#: view name -> renderer (``repo`` -> markdown)
VIEWS: dict[str, Callable[[Path | None], str]] = {
    "faults.table": faults_table,
    "faults_rig.table": _faults_rig_table,
    "results.comparison": lambda repo: _results(repo, "comparison"),
    "results.k_theta": lambda repo: _results(repo, "k_theta"),
    "results.delay_margin": lambda repo: _results(repo, "delay_margin"),
    "robustness.servos": lambda repo: _sweep_servos(repo, "robustness"),
    "robustness.thirds": lambda repo: _sweep_thirds(repo, "robustness"),
    "paper_law.servos": lambda repo: _sweep_servos(repo, "paper_law"),
    "soak.table": _soak_table,
    "bag_memory.table": _bag_memory_table,
    "headroom.table": _headroom_table,
    "dds.runs": lambda repo: _launch_runs_table(repo, "dds"),
    "rig.runs": lambda repo: _launch_runs_table(repo, "rig"),
    "lockstep.figures": lambda repo: _figures_table(repo, "lockstep", _LOCKSTEP_FIGURES),
    "can.figures": lambda repo: _figures_table(repo, "can", _CAN_FIGURES),
    "identify.table": _identify_table,
    "sweep.bench": _sweep_bench,
    "batch.bench": _batch_bench,
    "sensitivity.balanced": _sensitivity_table,
    "tune.table": _tune_table,
    "transports.runs": _transports_table,
    "view.runs": _view_table,
    "commissioning.errors": _commissioning_errors,
    "commissioning.factor": _commissioning_factor,
    "commissioning.pendulum": _commissioning_pendulum,
}


def _robustness_glance(repo: Path | None) -> str:
    runs = load("robustness", repo)
    share: dict[str, list[float]] = {}
    for run in runs:
        for t in run["result"]["servos"]:
            share.setdefault(t["servo"], []).append(100 * t["balanced_fraction"])
    n = runs[-1]["result"]["runs"] // max(1, len(share))
    parts = [f"{servo} {_span(v, lambda x: f'{x:.1f}')} %" for servo, v in share.items()]
    law = load("paper_law", repo)[-1]["result"]
    kept = sum(round(t["balanced_fraction"] * t["runs"]) for t in law["servos"])
    return (
        f"over {n} uncertain plants the share balanced is {', '.join(parts)}; the paper's "
        f"law `F^d = K_theta theta` balances {kept} of {law['runs']} mechanisms"
    )


#: README's "Results at a glance": (label, docs page, line renderer)
GLANCE: tuple[tuple[str, str, Callable[[Path | None], str]], ...] = (
    ("Faults", "docs/safety.md", _faults_glance),
    ("Soak", "docs/safety.md", _soak_glance),
    ("Commissioning", "docs/commissioning.md", _commissioning_glance),
    ("Real time", "docs/realtime.md", _headroom_glance),
    ("Robustness", "docs/robustness.md", _robustness_glance),
)


def glance(repo: Path | None = None) -> str:
    """README's "Results at a glance": a line per study whose data is published, each from
    its data (none published: :class:`FileNotFoundError`)."""
    lines, missing = [], []
    for label, page, fn in GLANCE:
        try:
            lines.append(f"* {label} ([{page}]({page})): {fn(repo)}.")
        except FileNotFoundError as exc:
            missing.append(str(exc))
    if not lines:
        raise FileNotFoundError("; ".join(missing))
    return "\n".join(lines)


VIEWS["readme.glance"] = glance


def render_text(text: str, repo: Path | None = None, missing: list[str] | None = None) -> str:
    """``text`` with every data block rendered anew; a block whose data is not published
    yet stays as it is (``missing`` gets ``"view: why"``)."""

    def one(m: re.Match[str]) -> str:
        view = m.group("view")
        if view not in VIEWS:
            raise KeyError(f"unknown data view {view!r}: one of {sorted(VIEWS)}")
        try:
            body = VIEWS[view](repo)
        except FileNotFoundError as exc:
            if missing is not None:
                missing.append(f"{view}: {exc}")
            return m.group(0)
        return m.group(1) + body.rstrip() + "\n" + m.group(4)

    return _BLOCK.sub(one, text)


def _pages(repo: Path) -> list[Path]:
    return [repo / "README.md", *sorted((repo / "docs").glob("*.md"))]


def check(repo: Path | None = None, missing: list[str] | None = None) -> list[str]:
    """Every data block that differs from what its data renders, as ``page: view``; the
    blocks whose data is not published yet go to ``missing`` (``page: view: why``)."""
    root = _repo(repo)
    stale = []
    for page in _pages(root):
        text = page.read_text()
        for m in _BLOCK.finditer(text):
            lacking: list[str] = []
            again = render_text(m.group(0), root, lacking)
            where = f"{page.relative_to(root)}: {m.group('view')}"
            if lacking and missing is not None:
                missing.append(f"{page.relative_to(root)}: {lacking[0]}")
            elif again != m.group(0):
                stale.append(where)
    return stale


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hydro_bringup.docs_data publish|render|check``."""
    parser = argparse.ArgumentParser(
        prog=f"python -m {__name__}",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("publish", help="add a command's JSON output to docs/data/NAME.json")
    p.add_argument("name")
    p.add_argument("source", type=Path)
    p.add_argument("--command", required=True, help="the command line that wrote SOURCE")
    p.add_argument("--extract", default=None, help="only this top-level key of SOURCE")
    p.add_argument("--replace", action="store_true", help="as the only run (drop the others)")
    r = sub.add_parser("run", help="run the sources' commands, publish and render")
    r.add_argument("names", nargs="*", help=f"the data to make (default all: {sorted(SOURCES)})")
    r.add_argument("--out", type=Path, default=Path("runs/docs-data"), help="where they run")
    sub.add_parser("render", help="rewrite every data block of README.md and docs/*.md")
    sub.add_parser("check", help="exit 1 if a data block differs from its data")
    args = parser.parse_args(argv)
    if args.what == "publish":
        path = publish(args.name, args.source, args.command, None, args.replace, args.extract)
        print(f"published {args.source} as a run of {path}")
        return 0
    root = _repo()
    if args.what == "run":
        run_sources(args.names or list(SOURCES), args.out, root)
    missing: list[str] = []
    if args.what in ("run", "render"):
        for page in _pages(root):
            text = page.read_text()
            new = render_text(text, root, missing)
            if new != text:
                page.write_text(new)
                print(f"rendered {page.relative_to(root)}")
        for line in missing:
            print(f"not rendered, nothing published yet: {line}")
        return 0
    stale = check(root, missing)
    for line in missing:
        print(f"not from data yet (nothing published): {line}")
    for line in stale:
        print(f"differs from docs/data: {line}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
