"""Real-time faults on the emulated CAN rig (``hydro faults --realtime --graph rig
--emulate``): processes killed or frozen while the rig balances, judged from the bus.

Each run starts the ``hydro launch rig --emulate`` graph (the emulated CANopen devices
serving their bus over loopback TCP), waits until the driver has armed the valve and the
pendulum has balanced for a while, then sends SIGKILL, or SIGSTOP and SIGCONT after
``freeze_ms``, to one process: the CAN driver alone (one process per node), the container
(driver, servo and balancer in one process, the default graph), or the servo alone. A
listener of its own on the bus (python-can's socketcand client) sees every frame with the
emulator's send time; the signal's instant is the wall clock before ``os.kill``. Nothing
of the code under test reports its own time to safe:

* every fault: the valve's last TPDO before the signal must report ACTIVE, else the run is
  not judged (the rig was not running: it had latched before the fault);

* driver or container: the valve's own watchdogs act (setpoint PDO deadline, driver
  heartbeat); *to safe* is the signal to the first valve TPDO whose status word reports a
  state that holds the fail-safe spool (DISABLED, FAULT_DISABLED, INIT), limit: the setpoint
  deadline plus 2 ms; *spool* is when the reported actual spool came within 1 % of travel
  of the fail-safe position (the valve's own dynamics, reported, not judged);
* servo: the driver's guard acts; *to safe* is the signal to the first of three setpoint
  PDOs in a row that carry the safe setpoint (limit: ``command_timeout_s`` plus 2 ms); after
  a freeze, *back* is SIGCONT to the first setpoint PDO that is not the safe one (limit
  10 ms);
* a device fault (:data:`~hydro_can_driver.emulator_node.DEVICE_FAULTS`: a device silent,
  the valve's heartbeat lost, a frozen pressure PDO, an EMCY, bus-off), injected by the
  emulator on SIGUSR1 at its next cycle: the driver's detectors act; *to safe* is the signal
  to the first of three setpoint PDOs in a row that carry the safe setpoint or a control
  word that left ACTIVE; limit: the detector's own time (``sensor_timeout_s``,
  ``heartbeat_timeout_s``, ``frozen_pdo_cycles``; none for an EMCY or bus-off), the cycles
  of injection and reaction, and 2 ms (:func:`device_limit_ms`);
* the operator's e-stop, from the resident console (``hydro operator``, started with the
  graph): *to safe* is the key (the line written to its stdin) to the first of three
  setpoint PDOs in a row that carry the safe setpoint or a control word that left ACTIVE;
  limit :data:`ESTOP_WITHIN_MS`;
* ``hydro estop`` run as a command (its own process, DDS discovery and all): *to safe* from
  its write of ``/rig/estop`` (the instant it prints with ``--json``), the same limit; the
  command's own start (Python, imports, discovery) to that write is reported beside it.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import can

from hydro_can_driver.cia import (
    SPOOL_FULL_SCALE,
    ValveState,
    control_word,
    rpdo1_id,
    spool_counts,
    state_of,
    tpdo1_id,
)
from hydro_can_driver.emulator_node import DEVICE_FAULTS
from hydro_runtime.topics import ARMED

from ..graph import EMULATOR, RIG_GRAPH, contained
from ..launcher import NodeProc, emulated_rig, launch
from .runs import _merge, pendulum_overrides, run_metadata

__all__ = [
    "ESTOP_WITHIN_MS",
    "RIG_FAULTS",
    "RigFaultRow",
    "device_limit_ms",
    "is_judged",
    "judge_frames",
    "limit_ms",
    "run_rig_faults",
]

FAULT_AFTER_S = 4.0  # after arming: balanced by then (settle ~1 s)
AFTER_FAULT_S = 1.5
#: the emulated rig's clock starts at NMT start; arming follows within this [s]
ARM_SLACK_S = 1.0
MARGIN_MS = 2.0
BACK_WITHIN_MS = 10.0
#: the operator's e-stop: the key (console) or the write (hydro estop) to the valve disabled
#: on the bus (docs/safety.md)
ESTOP_WITHIN_MS = 100.0
#: the run goes on this much longer for ``hydro estop``'s start-up and discovery [s]
ESTOP_COMMAND_S = 12.0
DOMAIN_ID = 78
#: the valve states whose spool is the hydraulic fail-safe position (CiA 408)
FAIL_SAFE_STATES = (ValveState.DISABLED, ValveState.FAULT_DISABLED, ValveState.INIT)
#: (fault name, process, signal); the process: "driver" (alone), "control" (the
#: container), "servo" (alone), "devices" (the emulator: SIGUSR1 injects the device fault
#: named in place of the signal), "operator" (the e-stop: "console" is ``hydro operator``'s
#: key, "cli" the command ``hydro estop``)
RIG_FAULTS: tuple[tuple[str, str, str], ...] = (
    ("driver SIGKILL", "driver", "kill"),
    ("driver SIGSTOP", "driver", "stop"),
    ("container SIGKILL", "control", "kill"),
    ("container SIGSTOP", "control", "stop"),
    ("servo SIGSTOP", "servo", "stop"),
    *((name, "devices", name) for name in DEVICE_FAULTS),
    ("operator e-stop", "operator", "console"),
    ("hydro estop", "operator", "cli"),
)


@dataclass
class RigFaultRow:
    """One real-time fault run on the emulated rig, from the bus."""

    fault: str
    run: int
    to_safe_ms: float | None  # signal -> fail-safe state (valve) or safe setpoint (servo)
    limit_ms: float
    spool_at_fail_safe_ms: float | None  # valve faults: actual spool within 1 % of it
    back_after_resume_ms: float | None  # servo freeze: SIGCONT -> a setpoint not the safe one
    frames_seen: int
    passed: bool
    note: str = ""
    #: e-stop: hydro estop's start, or the console's key, to the write of /rig/estop
    command_to_write_ms: float | None = None


@dataclass
class _Frame:
    t_ns: int  # the emulator's send time (wall clock)
    can_id: int
    data: bytes


class _Listener:
    """A bus client of its own, on a thread: every frame with its send time."""

    def __init__(self, port: int) -> None:
        self.frames: list[_Frame] = []
        self._stop = threading.Event()
        self._bus = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="vcan0")
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._bus.recv(timeout=0.1)
            except (can.CanError, OSError):
                return
            if msg is not None:
                self.frames.append(
                    _Frame(round(msg.timestamp * 1e9), msg.arbitration_id, bytes(msg.data))
                )

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._bus.shutdown()

    def save(self, path: Path) -> Path:
        """Every frame seen, as a CAN log python-can's writers know by the suffix
        (``hydro can decode PATH`` reads it back)."""
        with can.Logger(str(path)) as log:
            for f in self.frames:
                log.on_message_received(
                    can.Message(
                        timestamp=f.t_ns / 1e9, arbitration_id=f.can_id, data=f.data,
                        is_extended_id=False,
                    )
                )  # fmt: skip
        return path


#: how the notes of a run that could not be timed begin (the rig had latched, the run had
#: ended, the fault was never applied)
NOT_JUDGED = ("not judged", "no fault")


def is_judged(note: str) -> bool:
    """Whether a row with this note timed its fault (passed or failed)."""
    return not note.startswith(NOT_JUDGED)


def _first(
    frames: list[_Frame], since_ns: int, can_id: int, ok: Callable[[bytes], bool], run: int = 1
) -> int | None:
    """The send time of the first of ``run`` frames in a row with ``can_id`` after
    ``since_ns`` for which ``ok`` holds."""
    streak: list[int] = []
    for f in frames:
        if f.t_ns < since_ns or f.can_id != can_id:
            continue
        if ok(f.data):
            streak.append(f.t_ns)
            if len(streak) >= run:
                return streak[0]
        else:
            streak = []
    return None


def _last_before(frames: list[_Frame], t_ns: int, can_id: int) -> bytes | None:
    """The data of the last ``can_id`` frame sent before ``t_ns``."""
    last = None
    for f in frames:
        if f.t_ns >= t_ns:
            break
        if f.can_id == can_id:
            last = f.data
    return last


def _ms(t_ns: int | None, since_ns: int) -> float | None:
    return None if t_ns is None else (t_ns - since_ns) / 1e6


def judge_frames(
    fault: str,
    run: int,
    target: str,
    frames: list[_Frame],
    t_signal_ns: int,
    t_resume_ns: int | None,
    p: dict[str, Any],
) -> RigFaultRow:
    """A run's verdict from the bus alone (see the module docstring)."""
    valve = int(p["valve_node_id"])
    safe_counts = spool_counts(float(p["safe_spool_m"]), float(p["spool_limit_m"]))
    limit = limit_ms(fault, target, p)
    seen = sum(1 for f in frames if f.t_ns >= t_signal_ns)
    before = _last_before(frames, t_signal_ns, tpdo1_id(valve))
    state = None if before is None else state_of(int.from_bytes(before[0:2], "little"))
    if state != ValveState.ACTIVE or not seen:  # the fault cannot be timed
        if state != ValveState.ACTIVE:
            why = "no valve PDO" if state is None else f"the valve {state.name}"
            note = f"not judged: {why} before the fault (the rig was not running)"
        else:
            note = "not judged: no frame after the fault (the run had ended)"
        return RigFaultRow(fault, run, None, limit, None, None, seen, False, note)

    def safe(d: bytes) -> bool:
        return int.from_bytes(d[2:4], "little", signed=True) == safe_counts

    if target in ("devices", "operator"):
        active = control_word(ValveState.ACTIVE)

        def reacted(d: bytes) -> bool:
            return safe(d) or int.from_bytes(d[0:2], "little") != active

        to_safe = _ms(_first(frames, t_signal_ns, rpdo1_id(valve), reacted, run=3), t_signal_ns)
        passed = to_safe is not None and to_safe <= limit
        note = "" if to_safe is not None else "the driver never made the valve safe"
        return RigFaultRow(fault, run, to_safe, limit, None, None, seen, passed, note)
    if target == "servo":
        t_safe = _first(frames, t_signal_ns, rpdo1_id(valve), safe, run=3)
        to_safe = _ms(t_safe, t_signal_ns)
        back = None
        if t_resume_ns is not None and t_safe is not None:
            t_back = _first(
                frames, max(t_resume_ns, t_safe), rpdo1_id(valve), lambda d: not safe(d)
            )
            back = _ms(t_back, t_resume_ns)
        passed = to_safe is not None and to_safe <= limit
        note = "" if to_safe is not None else "no safe setpoint on the bus"
        if t_resume_ns is not None:
            passed = passed and back is not None and back <= BACK_WITHIN_MS
            if back is None:
                note = (note + "; " if note else "") + "never back on the servo's commands"
        return RigFaultRow(fault, run, to_safe, limit, None, back, seen, passed, note)

    def fail_safe(d: bytes) -> bool:
        return len(d) >= 4 and state_of(int.from_bytes(d[0:2], "little")) in FAIL_SAFE_STATES

    t_safe = _first(frames, t_signal_ns, tpdo1_id(valve), fail_safe)
    fs_counts = _fail_safe_counts(p)

    def spool_there(d: bytes) -> bool:
        actual = int.from_bytes(d[2:4], "little", signed=True)
        return fail_safe(d) and abs(actual - fs_counts) <= SPOOL_FULL_SCALE // 100

    t_spool = _first(frames, t_signal_ns, tpdo1_id(valve), spool_there)
    to_safe = _ms(t_safe, t_signal_ns)
    passed = to_safe is not None and to_safe <= limit
    note = "" if to_safe is not None else "the valve never reported a fail-safe state"
    return RigFaultRow(
        fault, run, to_safe, limit, _ms(t_spool, t_signal_ns), None, seen, passed, note
    )


def limit_ms(fault: str, target: str, p: dict[str, Any]) -> float:
    """A fault's limit [ms] (see the module docstring): the e-stop's, a device fault's
    detector (:func:`device_limit_ms`), the driver's command timeout for the servo, the
    valve's setpoint deadline for the driver or the container; each with its margin."""
    if target == "operator":
        return ESTOP_WITHIN_MS
    if target == "devices":
        return device_limit_ms(fault, p)
    key = "command_timeout_s" if target == "servo" else "setpoint_timeout_s"
    return float(p[key]) * 1e3 + MARGIN_MS


def device_limit_ms(fault: str, p: dict[str, Any]) -> float:
    """A device fault's limit [ms]: its detector's time from the last good frame (at or
    before the signal for a silent device or heartbeat; an EMCY, an error frame or the first
    frozen PDO come with the emulator's next cycle, one more), the driver's cycle that acts,
    and :data:`MARGIN_MS`."""
    cycle_ms = 1e3 / float(p["rate_hz"])
    if fault.endswith("silent"):
        detector = float(p["sensor_timeout_s"]) * 1e3
    elif fault == "valve heartbeat lost":
        detector = float(p["heartbeat_timeout_s"]) * 1e3
    elif fault == "frozen pressure PDO":
        detector = cycle_ms + int(p["frozen_pdo_cycles"]) * cycle_ms
    else:  # an EMCY, bus-off: the frame itself, at the emulator's next cycle
        detector = cycle_ms
    return detector + cycle_ms + MARGIN_MS


def _fail_safe_counts(p: dict[str, Any]) -> int:
    """The valve's hydraulic fail-safe spool [counts] (0x2840 of its EDS)."""
    import canopen

    from hydro_can_driver.devices import default_eds

    eds = p.get("valve_eds") or default_eds("valve")
    od = canopen.import_od(str(eds), int(p["valve_node_id"]))
    var = od[0x2840]
    return int(var.default or 0)  # type: ignore[union-attr]


def _first_warning(logs: Path) -> str:
    """``: REASON`` of the valve side's first warning (why it did not arm), or ""."""
    for name in ("can_driver.log", "control.log"):
        f = logs / name
        if f.is_file():
            for line in f.read_text(errors="replace").splitlines():
                if line.startswith("[warn]"):
                    return ": " + line.split("] ", 2)[-1]
    return ""


def _armed(logs: Path) -> bool:
    return any(ARMED.encode() in f.read_bytes() for f in logs.glob("*.log") if f.is_file())


def _run_one(
    d: Path,
    fault: str,
    target: str,
    how: str,
    freeze_ms: float,
    params: Any,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[RigFaultRow | None, str]:
    """One launched run; returns the row (None: the fault was never applied) and why."""
    from ..setups import load_setup

    ov, port = emulated_rig(pendulum_overrides("proposed", -16.0, None), 50.0)
    ov = _merge(ov, overrides or {})
    graph = [EMULATOR, *RIG_GRAPH]
    if target == "control":
        graph = [EMULATOR, *contained(list(RIG_GRAPH))]
    if target == "devices":
        ov[EMULATOR[0]]["fault_on_sigusr1"] = how
    proc_name = {
        "driver": "can_driver",
        "control": "control",
        "servo": "force_servo",
        "devices": EMULATOR[0],
        "operator": EMULATOR[0],  # none is signalled: the run goes on while it is alive
    }[target]
    marks: dict[str, int] = {}
    box: dict[str, _Listener] = {}

    def on_start(procs: list[NodeProc]) -> None:
        victim = next(p for p in procs if p.name == proc_name)
        if how == "console":
            box["console"] = _Console()

        def act() -> None:
            end = time.monotonic() + 120
            while time.monotonic() < end and not _armed(d / "logs"):
                time.sleep(0.02)
            if not _armed(d / "logs"):
                return
            try:
                box["listener"] = _Listener(port)
            except (can.CanError, OSError):
                return
            time.sleep(FAULT_AFTER_S)
            if victim.proc is None or victim.proc.poll() is not None:
                return
            if how == "console":
                _press(box["console"], marks)
                return
            if how == "cli":
                _estop(marks)
                return
            marks["fault"] = time.time_ns()
            if target == "devices":
                os.kill(victim.proc.pid, signal.SIGUSR1)
            elif how == "kill":
                os.kill(victim.proc.pid, signal.SIGKILL)
            else:
                os.kill(victim.proc.pid, signal.SIGSTOP)
                time.sleep(freeze_ms / 1e3)
                marks["resume"] = time.time_ns()
                os.kill(victim.proc.pid, signal.SIGCONT)

        threading.Thread(target=act, daemon=True).start()

    setup = load_setup(params, ov)
    custom = run_metadata(setup, "pendulum", {"fault": fault, "transport": "dds, emulated CAN"})
    expendable = ("can_driver", "control", "force_servo", "balancer")
    try:
        launch(
            d,
            graph,
            ARM_SLACK_S
            + FAULT_AFTER_S
            + freeze_ms / 1e3
            + AFTER_FAULT_S
            + (ESTOP_COMMAND_S if how == "cli" else 0.0),
            ov,
            custom,
            params,
            on_start,
            say=lambda s: None,
            clock=EMULATOR[0],
            await_line={EMULATOR[0]: "serving the CAN bus"},
            expendable=expendable,
            domain_id=DOMAIN_ID,
        )
    finally:
        if "listener" in box:
            box["listener"].close()
            # what the judge saw, for a person to read: the frames and the instants
            box["listener"].save(d / "bus.asc")
            frames = box["listener"].frames
            # the log's times count from its first frame: the instants in the same terms
            first = {"first_frame_ns": frames[0].t_ns} if frames else {}
            (d / "marks.json").write_text(json.dumps({**marks, **first}, indent=2))
        if "console" in box:
            box["console"].close()
    if "fault" not in marks or "listener" not in box:
        if "listener" in box:
            return None, "no fault applied (the run ended first)"
        return None, "not judged: the driver never armed" + _first_warning(d / "logs")
    p = setup.values["can_driver"]
    row = judge_frames(
        fault, 0, target, box["listener"].frames, marks["fault"], marks.get("resume"), p
    )
    if "command" in marks:  # hydro estop: its start to its write
        row.command_to_write_ms = (marks["fault"] - marks["command"]) / 1e6
    if "written" in marks:  # the console: the key to its write
        row.command_to_write_ms = (marks["written"] - marks["fault"]) / 1e6
    return row, ""


def _hydro(*args: str) -> tuple[list[str], dict[str, str]]:
    """``hydro ARGS`` (this environment's) and its environment on the campaign's domain."""
    import sys

    hydro = Path(sys.executable).with_name("hydro")
    return [str(hydro), *args], dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))


class _Console:
    """``hydro operator --json`` on the campaign's domain, its stdin the key, its events
    read on a thread."""

    def __init__(self) -> None:
        import subprocess

        argv, env = _hydro("operator", "--json", "--wait", "60", "--heartbeat-hz", "0")
        self.proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            text=True, env=env,
        )  # fmt: skip
        self.events: list[dict[str, Any]] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                self.events.append(json.loads(line))
            except ValueError:
                continue

    def ready(self) -> bool:
        return any(e.get("event") == "ready" for e in self.events)

    def close(self) -> None:
        try:
            assert self.proc.stdin is not None
            self.proc.stdin.write("q\n")
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except Exception:  # a console already gone, or one that does not quit: killed
            self.proc.kill()


def _press(console: _Console, marks: dict[str, int]) -> None:
    """The e-stop key on the resident console: its instant (``fault``) and the console's
    write after it (``written``) into ``marks``; nothing when the console is not ready."""
    if not console.ready() or console.proc.stdin is None:
        return
    marks["fault"] = time.time_ns()
    console.proc.stdin.write("e\n")
    console.proc.stdin.flush()
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        done = [e for e in console.events if e.get("event") == "estop"]
        if done:
            marks["written"] = int(done[0]["t_ns"])
            return
        time.sleep(0.005)


def _estop(marks: dict[str, int]) -> None:
    """``hydro estop --json`` on the campaign's domain: its write instant (``fault``) and
    its start (``command``) into ``marks``; nothing when it failed."""
    import subprocess

    argv, env = _hydro("estop", "--json")
    marks["command"] = time.time_ns()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env)  # fmt: skip
    assert proc.stdout is not None
    try:  # the write instant as soon as it is printed (the services' answers come after)
        for line in proc.stdout:
            if line.startswith("{"):
                marks["fault"] = int(json.loads(line)["written_ns"]["/rig/estop"])
                break
    except (KeyError, ValueError):
        pass
    finally:
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
    if "fault" not in marks:
        marks.pop("command")


def run_rig_faults(
    out: Path,
    runs: int = 10,
    freeze_ms: float = 200.0,
    params: Any = None,
    progress: Callable[[int, int, str], None] | None = None,
    only: tuple[str, ...] = (),
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[RigFaultRow]:
    """``runs`` of each of :data:`RIG_FAULTS` (``only``: names containing one of these;
    ``overrides``: parameter values per node on top of the campaign's own); writes
    ``OUT/faults_rig.json``."""
    faults = [f for f in RIG_FAULTS if not only or any(o in f[0] for o in only)]
    rows: list[RigFaultRow] = []
    total = runs * len(faults)
    for i in range(runs):
        for k, (name, target, how) in enumerate(faults):
            if progress is not None:
                progress(i * len(faults) + k, total, f"{name}, run {i + 1}")
            d = out / f"{name.replace(' ', '_').lower()}_{i}"
            label = f"{name} {freeze_ms:g} ms" if how == "stop" else name
            row, why = _run_one(d, label, target, how, freeze_ms, params, overrides)
            if row is None:
                row = RigFaultRow(label, i, None, 0.0, None, None, 0, False, why)
            row.run = i
            rows.append(row)
    if progress is not None:
        progress(total, total, "done")
    out.mkdir(parents=True, exist_ok=True)
    (out / "faults_rig.json").write_text(json.dumps([asdict(r) for r in rows], indent=2))
    return rows
