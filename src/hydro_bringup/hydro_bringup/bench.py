"""``make bench``: speed figures, each a ratio or a best-of-N on this machine.

* lockstep: real-time factor of the 10 s pendulum run with the recorder and with summaries
  only (best of 3 each), and a 40-run robustness sweep: runs per second per worker
* can: the CAN driver's frames per second on one core, and its CPU share at the rig's rate
* dds: ``hydro launch sim --duration 10`` three times (latency, late fraction, counts)
* rig: ``hydro launch rig --emulate --duration 10`` five times (the CAN path in real time)
* bag-memory: the bag writer alone, 30 min of the recorder's topics as fast as it goes, its
  resident memory each minute
* soak: the DDS sim graph and the emulated rig for 30 min each, resident memory of every
  process at start and end
* view: ``hydro launch sim`` without and with ``--view`` (a Foxglove client subscribed to
  every channel), alternately in one run: what the viewer costs the control loop
* estop: the operator's e-stop from the resident ``hydro operator`` beside a CPU hog, 20
  runs on the emulated rig: the key to Enable = 0 on the bus (p50, p99)
* cli: ``hydro --help``, ``hydro sim --help`` and ``hydro estop --help`` from a fresh
  interpreter, median and max of 5 each, beside the bare interpreter's start
* commissioning: identification from experiment bags against the SIL plant's truth, configured
  and perturbed plant, lockstep and emulated CAN rig in real time (docs/commissioning.md)
* headroom: ``hydro launch sim`` and ``rig --emulate``, one process per node and in the
  container, quiet and beside a CPU hog, 3 judged runs each (runs in a steal phase rerun)
* sweep: the shipped robustness spec in full on two local processes, then through a Dask
  scheduler and two workers on 127.0.0.1: wall time of each, identical metrics per run id
* transports: ``hydro launch sim --transport dds|rclpy`` alternately, three runs each, in one
  bench run (needs ROS 2 at /opt/ros/jazzy; it is sourced for the runs)

Each launched run records the hypervisor's steal time during it: on a shared VM it is the
best single predictor of a bad run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from .bench_runs import launch_runs

__all__ = [
    "bench_bag_memory",
    "bench_cli",
    "bench_dds",
    "bench_lockstep",
    "bench_rig",
    "bench_soak",
    "bench_transports",
    "main",
]


def bench_lockstep(out: Path, repeats: int = 3, duration_s: float = 10.0) -> dict[str, Any]:
    """Best-of-``repeats`` real-time factor of the pendulum run with the recorder and with
    summaries only (the sweep's mode), alternately in one run; and a 40-run sweep of the
    shipped robustness spec on 2 workers: runs per second per worker."""
    from .experiments.runs import run_pendulum
    from .experiments.sweep import load_spec, run_sweep
    from .setups import find_config

    rtf, rtf_mem = [], []
    for i in range(repeats):
        d = out / f"lockstep_{i}"
        shutil.rmtree(d, ignore_errors=True)
        rtf.append(run_pendulum(d, duration_s=duration_s).summary["realtime_factor"])
        mem = run_pendulum(None, duration_s=duration_s, record=False)
        rtf_mem.append(mem.summary["realtime_factor"])
    sweep_dir = out / "lockstep_sweep"
    shutil.rmtree(sweep_dir, ignore_errors=True)
    spec = load_spec(find_config("sweeps/robustness.yaml"))
    sw = run_sweep(spec, sweep_dir, workers=2, limit=40)
    return {
        "pendulum_realtime_factor_best": max(rtf),
        "pendulum_realtime_factor_all": rtf,
        "pendulum_realtime_factor_no_recorder_best": max(rtf_mem),
        "pendulum_realtime_factor_no_recorder_all": rtf_mem,
        "sweep_runs_per_s_per_worker": sw["runs_per_s"] / 2,
        "sweep_runs": sw["ran"],
        "duration_s": duration_s,
    }


def bench_sweep(out: Path, workers: int = 2) -> dict[str, Any]:
    """The shipped robustness spec in full, on ``workers`` local processes and again through a
    Dask scheduler and ``workers`` Dask workers started on 127.0.0.1: wall time of each, and
    whether both give the same metrics for the same run ids."""
    from .experiments.dask_cluster import local_dask_cluster
    from .experiments.sweep import load_rows, load_spec, rows_agree, run_sweep
    from .setups import find_config

    spec = load_spec(find_config("sweeps/robustness.yaml"))
    res: dict[str, Any] = {"spec": spec.name}
    dirs = {"local": out / "sweep_local", "dask": out / "sweep_dask"}
    for d in dirs.values():
        shutil.rmtree(d, ignore_errors=True)
    print(f"sweep {spec.name}: {workers} local processes", flush=True)
    local = run_sweep(spec, dirs["local"], workers=workers)
    with local_dask_cluster(workers) as addr:
        print(f"sweep {spec.name}: Dask scheduler {addr}, {workers} workers", flush=True)
        dask = run_sweep(spec, dirs["dask"], scheduler=addr)
    for name, r in (("local", local), ("dask", dask)):
        res[f"{name}_runs"] = r["ran"]
        res[f"{name}_failed"] = r["failed"]
        res[f"{name}_wall_s"] = r["wall_s"]
    agree = rows_agree(load_rows(dirs["local"]), load_rows(dirs["dask"]))
    res["run_ids_in_both"] = agree["common"]
    res["identical_metrics"] = agree["identical"]
    res["differing_run_ids"] = agree["differing"][:20]
    return res


def bench_batch(
    out: Path, workers: int = 2, batch: int = 50, limit: int | None = None
) -> dict[str, Any]:
    """The shipped robustness spec on ``workers`` local processes twice: every run as its
    node graph in lockstep, then in batches of ``batch`` runs (:mod:`.experiments.batch`);
    wall time of each, the ratio, and whether every run id has the same metrics (its
    ``balanced`` flag among them). ``limit``: the first runs of the plan only."""
    from .experiments.sweep import load_rows, load_spec, rows_agree, run_sweep
    from .setups import find_config, load_setup

    spec = load_spec(find_config("sweeps/robustness.yaml"))
    dirs = {"graph": out / "batch_graph", "batched": out / "batch_batched"}
    for d in dirs.values():
        shutil.rmtree(d, ignore_errors=True)
    print(f"sweep {spec.name}: every run its node graph, {workers} processes", flush=True)
    graph = run_sweep(spec, dirs["graph"], workers=workers, limit=limit)
    print(f"sweep {spec.name}: batches of {batch} runs, {workers} processes", flush=True)
    batched = run_sweep(spec, dirs["batched"], workers=workers, limit=limit, batch=batch)
    rows = {name: {r["run_id"]: r for r in load_rows(d)} for name, d in dirs.items()}
    agree = rows_agree(list(rows["graph"].values()), list(rows["batched"].values()))
    common = sorted(rows["graph"].keys() & rows["batched"].keys())
    ticks = round(spec.duration_s * load_setup(None).rate_hz)
    return {
        "spec": spec.name,
        "runs": graph["ran"],
        "workers": workers,
        "batch": batch,
        "graph_wall_s": graph["wall_s"],
        "batched_wall_s": batched["wall_s"],
        "speedup": graph["wall_s"] / batched["wall_s"],
        "batched_us_per_run_tick": batched["wall_s"]
        * workers
        / max(1, batched["ran"])
        / ticks
        * 1e6,
        "graph_failed": graph["failed"],
        "batched_failed": batched["failed"],
        "run_ids_in_both": agree["common"],
        "identical_metrics": agree["identical"],
        "identical_balanced": sum(
            rows["graph"][k]["balanced"] == rows["batched"][k]["balanced"] for k in common
        ),
        "differing_run_ids": agree["differing"][:20],
    }


def bench_plant(out: Path, calls: int = 5000, repeats: int = 5) -> dict[str, Any]:
    """The SIL plant's compiled tick alone (``dynamics.rk4_tick``, the configured plant, a
    moving spool): best of ``repeats`` x ``calls`` [us per call] - the floor of a batched
    run's cost per run and tick."""
    del out
    from hydro_plant_sim import dynamics

    from .setups import NODE_CLASSES, load_setup

    plant = NODE_CLASSES["plant_sim"](load_setup(None).values["plant_sim"]).plant
    x = plant.x.copy()
    x[0] = 1e-4
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            dynamics.rk4_tick(x, 1e-4, plant.prm, False, plant.tick_s, plant.params.substeps)
        best = min(best, (time.perf_counter() - t0) / calls)
    return {
        "rk4_tick_us": best * 1e6,
        "substeps": plant.params.substeps,
        "states": int(x.size),
        "hose_segments": plant.n_seg,
    }


def bench_can(out: Path, ticks: int = 10_000) -> dict[str, Any]:
    """CAN driver throughput: CPU time of its cycles at the rig's frame pattern.

    The driver (the CANopen master) against the emulated rig's devices on python-can's
    virtual bus, in lockstep; after bring-up, per 1 ms cycle the devices send three TPDOs
    and the driver one setpoint PDO (and its heartbeat every 10 ms). Only the driver's tick
    and its command callback are measured with ``time.process_time`` (the devices and the
    command source are not counted).
    """
    import uuid

    from hydro_runtime import topics as T
    from hydro_runtime.lockstep import LockstepGraph
    from hydro_runtime.node import Node
    from hydro_runtime.valve_command import valve_command

    from .setups import NODE_CLASSES, load_setup

    channel = f"bench-{uuid.uuid4().hex[:8]}"
    bus = {"can_interface": "virtual", "can_channel": channel}
    setup = load_setup(
        None,
        {
            "rig_emulator": {**bus, "lock_piston": True},
            "can_driver": {**bus, "rx_thread": False, "arm_on_start": True},
        },
    )
    emu = NODE_CLASSES["rig_emulator"](setup.values["rig_emulator"])
    drv = NODE_CLASSES["can_driver"](setup.values["can_driver"])
    cpu = [0.0]

    def timed(fn: Any) -> Any:
        def wrapper(*args: Any) -> Any:
            t0 = time.process_time()
            try:
                return fn(*args)
            finally:
                cpu[0] += time.process_time() - t0

        return wrapper

    class _Commands(Node):
        NAME = "bench_commands"
        SPECS = ()

        def setup(self, ctx: Any) -> None:
            self._pub = ctx.publisher(T.VALVE_COMMAND)

        def tick(self) -> None:
            self._pub.publish(valve_command(self.ctx.now_ns(), 2e-5))

    drv._on_command = timed(drv._on_command)  # type: ignore[method-assign]
    graph = LockstepGraph([emu, drv, _Commands({"rate_hz": 1000.0})])
    graph.run(0.5)  # bring-up: boot-up, SDO configuration, NMT start, arming
    if not drv.armed:
        graph.shutdown()
        raise RuntimeError("bench can: the driver did not arm on the emulated rig")
    before = {k: drv.stats[k] for k in ("pdos_rx", "frames_rx", "frames_tx", "samples")}
    cpu[0] = 0.0
    drv.tick = timed(drv.tick)  # type: ignore[method-assign]
    graph.run(ticks * 1e-3)
    graph.shutdown()
    diff = {k: drv.stats[k] - v for k, v in before.items()}
    handled = diff["pdos_rx"] + diff["frames_rx"] + diff["frames_tx"]
    return {
        "frames_handled": handled,
        "frames_per_s_one_core": handled / cpu[0],
        "cpu_share_at_rig_rate": cpu[0] / (ticks * 1e-3),
        "rig_frame_rate_per_s": handled / (ticks * 1e-3),
        "samples_published": diff["samples"],
        "topic_names": [T.CAP_PRESSURE.name, T.ROD_PRESSURE.name, T.JOINT_STATES.name],
    }


def bench_dds(out: Path, repeats: int = 3, duration_s: float = 10.0) -> dict[str, Any]:
    """``hydro launch sim`` for ``duration_s``, ``repeats`` times: latency, late fraction,
    message counts."""
    return launch_runs(out, ["sim"], "dds", repeats, duration_s)


def bench_view(out: Path, pairs: int = 3, duration_s: float = 10.0) -> dict[str, Any]:
    """``hydro launch sim`` without and with ``--view`` (a Foxglove client subscribed to
    every channel), alternately, ``pairs`` times in one bench run: what the viewer costs the
    control loop (late fraction, p99 latency; medians and the paired differences)."""
    import statistics
    import threading

    from .launcher import free_port

    res: dict[str, Any] = {"without": [], "with": []}
    for i in range(pairs):
        res["without"] += launch_runs(out, ["sim"], f"view_off_{i}", 1, duration_s)["runs"]
        port = free_port()
        stop = threading.Event()
        counter = {"messages": 0}
        client = threading.Thread(target=_drain_view, args=(port, stop, counter), daemon=True)
        client.start()
        on = launch_runs(out, ["sim", "--view", "--view-port", str(port)], f"view_on_{i}", 1,
                           duration_s)["runs"][0]  # fmt: skip
        stop.set()
        client.join(timeout=10)
        on["view_messages_received"] = counter["messages"]
        res["with"].append(on)

    def med(runs: list[dict[str, Any]], key: str) -> float | None:
        vals = [r[key] for r in runs if r.get(key) is not None]
        return statistics.median(vals) if vals else None

    for side in ("without", "with"):
        res[f"{side}_late_fraction_median"] = med(res[side], "late_fraction")
        res[f"{side}_latency_p99_us_median"] = med(res[side], "latency_p99_us")
    diffs = [
        (b["late_fraction"] - a["late_fraction"], b["latency_p99_us"] - a["latency_p99_us"])
        for a, b in zip(res["without"], res["with"], strict=True)
        if None not in (a["late_fraction"], b["late_fraction"], a["latency_p99_us"],
                        b["latency_p99_us"])
    ]  # fmt: skip
    if diffs:
        res["late_fraction_cost_median"] = statistics.median(d[0] for d in diffs)
        res["latency_p99_cost_us_median"] = statistics.median(d[1] for d in diffs)
    return res


def bench_estop(
    out: Path, tries: int = 20, hog: bool = True, fault: str = "operator e-stop"
) -> dict[str, Any]:
    """The operator's e-stop beside a CPU hog (a busy Python loop at normal priority; ``hog``
    False: without), ``tries`` runs of the emulated rig's real-time campaign: ``operator
    e-stop`` (the resident ``hydro operator``: from the key) or ``hydro estop`` (the command:
    from its write) to the driver's setpoint PDOs with Enable = 0 (or the safe setpoint) on
    the bus; beside it the key or the command's start to the write."""
    import subprocess

    import numpy as np

    from .experiments.faults_rig import ESTOP_WITHIN_MS, is_judged, run_rig_faults

    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if hog else None
    try:
        rows = run_rig_faults(out / "estop", runs=tries, only=(fault,))
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    judged = [r for r in rows if is_judged(r.note)]
    safe = sorted(r.to_safe_ms for r in judged if r.to_safe_ms is not None)
    start = sorted(r.command_to_write_ms for r in rows if r.command_to_write_ms is not None)

    def q(vals: list[float], frac: float) -> float | None:
        return float(np.quantile(vals, frac)) if vals else None

    return {
        "fault": fault,
        "tries": tries,
        "cpu_hog": hog,
        "judged": len(judged),
        "not_judged": [r.note for r in rows if not is_judged(r.note)],
        "limit_ms": ESTOP_WITHIN_MS,
        "to_disabled_ms_p50": q(safe, 0.5),
        "to_disabled_ms_p99": q(safe, 0.99),
        "to_disabled_ms_max": max(safe, default=None),
        "passed": sum(r.passed for r in rows),
        "command_to_write_ms_p50": q(start, 0.5),
        "command_to_write_ms_p99": q(start, 0.99),
    }


def _drain_view(port: int, stop: Any, counter: dict[str, int]) -> None:
    """A Foxglove client (foxglove.websocket.v1) subscribed to every channel, counting."""
    from websockets.sync.client import connect

    end = time.monotonic() + 120
    while not stop.is_set() and time.monotonic() < end:
        try:
            ws = connect(
                f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"]
            ).__enter__()
            break
        except OSError:
            time.sleep(0.2)
    else:
        return
    subscribed = False
    with ws:
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:
                return
            if isinstance(frame, bytes):
                counter["messages"] += 1
            elif not subscribed:
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    subs = [{"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    subscribed = True


def bench_cli(out: Path, repeats: int = 5) -> dict[str, Any]:
    """Wall time of the CLI answering ``--help`` (a new process each time) [s]."""
    import statistics
    import subprocess

    del out
    hydro = str(Path(sys.executable).with_name("hydro"))
    cases = {
        "python": [sys.executable, "-c", "pass"],
        "help": [hydro, "--help"],
        "sim_help": [hydro, "sim", "--help"],
        "estop_help": [hydro, "estop", "--help"],
    }
    res: dict[str, Any] = {}
    for name, argv in cases.items():
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(argv, stdout=subprocess.DEVNULL, check=True)
            times.append(time.perf_counter() - t0)
        res[f"{name}_median_s"] = statistics.median(times)
        res[f"{name}_max_s"] = max(times)
    return res


def bench_rig(out: Path, repeats: int = 5, duration_s: float = 10.0) -> dict[str, Any]:
    """``hydro launch rig --emulate``: the CAN path in real time (socketcand over TCP)."""
    return launch_runs(out, ["rig", "--emulate"], "rig", repeats, duration_s)


ROS_SETUP = Path("/opt/ros/jazzy/setup.bash")
SOAK_DOMAIN_ID = 42


def _ros_env() -> dict[str, str] | None:
    """This environment with ROS 2 sourced (``None`` where it is not installed)."""
    import subprocess

    if not ROS_SETUP.is_file():
        return None
    out = subprocess.run(
        ["bash", "-c", f"source {ROS_SETUP} && env -0"], capture_output=True, check=True
    ).stdout
    env = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")
    return env


def bench_transports(out: Path, repeats: int = 3, duration_s: float = 10.0) -> dict[str, Any]:
    """The sim graph on hydro's DDS transport and on rclpy, alternating in one bench run
    (so both see the same machine phase)."""
    env = _ros_env()
    if env is None:
        return {"skipped": f"ROS 2 not installed ({ROS_SETUP} missing)"}
    res: dict[str, Any] = {"dds": {"runs": []}, "rclpy": {"runs": []}}
    for i in range(repeats):
        for transport in ("dds", "rclpy"):
            one = launch_runs(
                out,
                ["sim", "--transport", transport],
                f"transport_{transport}_{i}",
                1,
                duration_s,
                env,
            )
            res[transport]["runs"].extend(one["runs"])
    for transport in ("dds", "rclpy"):
        runs = res[transport]["runs"]
        res[transport]["balanced"] = sum(bool(r["balanced"]) for r in runs)
    return res


def bench_soak(
    out: Path,
    duration_s: float = 1800.0,
    parallel: bool = False,
    only: Sequence[str] = ("sim", "rig"),
) -> dict[str, Any]:
    """Long runs: the DDS sim graph and the emulated rig for ``duration_s`` each; each
    process's resident memory once the graph runs and at the end (bounded memory).

    ``parallel``: both graphs at once, each in a DDS domain of its own (half the wall time;
    the timing figures then say little, the memory figures as much)."""
    from concurrent.futures import ThreadPoolExecutor

    graphs = [g for g in (("sim", ["sim"]), ("rig", ["rig", "--emulate"])) if g[0] in only]

    def one(i: int, name: str, target: list[str]) -> dict[str, Any]:
        # a DDS domain of its own: a long run must not meet other graphs on the machine
        env = dict(os.environ, ROS_DOMAIN_ID=str(SOAK_DOMAIN_ID + i))
        run = launch_runs(out, target, f"soak_{name}", 1, duration_s, env)["runs"][0]
        rss = run.get("rss_mb") or {}
        trace = run.get("rss_trace_mb") or {}
        return {
            "balanced": run["balanced"],
            "late_fraction": run["late_fraction"],
            "steal_s": run["steal_s"],
            "rss_mb": rss,
            "rss_growth_mb": {
                n: (v["end"] - v["start"]) if v.get("end") and v.get("start") else None
                for n, v in rss.items()
            },
            # from the 5th minute on: a queue that filled once is past, a leak still grows
            "rss_growth_after_5_min_mb": {
                n: round(t[-1] - t[5], 2) if len(t) > 6 else None for n, t in trace.items()
            },
            "rss_trace_mb": trace,
        }

    res: dict[str, Any] = {"duration_s": duration_s, "parallel": parallel}
    with ThreadPoolExecutor(max_workers=2 if parallel else 1) as pool:
        futures = {name: pool.submit(one, i, name, t) for i, (name, t) in enumerate(graphs)}
        for name, fut in futures.items():
            res[name] = fut.result()
    return res


def bench_bag_memory(out: Path, minutes: float = 30.0) -> dict[str, Any]:
    """The bag writer alone: ``minutes`` of the recorder's five 1 kHz topics (message time,
    1 s split files) written as fast as it goes; its process's resident memory each minute
    of message time. Tells the writer's share of the recorder's growth in the soak."""
    import psutil

    from hydro_runtime.bag import BagWriter
    from hydro_runtime.topics import CONTROL_TOPICS, TOPICS

    d = out / "bag_memory"
    shutil.rmtree(d, ignore_errors=True)
    names = [t.name for t in CONTROL_TOPICS]
    payload = bytes(120)
    ps = psutil.Process()
    w = BagWriter(d, TOPICS, split_period_s=1.0)
    w._wall_due = lambda: False  # type: ignore[method-assign]  # message time only
    trace, t_ns, t0 = [], 0, time.monotonic()
    for second in range(int(minutes * 60)):
        if second % 60 == 0:
            trace.append(round(ps.memory_info().rss / 2**20, 2))
        for _ in range(1000):
            t_ns += 1_000_000
            for n in names:
                w.write(n, t_ns, payload)
    trace.append(round(ps.memory_info().rss / 2**20, 2))
    w.close()
    files = len(list(d.glob("*.mcap")))
    wall = time.monotonic() - t0
    shutil.rmtree(d, ignore_errors=True)
    return {
        "minutes": minutes,
        "files": files,
        "messages_per_s": round(minutes * 60 * 1000 * len(names) / wall),
        "rss_growth_mb": round(trace[-1] - trace[1], 2) if len(trace) > 2 else None,
        "rss_trace_mb": trace,
    }


def bench_commissioning(out: Path) -> dict[str, Any]:
    """The commissioning study (:mod:`.experiments.commissioning`): identification from
    experiment bags on the configured and a perturbed plant, lockstep and the emulated CAN
    rig in real time; the errors against the plant's truth and the pendulum on the overlay."""
    from .experiments.commissioning import commissioning_study

    d = out / "commissioning"
    if d.exists():
        shutil.rmtree(d)
    return commissioning_study(d, say=lambda t: print(t, flush=True))


def bench_headroom(out: Path, code: Sequence[Path] = (), repeats: int = 3) -> dict[str, Any]:
    """Real-time headroom (:mod:`.headroom`): ``hydro launch sim`` and ``rig --emulate``,
    one process per node and in the container, quiet and beside a CPU hog; ``code``: other
    checkouts run beside them in their default layout."""
    from .headroom import Variant, headroom

    variants = [Variant(f"code@{c.resolve().name}", (), c.resolve()) for c in code]
    variants += [Variant("processes", ("--no-container",)), Variant("container", ("--container",))]
    from .headroom import markdown

    d = out / "headroom"
    shutil.rmtree(d, ignore_errors=True)
    res = headroom(d, variants, repeats=repeats, say=lambda t: print(t, flush=True))
    (out / "headroom.md").write_text(markdown(res))
    print(markdown(res))
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmarks and print a table; JSON goes to OUT/bench.json."""
    parser = argparse.ArgumentParser(prog="python -m hydro_bringup.bench", description=__doc__)
    parser.add_argument("--out", default="runs/bench")
    parser.add_argument(
        "--only",
        choices=(
            "lockstep",
            "dds",
            "can",
            "rig",
            "transports",
            "bag-memory",
            "soak",
            "commissioning",
            "view",
            "estop",
            "cli",
            "headroom",
            "sweep",
            "batch",
            "plant",
        ),
        default=None,
    )
    parser.add_argument(
        "--batch-limit", type=int, default=None, help="batch: the first N runs of the plan only"
    )
    parser.add_argument(
        "--headroom-code",
        type=Path,
        action="append",
        default=[],
        help="headroom: also run the graph from this checkout of the code (its src/ packages), "
        "in that code's default layout: before/after figures of a change on the same machine "
        "phase",
    )
    parser.add_argument("--headroom-repeats", type=int, default=3, help="headroom: judged runs")
    parser.add_argument(
        "--soak-s", type=float, default=1800.0, help="soak: duration of each long run [s]"
    )
    parser.add_argument(
        "--soak-parallel", action="store_true", help="soak: both graphs at once (own domains)"
    )
    parser.add_argument(
        "--soak-graphs",
        nargs="+",
        choices=("sim", "rig"),
        default=["sim", "rig"],
        help="soak: which graphs to run (default both, one after the other)",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    benches = {
        "lockstep": bench_lockstep,
        "can": bench_can,
        "dds": bench_dds,
        "rig": bench_rig,
        "transports": bench_transports,
        "bag-memory": bench_bag_memory,
        "commissioning": bench_commissioning,
        "view": bench_view,
        "estop": bench_estop,
        "cli": bench_cli,
        "soak": lambda o: bench_soak(o, args.soak_s, args.soak_parallel, args.soak_graphs),
        "headroom": lambda o: bench_headroom(o, args.headroom_code, args.headroom_repeats),
        "sweep": bench_sweep,
        "batch": lambda o: bench_batch(o, limit=args.batch_limit),
        "plant": bench_plant,
    }
    for name, fn in benches.items():
        if args.only and args.only != name:
            continue
        results[name] = fn(out)
    (out / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    table = Table(title="hydro benchmarks (this machine)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for name, vals in results.items():
        if name == "headroom":  # its own table (OUT/headroom.md), printed above
            continue
        if isinstance(vals, dict):
            for k, v in vals.items():
                table.add_row(f"{name}.{k}", f"{v:.4g}" if isinstance(v, float) else str(v))
    Console().print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
