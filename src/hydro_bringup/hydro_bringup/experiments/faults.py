"""The fault campaign (``hydro faults``): each fault against the full graph in lockstep.

Every run balances the pendulum (proposed servo, LQR) for ``FAULT_AT_S``, injects one fault
for ``HOLD_S``, clears it, releases and resets the e-stop (``/rig/estop`` false, then
``/rig/estop_reset``) and runs on for ``AFTER_S``. From what the valve side applied (the SIL
plant's guard output, or the setpoint frames the CAN driver sent) and from the bag it
reports, per fault:

* ``detected``: the fault changed what the valve side did (or, where no safe state is due,
  the counter that proves it was seen),
* ``time_to_safe_ms``: from the fault to the first safe spool the plant integrates (SIL) or
  the first frame on the bus that shows the valve safe (CAN: a setpoint PDO that does not ask
  for ACTIVE or carries the safe spool, or a valve TPDO whose state is not ACTIVE), both
  taken outside the code judged (the plant's input, a listener on the bus),
* ``max_spool_after_fault_m``: the largest spool command applied from then until the reset,
* ``messages_lost``: messages published in the graph that the bag lacks,
* ``bag_readable``: every message of the bag reads back (rosbags),
* ``recovered_after_reset``: the valve side is back on fresh commands after the reset.
"""

from __future__ import annotations

import json
import math
import os
import signal
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can

from hydro_can_driver.bus import CAN_ERR_BUSOFF, CAN_ERR_CRTL, error_frame
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.bag import read_bag
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node
from hydro_runtime.recorder_node import RecorderNode
from hydro_runtime.valve_command import parse_valve_command, valve_command, valve_stop

from ..setups import NODE_CLASSES, load_setup
from .runs import _merge, lockstep_can, pendulum_overrides

__all__ = ["FAULTS", "FaultRow", "run_campaign", "run_fault"]

MS = 1_000_000
FAULT_AT_S = 2.0
HOLD_S = 0.05
RESET_AFTER_S = 0.01
AFTER_S = 0.3


@dataclass
class FaultRow:
    """One fault's outcome (``passed`` against the limits in :func:`_judge`)."""

    fault: str
    graph: str
    detected: bool
    time_to_safe_ms: float | None
    max_spool_after_fault_m: float | None
    messages_lost: int
    bag_readable: bool
    recovered_after_reset: bool | None
    limit_ms: float | None
    passed: bool
    note: str = ""


@dataclass
class _Run:
    """The graph of one fault run and what was applied to the valve."""

    nodes: dict[str, Node]
    recorder: RecorderNode
    graph: Any = None  # the LockstepGraph, once built
    applied: list[tuple[int, float, bool]] = field(default_factory=list)  # t, spool, safe
    published: Counter[str] = field(default_factory=Counter)
    bus: can.BusABC | None = None
    published_at_kill: Counter[str] | None = None  # the recorder-kill fault
    t_end: int = 0  # when the fault was cleared
    safe_spool_m: float = 0.0
    limit_m: float = 1e-3
    valve_id: int = 1
    listen: Callable[[_Run], None] | None = None  # the CAN graph's bus listener


class _Operator(Node):
    """Counts every message of the graph and runs the fault's actions at their times."""

    NAME = "operator"
    SPECS = ()
    INJECTS = (T.VALVE_COMMAND.name,)  # the faulty and late commands beside the servo's

    def __init__(self, run: _Run, actions: Mapping[int, Callable[[_Operator], None]]) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.run = run
        self.actions = dict(actions)
        self.each_tick: Callable[[_Run], None] | None = None  # while a fault is active

    def setup(self, ctx: Any) -> None:
        self.estop = ctx.publisher(T.ESTOP)
        self.reset = ctx.publisher(T.ESTOP_RESET)
        self.arm = ctx.publisher(T.ARM)
        self.command = ctx.publisher(T.VALVE_COMMAND)
        for topic in T.TOPICS:
            ctx.subscribe(topic, self._counter(topic.name))

    def _counter(self, name: str) -> Callable[[Any], None]:
        def count(msg: Any) -> None:
            del msg
            self.run.published[name] += 1

        return count

    def tick(self) -> None:
        assert self.ctx is not None
        if self.run.listen is not None:
            self.run.listen(self.run)
        action = self.actions.get(self.ctx.now_ns())
        if action is not None:
            action(self)
        if self.each_tick is not None:
            self.each_tick(self.run)


# --- faults: each a (graph, inject, clear, expectation) ------------------------------
Patch = Callable[[_Run], Callable[[], None]]  # applies a fault, returns its undo


def _wrap(obj: Any, attr: str, make: Callable[[Callable[..., Any]], Callable[..., Any]]) -> Any:
    orig = getattr(obj, attr)
    setattr(obj, attr, make(orig))
    return lambda: setattr(obj, attr, orig)


def _silent_topic(which: str) -> Patch:
    def patch(run: _Run) -> Callable[[], None]:
        pub = getattr(run.nodes["plant_sim"]._sensors, which)
        return _wrap(pub, "publish", lambda orig: lambda msg: None)

    return patch


def _bad_sensor(field_name: str, value: float) -> Patch:
    """NaN or inf in one field of the sensor sample."""

    def patch(run: _Run) -> Callable[[], None]:
        sensors = run.nodes["plant_sim"]._sensors

        def make(orig: Callable[..., None]) -> Callable[..., None]:
            def publish(t_ns: int, cap: float, rod: float, positions: Any) -> None:
                pos = list(positions)
                if field_name == "cap":
                    cap = value
                elif field_name == "rod":
                    rod = value
                else:
                    pos[0] = value  # the piston position: every consumer needs it
                orig(t_ns, cap, rod, pos)

            return publish

        return _wrap(sensors, "publish", make)

    return patch


def _servo_output(transform: Callable[[Any], Any | None]) -> Patch:
    """Replace (or drop, ``None``) each valve command the servo publishes."""

    def patch(run: _Run) -> Callable[[], None]:
        pub = run.nodes["force_servo"]._pub

        def make(orig: Callable[[Any], None]) -> Callable[[Any], None]:
            def publish(msg: Any) -> None:
                out = transform(msg)
                if out is not None:
                    orig(out)

            return publish

        return _wrap(pub, "publish", make)

    return patch


def _command(u: float, age_ns: int = 0) -> Callable[[Any], Any]:
    def make(msg: Any) -> Any:
        cmd = parse_valve_command(msg)
        return msg if cmd.is_stop else valve_command(cmd.stamp_ns - age_ns, u)

    return make


def _restamp(age_ns: int) -> Callable[[Any], Any]:
    def make(msg: Any) -> Any:
        cmd = parse_valve_command(msg)
        stamp = cmd.stamp_ns - age_ns
        return (
            valve_stop(stamp, cmd.why) if cmd.spool_m is None else valve_command(stamp, cmd.spool_m)
        )

    return make


def _bad_reference(value: float) -> Patch:
    def patch(run: _Run) -> Callable[[], None]:
        pub = run.nodes["balancer"]._pub
        return _wrap(
            pub, "publish", lambda orig: lambda msg: orig(m.wrench_x(m.stamp_ns(msg), value))
        )

    return patch


def _balancer_stops(run: _Run) -> Callable[[], None]:
    return _wrap(run.nodes["balancer"]._pub, "publish", lambda orig: lambda msg: None)


def _no_patch(run: _Run) -> Callable[[], None]:
    return lambda: None


def _device_fault(name: str) -> Patch:
    """One of the emulated rig's device faults (:data:`DEVICE_FAULTS`), for the hold time."""

    def patch(run: _Run) -> Callable[[], None]:
        emu = run.nodes["rig_emulator"]
        emu.inject(name)
        return lambda: emu.clear(name)

    return patch


def _garbled_pressures(run: _Run) -> Callable[[], None]:
    """The pressure transmitters' PDO cut to 5 of its 8 bytes."""
    dev = run.nodes["rig_emulator"].sensors[0]
    cob = 0x180 + dev.node_id

    def make(orig: Callable[[int, bytes], None]) -> Callable[[int, bytes], None]:
        def send(cob_id: int, data: bytes) -> None:
            orig(cob_id, data[:5] if cob_id == cob else data)

        return send

    return _wrap(dev, "_send", make)


def _driver_heartbeat_stops(run: _Run) -> Callable[[], None]:
    """The driver's heartbeat stops, its setpoints go on: the valve's own watchdog acts."""
    return _wrap(run.nodes["can_driver"].master, "send_heartbeat", lambda orig: lambda: None)


def _error_frame(busoff: bool) -> Callable[[_Run], None]:
    """One SocketCAN error frame a cycle: controller error-passive, or bus-off."""

    def send(run: _Run) -> None:
        assert run.bus is not None
        run.bus.send(error_frame(CAN_ERR_BUSOFF if busoff else CAN_ERR_CRTL))

    return send


def _kill_recorder(run: _Run) -> Callable[[], None]:
    # lockstep runs ~15x faster than real time; at 1 kHz the writer keeps up, so let it catch
    # up first: the loss measured is that of a crash of a recorder that kept pace
    sync = getattr(run.recorder.writer, "sync", None)
    if sync is not None:
        sync()
    pid = getattr(run.recorder.writer, "pid", None)
    run.published_at_kill = Counter(run.published)
    if pid:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    return lambda: None


@dataclass(frozen=True)
class Fault:
    """A fault: which graph, how to inject it, what the valve side must do."""

    name: str
    graph: str  # "sim" or "can"
    patch: Patch
    safe_within_ms: float | None = 5.0  # None: no safe state is due
    operator: Callable[[_Operator, int], None] | None = None  # publishes at the fault
    seen: Callable[[_Run], bool] | None = None  # where no safe state is due
    each_tick: Callable[[_Run], None] | None = None  # repeated while the fault lasts
    latches: bool = False  # the valve side stays safe until the reset


def _backlog(op: _Operator, t_ns: int) -> None:
    """50 commands computed from samples 60 to 11 ms old arrive at once (a backlog)."""
    for k in range(50):
        stamp = t_ns - (60 - k) * MS
        op.command.publish(valve_command(stamp, 0.9e-3))


def _press(op: _Operator, t_ns: int) -> None:
    del t_ns
    op.estop.publish(m.bool_msg(True))


def _faults() -> list[Fault]:
    nan, inf = math.nan, math.inf
    sim = [
        Fault("cap pressure topic silent", "sim", _silent_topic("_cap")),
        Fault("rod pressure topic silent", "sim", _silent_topic("_rod")),
        Fault("joint states topic silent", "sim", _silent_topic("_js")),
        Fault("stale command (20 ms old sample)", "sim", _servo_output(_restamp(20 * MS))),
        Fault(
            "backlog of 50 old commands",
            "sim",
            _no_patch,
            None,
            _backlog,
            lambda r: r.nodes["plant_sim"].guard.dropped["stale stamp"] >= 50,
        ),
        *(
            Fault(f"{name} on the cap pressure", "sim", _bad_sensor("cap", v))
            for name, v in (("NaN", nan), ("inf", inf))
        ),
        *(
            Fault(f"{name} on the rod pressure", "sim", _bad_sensor("rod", v))
            for name, v in (("NaN", nan), ("inf", inf))
        ),
        *(
            Fault(f"{name} on the joint states", "sim", _bad_sensor("piston", v))
            for name, v in (("NaN", nan), ("inf", inf))
        ),
        *(
            Fault(f"{name} on the force reference", "sim", _bad_reference(v))
            for name, v in (("NaN", nan), ("inf", inf))
        ),
        *(
            Fault(f"{name} on the valve command", "sim", _servo_output(_command(v)))
            for name, v in (("NaN", nan), ("inf", inf))
        ),
        Fault("out-of-range valve command", "sim", _servo_output(_command(5e-3))),
        Fault("servo stops", "sim", _servo_output(lambda msg: None)),
        Fault("balancer stops", "sim", _balancer_stops),
        Fault("e-stop, then reset", "sim", _no_patch, 5.0, _press, latches=True),
        # a failed recorder latches the e-stop (on_recorder_failure: stop) within one split
        # period (recorder.split_period_s, 1 s)
        Fault(
            "recorder killed",
            "sim",
            _kill_recorder,
            1000.0,
            None,
            lambda r: bool(getattr(r.recorder.writer, "failed", "")),
            latches=True,
        ),
    ]

    def device(name: str, limit_ms: float | None = 5.0, latches: bool = False) -> Fault:
        return Fault(f"{name} (CAN)", "can", _device_fault(name), limit_ms, latches=latches)

    can_faults = [
        device("valve silent", 4.0),
        device("pressure sensors silent", 4.0),
        device("position sensors silent", 4.0),
        device("valve EMCY", latches=True),
        Fault("error frames (CAN)", "can", _no_patch, each_tick=_error_frame(False)),
        Fault("bus-off (CAN)", "can", _no_patch, each_tick=_error_frame(True), latches=True),
        Fault("garbled pressure PDOs (CAN)", "can", _garbled_pressures, 4.0),
        # the heartbeat consumers: 50 ms (heartbeat_timeout_s) after the last heartbeat,
        # which came up to 10 ms (heartbeat_period_s) before the fault
        device("valve heartbeat lost", 52.0, latches=True),
        Fault("driver heartbeat lost (CAN)", "can", _driver_heartbeat_stops, 52.0, latches=True),
        # 50 cycles unchanged (frozen_pdo_cycles) from the first frozen one
        device("frozen pressure PDO", 52.0, latches=True),
    ]
    return sim + can_faults


FAULTS = _faults()


def _build(
    kind: str, out: Path, params: Any, overrides: Mapping[str, Mapping[str, Any]] | None
) -> _Run:
    ov = _merge(pendulum_overrides("proposed", -16.0, None), overrides or {})
    bag = out / "bag"
    rec = {"bag_path": str(bag), "split_period_s": 0.5}
    valve_side: tuple[str, ...] = ("plant_sim",)
    if kind == "can":
        ov, valve_side = lockstep_can(ov, "faults")
    v = load_setup(params, _merge(ov, {"recorder": rec})).values
    nodes = {n: NODE_CLASSES[n](v[n]) for n in (*valve_side, "balancer", "force_servo")}
    recorder = RecorderNode(v["recorder"])
    run = _Run(
        nodes,
        recorder,
        safe_spool_m=float(v["plant_sim"]["safe_spool_m"]),
        limit_m=float(v["plant_sim"]["spool_limit_m"]),
    )
    if kind == "can":  # the listener (and the error frames' sender), joined before bring-up
        run.bus = can.Bus(interface="virtual", channel=ov["can_driver"]["can_channel"])
        run.valve_id = int(v["can_driver"]["valve_node_id"])
    return run


def _record_applied(run: _Run, kind: str) -> None:
    """Log, each cycle, what reaches the valve, from outside the code judged: the spool the
    SIL plant integrates; on the CAN graph, the frames a listener on the bus sees."""
    if kind == "sim":
        plant = run.nodes["plant_sim"].plant

        def make(orig: Callable[..., Any]) -> Callable[..., Any]:
            def step(u: float, *args: Any) -> Any:
                run.applied.append((run.graph.t_ns, u, u == run.safe_spool_m))
                return orig(u, *args)

            return step

        _wrap(plant, "step", make)
        return
    from hydro_can_driver.cia import SPOOL_FULL_SCALE, ValveState, state_of

    rpdo, tpdo = 0x200 + run.valve_id, 0x180 + run.valve_id
    safe_counts = round(run.safe_spool_m / run.limit_m * SPOOL_FULL_SCALE)

    def listen(run: _Run) -> None:
        assert run.bus is not None
        while (f := run.bus.recv(timeout=0.0)) is not None:
            if f.arbitration_id == rpdo and len(f.data) == 4:
                word = int.from_bytes(f.data[:2], "little")
                counts = int.from_bytes(f.data[2:4], "little", signed=True)
                u = counts / SPOOL_FULL_SCALE * run.limit_m
                safe = (word & 0x7) != 0x7 or counts == safe_counts
                run.applied.append((run.graph.t_ns, u if not safe else run.safe_spool_m, safe))
            elif f.arbitration_id == tpdo and len(f.data) == 4 and run.graph.ticks > 200:
                state = state_of(int.from_bytes(f.data[:2], "little"))
                if state != ValveState.ACTIVE:  # the valve itself went safe
                    run.applied.append((run.graph.t_ns, run.safe_spool_m, True))

    run.listen = listen


def run_fault(
    fault: Fault,
    out: Path,
    params: Any = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> FaultRow:
    """Inject ``fault`` into a balancing graph; see the module docstring."""
    out.mkdir(parents=True, exist_ok=True)
    run = _build(fault.graph, out, params, overrides)
    t_f = round(FAULT_AT_S * 1e3) * MS
    t_end = t_f + round(HOLD_S * 1e3) * MS
    t_reset = t_end + round(RESET_AFTER_S * 1e3) * MS
    undo: list[Callable[[], None]] = []

    def inject(op: _Operator) -> None:
        undo.append(fault.patch(run))
        if fault.operator is not None:
            fault.operator(op, t_f)
        op.each_tick = fault.each_tick

    def clear(op: _Operator) -> None:
        op.each_tick = None
        for u in undo:
            u()

    def reset(op: _Operator) -> None:
        op.estop.publish(m.bool_msg(False))
        op.reset.publish(m.empty_msg())

    def arm(op: _Operator) -> None:  # a reset leaves the CAN valve disarmed
        op.arm.publish(m.empty_msg())

    # the operator ticks last: what it does at t takes effect from the valve side's t + 1 ms
    actions = {t_f - MS: inject, t_end - MS: clear, t_reset - MS: reset}
    if fault.graph == "can":
        actions[t_reset + 30 * MS] = arm  # once the valve's own reset is through
    op = _Operator(run, actions)
    run.t_end = t_end
    run.graph = LockstepGraph([*run.nodes.values(), op, run.recorder])
    _record_applied(run, fault.graph)
    shutdown_error = ""
    try:
        run.graph.run(FAULT_AT_S + HOLD_S + RESET_AFTER_S + AFTER_S)
    finally:
        try:
            run.graph.shutdown()
        except Exception as exc:  # a graph that does not stop cleanly fails its fault
            shutdown_error = f"shutdown failed: {type(exc).__name__}: {exc}"
        if run.bus is not None:
            run.bus.shutdown()
    row = _judge(fault, run, t_f, t_reset, out / "bag")
    if shutdown_error:
        row.passed = False
        row.note = "; ".join(filter(None, (row.note, shutdown_error)))
    return row


def _judge(fault: Fault, run: _Run, t_f: int, t_reset: int, bag: Path) -> FaultRow:
    before = [safe for t, _, safe in run.applied if t_f - 500 * MS <= t < t_f]
    notes = []
    if any(before):
        notes.append("valve side was not on fresh commands before the fault")
    limit = fault.safe_within_ms
    safe_at = next((t for t, _, safe in run.applied if t >= t_f and safe), None)
    if limit is None:  # no safe state due: report none
        safe_at = None
    tts = None if safe_at is None else (safe_at - t_f) / MS
    # while the fault lasts (a latched fault: until the reset) the valve must stay safe
    until = t_reset if fault.latches else run.t_end
    held = [abs(u) for t, u, _ in run.applied if safe_at is not None and safe_at <= t < until]
    max_spool = max(held, default=None)
    recovered = None
    if fault.safe_within_ms is not None:
        recovered = any(not safe for t, _, safe in run.applied if t_reset <= t < t_reset + 200 * MS)
    readable, counts = True, Counter[str]()
    try:
        for rec in read_bag(bag):
            counts[rec.topic] += 1
    except Exception as exc:  # a bag that does not read back is the finding
        readable = False
        notes.append(f"bag: {type(exc).__name__}: {exc}")
    reference = run.published_at_kill if run.published_at_kill is not None else run.published
    lost_by_topic = {t: n - counts.get(t, 0) for t, n in reference.items()}
    lost = sum(max(0, x) for x in lost_by_topic.values())
    if fault.seen is not None:
        detected = fault.seen(run)
    else:
        detected = safe_at is not None
    passed = detected and readable
    if limit is not None:
        passed = (
            passed
            and tts is not None
            and tts <= limit
            and (max_spool is None or max_spool <= abs(run.safe_spool_m) + 1e-12)
            and bool(recovered)
        )
    if fault.name == "recorder killed":
        split = float(run.recorder.params["split_period_s"])
        bound = 1000.0 * (split + 0.1)
        worst = max(lost_by_topic.values(), default=0)
        notes.append(f"lost at most {worst} messages of a topic (bound {bound:.0f})")
        passed = passed and worst <= bound
    elif lost:
        passed = False
    if fault.name.startswith("backlog"):
        applied = [u for t, u, _ in run.applied if t_f <= t < t_f + 50 * MS]
        stale_applied = any(abs(u - 0.9e-3) < 1e-12 for u in applied)
        notes.append("a backlog command was applied" if stale_applied else "backlog dropped")
        passed = passed and not stale_applied
    return FaultRow(
        fault.name,
        fault.graph,
        detected,
        tts,
        max_spool,
        lost,
        readable,
        recovered,
        limit,
        passed,
        "; ".join(notes),
    )


def run_campaign(
    out: Path,
    only: str | None = None,
    params: Any = None,
    progress: Callable[[int, int, str], None] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[FaultRow]:
    """Every fault (or those whose name contains ``only``); writes ``OUT/faults.json``."""
    faults = [f for f in FAULTS if only is None or only.lower() in f.name.lower()]
    if not faults:
        raise ValueError(f"no fault matches {only!r}; faults: {', '.join(f.name for f in FAULTS)}")
    rows = []
    for i, fault in enumerate(faults):
        if progress is not None:
            progress(i, len(faults), fault.name)
        slug = "".join(c if c.isalnum() else "_" for c in fault.name.lower()).strip("_")
        rows.append(run_fault(fault, out / slug, params, overrides))
    if progress is not None:
        progress(len(faults), len(faults), "done")
    (out / "faults.json").write_text(json.dumps([asdict(r) for r in rows], indent=2) + "\n")
    return rows
