"""Whether a real-time run kept time, from its own measured figures.

A run's control outcome (the pendulum balanced, the lag identified from its bag) says
something about the code only while the machine kept the 1 kHz loop: a valve side that
missed its commands, a servo that found ``F^d`` stale or late, a loop that skipped ticks
after a stall or an emulated valve that held an old setpoint all change what the plant
received. :func:`timing_figures` collects those counts from the nodes' statistics (their
stats files or the "statistics" statuses in the bag) and :func:`off_time` names each one
past its limit. A run with no such line was on time; its outcome is the code's.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hydro_runtime.valve_side import VALVE_SIDE_NODES

__all__ = [
    "OBSERVERS",
    "OBSERVER_LAG_LIMIT_S",
    "OFF_TIME_FRACTION",
    "VALVE_SIDES",
    "observer_off_time",
    "off_time",
    "timing_figures",
    "udp_receive_drops",
]

#: at most this fraction of a run's cycles may be short of real time (each figure
#: alone): the loaded-machine target of the headroom bench (docs/realtime.md)
OFF_TIME_FRACTION = 0.01

#: an observer (recorder, viewer) whose input waited longer than this [s] may have lost
#: messages: its readers keep 2000 samples of each 1 kHz topic (2 s), half of that is the
#: margin
OBSERVER_LAG_LIMIT_S = 1.0

#: the nodes whose ``late_fraction`` counts cycles without a fresh command
VALVE_SIDES = VALVE_SIDE_NODES
#: nodes that only read the graph: their stalls cost the bag or the view, not control
OBSERVERS = ("recorder", "viewer")


def _loop(stats: Mapping[str, Any], key: str) -> Any:
    """A figure of a node's tick loop: in a stats file at the top level, in a bag's
    statistics status under ``loop``."""
    loop = stats.get("loop")
    if isinstance(loop, Mapping) and key in loop:
        return loop[key]
    return stats.get(key)


def _skipped(stats: Mapping[str, Any]) -> int:
    """Ticks a node's loop skipped after a stall."""
    return int(_loop(stats, "skipped_ticks") or 0)


def timing_figures(stats: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The run's timing from the nodes' statistics (``{node: figures}``):

    * ``late_fraction``: cycles of the valve side without a fresh command,
    * ``stale_ref_fraction``: samples for which the servo found ``F^d`` stale and stopped,
    * ``late_ref_fraction``: commands computed with an ``F^d`` more than one sample old,
    * ``setpoint_missed_fraction``: emulated-valve cycles that held the previous setpoint,
    * ``skipped_ticks``: ticks each control node's loop skipped after a stall (> 100
      periods; the observers' stalls are the recorder's lag),
    * ``observer_lag_max_s``: the oldest a control message was when it reached the recorder
      (the viewer) [s]: how long it waited in the reader's queue.

    A figure the run's nodes do not report is left out."""
    out: dict[str, Any] = {}
    side = next((stats[n] for n in VALVE_SIDES if n in stats), None)
    if side is not None and side.get("late_fraction") is not None:
        out["late_fraction"] = float(side["late_fraction"])
    servo = stats.get("force_servo")
    if servo is not None and "servo_commands" in servo:
        n = max(1, int(servo["servo_commands"]) + int(servo.get("servo_stops", 0)))
        out["stale_ref_fraction"] = int(servo.get("servo_skipped_stale_ref", 0)) / n
        if "servo_ref_late" in servo:
            out["late_ref_fraction"] = int(servo["servo_ref_late"]) / n
    emu = stats.get("rig_emulator")
    if emu is not None and emu.get("emulator_ticks"):
        missed = int(emu.get("emulator_cycles_without_new_setpoint", 0))
        out["setpoint_missed_fraction"] = missed / max(1, int(emu["emulator_ticks"]) - 1)
    out["skipped_ticks"] = {
        n: _skipped(s) for n, s in stats.items() if _skipped(s) and n not in OBSERVERS
    }
    out["observer_lag_max_s"] = {
        node: float(stats[node][f"{node}_input_age_max_us"]) / 1e6
        for node in OBSERVERS
        if f"{node}_input_age_max_us" in stats.get(node, {})
    }
    return out


_WHAT = {
    "late_fraction": "of the valve side's cycles came without a fresh command",
    "stale_ref_fraction": "of the samples found F^d stale (the servo stopped for them)",
    "late_ref_fraction": "of the commands used an F^d more than one sample old",
    "setpoint_missed_fraction": "of the emulated valve's cycles held the previous setpoint",
}


def off_time(figures: Mapping[str, Any], limit: float = OFF_TIME_FRACTION) -> list[str]:
    """One line per figure of :func:`timing_figures` past ``limit`` (empty: on time)."""
    out = [
        f"{100 * figures[k]:.2f} % {what} (limit {100 * limit:g} %)"
        for k, what in _WHAT.items()
        if figures.get(k) is not None and figures[k] > limit
    ]
    for node, n in sorted((figures.get("skipped_ticks") or {}).items()):
        out.append(f"{node} skipped {n} ticks after a stall")
    return out


def observer_off_time(figures: Mapping[str, Any], node: str = "recorder") -> list[str]:
    """Why an observer (the recorder: the bag; the viewer: its clients) may lack messages
    through no fault of the code: a control message waited longer than
    :data:`OBSERVER_LAG_LIMIT_S` in its queue, or the kernel dropped datagrams at a full
    socket receive buffer during the run (``udp_receive_drops``: a reader that did not
    drain its socket, starved of CPU, loses what the writer's KEEP_LAST history no longer
    holds for the resend). Empty: it kept up, and it has every message published."""
    out = []
    lag = (figures.get("observer_lag_max_s") or {}).get(node)
    if lag is not None and lag > OBSERVER_LAG_LIMIT_S:
        limit = OBSERVER_LAG_LIMIT_S
        out.append(f"a control message waited {lag:.2f} s for the {node} (limit {limit:g} s)")
    drops = figures.get("udp_receive_drops")
    if drops:
        out.append(f"the kernel dropped {drops} UDP datagrams at full receive buffers")
    return out


def udp_receive_drops(snmp: Path = Path("/proc/net/snmp")) -> int | None:
    """The kernel's count of UDP datagrams dropped at a full socket receive buffer in this
    network namespace (``Udp: RcvbufErrors``; None where the system does not say): two
    readings bracket a run."""
    try:
        rows = [ln.split() for ln in snmp.read_text().splitlines() if ln.startswith("Udp:")]
        names, values = rows[0], rows[1]
        return int(values[names.index("RcvbufErrors")])
    except (OSError, IndexError, ValueError):
        return None
