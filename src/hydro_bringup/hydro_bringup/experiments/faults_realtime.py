"""Real-time faults (``hydro faults --realtime``): the servo's process killed or frozen while
the DDS graph balances, judged from the bag alone.

Each run starts the ``hydro launch sim`` graph with every node its own process (as
``--no-container``: the servo is killed or frozen alone), waits until the graph has balanced
for a while, then either SIGKILLs the servo or freezes it for ``freeze_ms``
(SIGSTOP, SIGCONT). From the bag: the last command the plant got before it went safe (the
plant's diagnostics say when, stamped with its tick time), the time from that command's
measurement to the safe state, and after a freeze, when the plant was back on fresh commands.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hydro_runtime import topics as T
from hydro_runtime.bag import read_bag
from hydro_runtime.messages import stamp_ns

from ..graph import SIM_GRAPH
from ..launcher import NodeProc, launch
from .runs import pendulum_overrides, run_metadata

__all__ = ["RealtimeRow", "run_realtime_faults"]

FAULT_AFTER_S = 4.0  # balanced by then (settle ~1 s)
DURATION_S = 7.0
SAFE_WITHIN_MS = 6.0
BACK_WITHIN_MS = 10.0
#: a domain of its own: a fault run must not talk to another graph on the machine
DOMAIN_ID = 77


@dataclass
class RealtimeRow:
    """One real-time fault run."""

    fault: str
    run: int
    safe_after_last_command_ms: float | None  # last fresh command's sample -> safe state
    back_after_resume_ms: float | None  # freeze only: SIGCONT -> plant on fresh commands
    safe_total_ms: float | None  # freeze only: how long the valve was safe
    bag_readable: bool
    passed: bool
    note: str = ""


def _plant_reasons(bag: Path) -> list[tuple[int, str]]:
    out = []
    for rec in read_bag(bag, [T.DIAGNOSTICS.name]):
        for st in rec.msg.status:
            if st.name.startswith("plant_sim"):
                out.append((stamp_ns(rec.msg), st.message))
    return out


def _judge(name: str, i: int, bag: Path, t_fault: int, t_resume: int | None) -> RealtimeRow:
    try:
        reasons = _plant_reasons(bag)
        commands = sorted(stamp_ns(r.msg) for r in read_bag(bag, [T.VALVE_COMMAND.name]))
    except Exception as exc:
        return RealtimeRow(name, i, None, None, None, False, False, f"bag: {exc}")
    safe = next(((t, why) for t, why in reasons if t >= t_fault - 2_000_000 and why != "ok"), None)
    if safe is None:
        return RealtimeRow(name, i, None, None, None, True, False, "the plant never went safe")
    t_safe, why = safe
    last = max((c for c in commands if c < t_safe), default=None)
    to_safe = None if last is None else (t_safe - last) / 1e6
    back = total = None
    note = why
    passed = to_safe is not None and to_safe <= SAFE_WITHIN_MS
    if t_resume is not None:
        ok = next((t for t, w in reasons if t > t_safe and w == "ok"), None)
        if ok is None:
            passed = False
            note += "; never back on fresh commands"
        else:
            back = (ok - t_resume) / 1e6
            total = (ok - t_safe) / 1e6
            passed = passed and back <= BACK_WITHIN_MS
    return RealtimeRow(name, i, to_safe, back, total, True, passed, note)


def _run_one(d: Path, name: str, freeze_ms: float | None, params: Any) -> dict[str, int]:
    """One launched run; the servo killed (``freeze_ms`` None) or frozen. Returns the wall
    times (``time.time_ns``, the clock of the DDS stamps) of the fault and the resumption."""
    from ..setups import load_setup

    marks: dict[str, int] = {}

    def on_start(procs: list[NodeProc]) -> None:
        servo = next(p for p in procs if p.name == "force_servo")

        def act() -> None:
            ready = d / "logs" / "plant_sim.log"
            end = time.monotonic() + 60
            while time.monotonic() < end and (
                not ready.is_file() or b"ready" not in ready.read_bytes()
            ):
                time.sleep(0.01)
            time.sleep(FAULT_AFTER_S)
            assert servo.proc is not None
            marks["fault"] = time.time_ns()
            if freeze_ms is not None:
                os.kill(servo.proc.pid, signal.SIGSTOP)
                time.sleep(freeze_ms / 1e3)
                marks["resume"] = time.time_ns()
                os.kill(servo.proc.pid, signal.SIGCONT)
            else:
                os.kill(servo.proc.pid, signal.SIGKILL)

        threading.Thread(target=act, daemon=True).start()

    ov = pendulum_overrides("proposed", -16.0, None)
    custom = run_metadata(load_setup(params, ov), "pendulum", {"fault": name, "transport": "dds"})
    launch(
        d,
        SIM_GRAPH,
        DURATION_S,
        ov,
        custom,
        params,
        on_start,
        say=lambda s: None,
        expendable=("force_servo",),
        domain_id=DOMAIN_ID,
    )
    return marks


def run_realtime_faults(
    out: Path,
    runs: int = 5,
    freeze_ms: float = 50.0,
    params: Any = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> list[RealtimeRow]:
    """``runs`` of each: servo SIGKILL, servo frozen ``freeze_ms``; writes
    ``OUT/faults_realtime.json``."""
    rows: list[RealtimeRow] = []
    faults = ("servo SIGKILL", f"servo frozen {freeze_ms:g} ms (SIGSTOP, SIGCONT)")
    total = runs * len(faults)
    for i in range(runs):
        for k, name in enumerate(faults):
            if progress is not None:
                progress(i * len(faults) + k, total, f"{name}, run {i + 1}")
            d = out / f"{'kill' if k == 0 else 'freeze'}_{i}"
            marks = _run_one(d, name, freeze_ms if k == 1 else None, params)
            if "fault" not in marks:
                rows.append(RealtimeRow(name, i, None, None, None, False, False, "no fault"))
                continue
            rows.append(_judge(name, i, d / "bag", marks["fault"], marks.get("resume")))
    if progress is not None:
        progress(total, total, "done")
    out.mkdir(parents=True, exist_ok=True)
    (out / "faults_realtime.json").write_text(json.dumps([asdict(r) for r in rows], indent=2))
    return rows
