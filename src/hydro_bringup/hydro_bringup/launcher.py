"""``hydro launch``: the node processes over DDS (one per node, or a container), a recorder,
one supervisor.

The supervisor writes one params file for the run (the rig's plus the run's overrides),
starts the recorder and controllers first and the plant (or CAN driver) last, once every
writer and reader has matched its peers, so the bag holds every sample. Ctrl-C or SIGTERM
stops all nodes and finalises the bag; a node that dies stops the rest, and the exit
message names it and its exit code.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psutil
import yaml

from .graph import EMULATOR, RIG_GRAPH, SIM_GRAPH, held_nodes
from .security import node_security
from .setups import load_setup
from .timing import udp_receive_drops

__all__ = [
    "EMULATOR",
    "RIG_GRAPH",
    "SIM_GRAPH",
    "LaunchResult",
    "NodeProc",
    "emulated_rig",
    "free_port",
    "launch",
]


def free_port() -> int:
    """A free TCP port on the loopback interface."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def emulated_rig(
    overrides: Mapping[str, Mapping[str, Any]], jitter_us: float = 0.0
) -> tuple[dict[str, dict[str, Any]], int]:
    """Overrides that put the CAN driver on the emulated rig's bus (socketcand over loopback
    TCP, a free port), the emulator on the plant's values; and that port. The emulated rig
    arms itself, serves the bus first and is the clock of the run (:data:`EMULATOR`)."""
    port = free_port()
    bus = {"can_channel": "vcan0", "can_port": port}
    out = {k: dict(v) for k, v in overrides.items()}
    out.setdefault("can_driver", {}).update(
        {**bus, "can_interface": "socketcand", "arm_on_start": True}
    )
    out["rig_emulator"] = {
        **out.get("rig_emulator", {}),
        **bus,
        **out.get("plant_sim", {}),
        "can_interface": "socketcand_server",
        "jitter_us": jitter_us,
        "wait_for_driver_s": 60.0,
    }
    return out, port


@dataclass
class NodeProc:
    """A node process of the run."""

    name: str
    executable: str
    env: dict[str, str]
    proc: subprocess.Popen[bytes] | None = None
    ps: psutil.Process | None = None
    cpu_s: float = 0.0
    cpu_at_start: float = 0.0
    started: float = 0.0
    ended: float = 0.0
    log: Path | None = None
    rss_start_mb: float | None = None
    rss_end_mb: float | None = None
    #: resident memory once a minute while the graph runs (a day's worth at most)
    rss_trace_mb: deque[float] = field(default_factory=lambda: deque(maxlen=1440))


@dataclass
class LaunchResult:
    """How the run ended and where it wrote."""

    exit_code: int
    message: str
    out: Path
    bag: Path
    stats: dict[str, dict[str, Any]] = field(default_factory=dict)
    cpu_percent: dict[str, float] = field(default_factory=dict)
    #: resident memory of each node process when the graph was running and at the end
    rss_mb: dict[str, dict[str, float | None]] = field(default_factory=dict)
    wall_s: float = 0.0
    #: each node process's resident memory once a minute from the start of the graph
    rss_trace_mb: dict[str, list[float]] = field(default_factory=dict)
    #: UDP datagrams the kernel dropped at full receive buffers during the run (None:
    #: the system does not say)
    udp_receive_drops: int | None = None


def _exe(name: str) -> str:
    if Path(name).is_absolute():
        return name
    cand = Path(sys.executable).with_name(name)
    return str(cand) if cand.exists() else name


def _write_params(path: Path, values: Mapping[str, Mapping[str, Any]]) -> None:
    doc = {node: {"ros__parameters": dict(v)} for node, v in values.items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def _start_error(p: NodeProc) -> str:
    """The reason a node gave for not starting: its log's last ``cannot start`` line, else
    its last line in its own name (a parameter the node refused: ``NAME: why``)."""
    if p.log is None:
        return ""
    try:
        lines = p.log.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    said = [ln.split("cannot start:", 1)[1].strip() for ln in lines if "cannot start:" in ln]
    if said:
        return said[-1]
    own = [ln.split(": ", 1)[1].strip() for ln in lines if ln.startswith(f"{p.name}: ")]
    return own[-1] if own else ""


def launch(
    out: Path,
    nodes: Sequence[tuple[str, str, str]],
    duration_s: float | None,
    overrides: Mapping[str, Mapping[str, Any]],
    custom: Mapping[str, str],
    params: Path | None = None,
    on_start: Callable[[list[NodeProc]], None] | None = None,
    say: Callable[[str], None] = print,
    transport: str | Mapping[str, str] = "dds",
    cpus: Mapping[str, str] | None = None,
    clock: str | None = None,
    await_line: Mapping[str, str] | None = None,
    expendable: Sequence[str] = (),
    domain_id: int | None = None,
    ready_timeout_s: float = 60.0,
    secure: Path | None = None,
) -> LaunchResult:
    """Run ``nodes`` (name, executable [and its leading arguments], peers to wait for) in
    the order given.

    ``transport``: ``dds`` (hydro's Cyclone DDS transport) or ``rclpy`` (ROS 2; the
    environment must have ROS 2 sourced), for every node or per node name. ``clock``
    (default: the last node) drives time: it runs ``duration_s`` and its exit ends the
    run; it must say it is ready within ``ready_timeout_s``. ``await_line`` names nodes
    whose log line must appear before the next node starts (e.g. the emulated rig serving
    its CAN bus before the driver connects). ``secure``: a keystore (:mod:`.security`):
    every node runs with DDS Security enforced in its enclave ``/hydro/NAME``, except the
    emulated rig, which stands in for the hardware and speaks CAN, not DDS Security.

    Stops after ``duration_s`` (or on SIGINT/SIGTERM); returns the exit code and figures.
    """
    out = Path(out)
    bag = out / "bag"
    if bag.exists():
        raise FileExistsError(f"{bag} exists; choose another --out or remove it")
    (out / "logs").mkdir(parents=True, exist_ok=True)
    (out / "stats").mkdir(parents=True, exist_ok=True)
    ov = {k: dict(v) for k, v in overrides.items()}
    ov.setdefault("recorder", {}).update(
        {"bag_path": str(bag), "writer_process": False, "custom_data": json.dumps(dict(custom))}
    )
    setup = load_setup(params, ov)
    run_params = out / "params.yaml"
    _write_params(run_params, setup.values)
    procs: list[NodeProc] = []
    cpus = dict(cpus or {})
    stop = {"flag": False, "failed": False}

    def on_signal(*_: Any) -> None:
        stop["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    code, message = 0, "finished"
    t_start = time.monotonic()
    drops_at_start = udp_receive_drops()
    clock = clock or nodes[-1][0]
    n_nodes = sum(len(held_nodes(entry)) for entry in nodes)
    await_line = dict(await_line or {})
    try:
        for name, exe, wait in nodes:
            env = dict(
                os.environ,
                HYDRO_TRANSPORT=transport
                if isinstance(transport, str)
                else transport.get(name, "dds"),
                HYDRO_WAIT=wait,
                HYDRO_DURATION_S=str(duration_s) if name == clock and duration_s else "",
                HYDRO_CPUS=cpus.get(name, ""),
                # the recorder may lag (deep reader queues); the control loop may not
                HYDRO_NICE="10" if name == "recorder" else "0",
                HYDRO_STATS_FILE=str(out / "stats" / f"{name}.json"),
            )
            if domain_id is not None:
                env["ROS_DOMAIN_ID"] = str(domain_id)
            enclave_args: list[str] = []
            if secure is not None:
                inside = name != EMULATOR[0]
                secure_vars, enclave_args = node_security(secure, name, inside)
                env.update(secure_vars)
                if not inside:  # on DDS, as rig.launch.py runs it
                    env["HYDRO_TRANSPORT"] = "dds"
            exe, *exe_args = exe.split()  # a container names its nodes after the executable
            np_ = NodeProc(name, _exe(exe), env, log=out / "logs" / f"{name}.log")
            fh = np_.log.open("wb")
            np_.proc = subprocess.Popen(
                [
                    np_.executable,
                    *exe_args,
                    "--ros-args",
                    "--params-file",
                    str(run_params),
                    "-r",
                    f"__node:={name}",
                    *enclave_args,
                ],
                env=env,
                stdout=fh,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            np_.ps = psutil.Process(np_.proc.pid)
            np_.started = time.monotonic()
            procs.append(np_)
            if name in await_line:
                _wait_line(np_.log, await_line[name], 30.0, np_)
        if on_start:
            on_start(procs)
        # wait until the clock node (the plant) says it is ready: then the clock runs
        ready_by = time.monotonic() + ready_timeout_s
        last = next(p for p in procs if p.name == clock)
        dead = None
        while not _ready(last) and time.monotonic() < ready_by and not stop["flag"]:
            dead = _first_dead(procs)
            if dead:
                break
            time.sleep(0.02)
        if dead is not None:
            rc = dead.proc.returncode if dead.proc else -1
            code, message = 1, f"node '{dead.name}' exited with code {rc} during start-up"
            why = _start_error(dead)
            if why:
                message += f": {why}"
            stop["failed"] = True
        elif not _ready(last) and not stop["flag"]:
            code = 1
            message = (
                f"the graph did not start: '{clock}' not ready within {ready_timeout_s:g} s "
                "(see its log)"
            )
            stop["failed"] = True
        elif not stop["flag"]:
            say(f"all {len(procs)} processes running ({n_nodes} nodes)")
        for p in procs:
            p.cpu_at_start = _cpu(p)
            p.rss_start_mb = _rss_mb(p)
            p.started = time.monotonic()
        next_rss = time.monotonic() + 1.0
        next_trace = time.monotonic()
        alive = list(procs)
        follow = _LogFollower()  # the nodes' warnings on the console, within a second
        while not stop["flag"] and not stop["failed"]:
            dead = _first_dead(alive)
            if dead is not None and dead.name in expendable and dead is not last:
                alive.remove(dead)
                rc = dead.proc.returncode if dead.proc else -1
                say(f"node '{dead.name}' exited with code {rc}; the run goes on")
                continue
            if dead is not None:
                rc = dead.proc.returncode if dead.proc else -1
                if dead is last and rc == 0 and duration_s is not None:
                    break  # the clock node ran its duration
                code = 1
                message = f"node '{dead.name}' exited with code {rc}; stopping the others"
                break
            rss_due = time.monotonic() >= next_rss
            for p in procs:
                _sample_cpu(p)
                if rss_due:  # the last reading before a process ends is its end figure
                    p.rss_end_mb = _rss_mb(p) or p.rss_end_mb
            if rss_due:
                next_rss = time.monotonic() + 1.0
                for line in follow.new(procs):
                    say(line)
                if time.monotonic() >= next_trace:
                    next_trace += 60.0
                    for p in procs:
                        if p.rss_end_mb is not None:
                            p.rss_trace_mb.append(round(p.rss_end_mb, 2))
            time.sleep(0.01)
        if stop["flag"]:
            code, message = 130, "interrupted: all nodes stopped, the bag is finalised"
    finally:
        # the clock first, then the rest in reverse start order: the recorder last
        for p in sorted(procs[::-1], key=lambda q: q.name != clock):
            _sample_cpu(p)
            p.ended = time.monotonic()
            p.rss_end_mb = _rss_mb(p) or p.rss_end_mb
            if p.proc and p.proc.poll() is None:
                p.proc.send_signal(signal.SIGTERM)
                try:
                    p.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.proc.kill()
                    p.proc.wait()
        for s, h in old.items():
            signal.signal(s, h)
    wall = time.monotonic() - t_start
    stats = {}  # one file per node (a container writes one per node it holds)
    for f in sorted((out / "stats").glob("*.json")):
        stats[f.stem] = json.loads(f.read_text())
    cpu = {
        p.name: 100.0 * (p.cpu_s - p.cpu_at_start) / max(1e-9, p.ended - p.started) for p in procs
    }
    rss = {p.name: {"start": p.rss_start_mb, "end": p.rss_end_mb} for p in procs}
    trace = {p.name: list(p.rss_trace_mb) for p in procs}
    drops_at_end = udp_receive_drops()
    drops = (
        drops_at_end - drops_at_start
        if drops_at_start is not None and drops_at_end is not None
        else None
    )
    return LaunchResult(
        code, message, out, bag, stats, cpu, rss_mb=rss, wall_s=wall, rss_trace_mb=trace,
        udp_receive_drops=drops,
    )  # fmt: skip


class _LogFollower:
    """The nodes' warnings and errors as they are written: the new ``[warn]`` and
    ``[error]`` lines of each node's log since the last look."""

    def __init__(self) -> None:
        self._at: dict[Path, int] = {}

    def new(self, procs: Sequence[NodeProc]) -> list[str]:
        out: list[str] = []
        for p in procs:
            if p.log is None:
                continue
            try:
                with open(p.log, "rb") as f:
                    f.seek(self._at.get(p.log, 0))
                    chunk = f.read()
            except OSError:
                continue
            done = chunk.rfind(b"\n") + 1  # whole lines only: the rest comes next time
            self._at[p.log] = self._at.get(p.log, 0) + done
            for line in chunk[:done].decode("utf-8", "replace").splitlines():
                if line.startswith(("[warn]", "[error]")):
                    out.append(line)
        return out


def _wait_line(
    path: Path | None, line: str, timeout_s: float, proc: NodeProc | None = None
) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path is not None and path.is_file() and line.encode() in path.read_bytes():
            return
        if proc is not None and proc.proc is not None and proc.proc.poll() is not None:
            return
        time.sleep(0.02)


def _ready(p: NodeProc) -> bool:
    return p.log is not None and p.log.is_file() and b"ready" in p.log.read_bytes()


def _first_dead(procs: Sequence[NodeProc]) -> NodeProc | None:
    for p in procs:
        if p.proc is not None and p.proc.poll() is not None:
            return p
    return None


def _cpu(p: NodeProc) -> float:
    try:
        if p.ps is not None:
            t = p.ps.cpu_times()
            return float(t.user + t.system)
    except psutil.Error:
        pass
    return p.cpu_s


def _rss_mb(p: NodeProc) -> float | None:
    try:
        return float(p.ps.memory_info().rss) / 2**20 if p.ps is not None else None
    except psutil.Error:
        return None


def _sample_cpu(p: NodeProc) -> None:
    p.cpu_s = max(p.cpu_s, _cpu(p))
