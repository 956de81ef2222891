"""Summaries of a run, computed from its bag alone (``hydro analyze`` and every experiment).

The bag's ``metadata.yaml`` carries the run settings in ``custom_data`` (experiment, servo,
rate, areas, reference); everything else comes from the recorded topics.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hydro_runtime import topics as T
from hydro_runtime.bag import DamagedFile, read_bag, read_custom_data
from hydro_runtime.messages import parameters_of_event, stamp_ns
from hydro_runtime.oscillation import OSCILLATION_SPECS, episodes
from hydro_runtime.valve_command import parse_valve_command
from hydro_runtime.version import HYDRO_VERSION, VERSION_KEY

__all__ = [
    "RunSeries",
    "load_series",
    "parameter_changes",
    "pendulum_metrics",
    "recorded_nominal",
    "retune_line",
    "sample_period_s",
    "series_from_messages",
    "step_metrics",
    "summarize",
]

SETTLE_DEG = 1.0
#: the sustained-oscillation thresholds of the valve side's envelope (its defaults)
_OSCILLATION = {spec.name: spec.default for spec in OSCILLATION_SPECS}


def oscillation(r: RunSeries) -> tuple[dict[str, Any] | None, float | None]:
    """The longest sustained oscillation of the pendulum angle or the driving force
    (:mod:`hydro_runtime.oscillation`, the envelope's thresholds) as a summary entry, and
    the start of the first angle oscillation [s] (None: none)."""
    window = float(_OSCILLATION["oscillation_s"])
    rate = 1.0 / sample_period_s(r.t_s) if r.t_s.size > 1 else 1000.0
    found = []
    angle_deg = float(_OSCILLATION["oscillation_angle_deg"])
    angle = episodes(r.t_s, np.degrees(r.pendulum_rad), angle_deg, window, rate)
    found += [("pendulum angle", "deg", e) for e in angle]
    force = episodes(r.t_s, r.force_n, float(_OSCILLATION["oscillation_force_n"]), window, rate)
    found += [("driving force", "N", e) for e in force]
    if not found:
        return None, None
    signal, unit, longest = max(found, key=lambda f: f[2].duration_s)
    entry = {
        "signal": signal,
        "amplitude": longest.amplitude,
        "unit": unit,
        "frequency_hz": longest.frequency_hz,
        "start_s": longest.start_s,
        "duration_s": longest.duration_s,
        "swings": longest.swings,
    }
    return entry, (angle[0].start_s if angle else None)


def oscillation_line(entry: dict[str, Any]) -> str:
    """``a sustained oscillation of the pendulum angle: +-3.0 deg at 1.2 Hz for 12.0 s from
    4.1 s``."""
    return (
        f"a sustained oscillation of the {entry['signal']}: +-{entry['amplitude']:.3g} "
        f"{entry['unit']} at {entry['frequency_hz']:.2g} Hz for {entry['duration_s']:.1f} s "
        f"from {entry['start_s']:.1f} s"
    )


def sample_period_s(t_s: np.ndarray) -> float:
    """The mean interval of the stamps ``t_s`` [s]: span over count. In real time the stamps
    jitter and come in bursts after a late cycle (a short interval after each long one), so
    their median is biased short (0.1-0.6 % on the emulated rig) while the plant still
    advanced one tick per sample; the mean is not. 1.0 for fewer than two stamps."""
    if t_s.size < 2 or not t_s[-1] > t_s[0]:
        return 1.0
    return float(t_s[-1] - t_s[0]) / (t_s.size - 1)


@dataclass(frozen=True)
class RunSeries:
    """Time series of one run, on the measurement time base [s]."""

    t_s: np.ndarray
    cap_pa: np.ndarray
    rod_pa: np.ndarray
    force_n: np.ndarray
    piston_m: np.ndarray
    joint_rad: np.ndarray
    pendulum_rad: np.ndarray
    spool_m: np.ndarray
    ref_t_s: np.ndarray
    ref_n: np.ndarray
    cmd_t_s: np.ndarray
    cmd_m: np.ndarray
    custom: dict[str, str]
    counts: dict[str, int]
    damaged: list[DamagedFile]
    stop_commands: int = 0  # the servo's explicit stops (commands without a position)
    stop_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # when they came
    t0_ns: int = 0  # the first sample's stamp (ROS time [ns]): t_s = 0

    def rate(self, x: np.ndarray, cutoff_hz: float = 20.0) -> np.ndarray:
        """Time derivative, smoothed by a zero-phase first-order filter pair."""
        from scipy.signal import butter, filtfilt

        dt = sample_period_s(self.t_s)
        d = np.gradient(x, dt)
        if d.size < 20:
            return d
        b, a = butter(1, cutoff_hz * 2 * dt)
        return filtfilt(b, a, d)


def node_parameters(
    bag: str | Path, damaged: list[DamagedFile] | None = None
) -> dict[str, dict[str, Any]]:
    """The parameters each node ran with, from the bag's ``/hydro/parameters``
    (``{node name: {key: value}}``; a node that announced twice: its last message)."""
    out: dict[str, dict[str, Any]] = {}
    for rec in read_bag(bag, [T.PARAMETERS.name], damaged):
        out[rec.msg.node.lstrip("/")] = parameters_of_event(rec.msg)
    return out


def parameter_changes(
    bag: str | Path, t0_ns: int | None = None, damaged: list[DamagedFile] | None = None
) -> list[dict[str, Any]]:
    """Every parameter a node changed while it ran (live tuning: ``ros2 param set``), from
    its later ``/hydro/parameters`` messages against the one before: ``{t_s, node, name,
    from, to}``, ``t_s`` from ``t0_ns`` (the first sample; None: the epoch)."""
    last: dict[str, dict[str, Any]] = {}
    out: list[dict[str, Any]] = []
    for rec in read_bag(bag, [T.PARAMETERS.name], damaged):
        node = rec.msg.node.lstrip("/")
        values = parameters_of_event(rec.msg)
        before = last.get(node)
        if before is not None:
            t_ns = int(rec.msg.stamp.sec) * 1_000_000_000 + int(rec.msg.stamp.nanosec)
            t_s = (t_ns - (t0_ns or 0)) / 1e9
            out.extend(
                {"t_s": round(t_s, 3), "node": node, "name": k, "from": before.get(k), "to": v}
                for k, v in sorted(values.items())
                if before.get(k) != v
            )
        last[node] = values
    return out


def retune_line(change: Mapping[str, Any]) -> str:
    """One parameter change, for the console."""
    c = change
    return f"{c['t_s']:.3f} s: {c['node']} {c['name']} {c['from']} -> {c['to']}"


#: the nodes whose recorded parameters hold the nominal model a run's controllers used
NOMINAL_FROM = ("experiment", "force_servo", "plant_sim", "rig_emulator")


def recorded_nominal(params: dict[str, dict[str, Any]]) -> Any:
    """The nominal model (``hydro_model.NominalParams``) from a bag's recorded parameters
    (:func:`node_parameters`), the first of :data:`NOMINAL_FROM` that has them; None if none."""
    from hydro_model import NominalParams

    source = next((n for n in NOMINAL_FROM if n in params), None)
    return NominalParams.from_values(params[source]) if source else None


STATS_SUFFIX = ": statistics"


def node_stats(bag: str | Path) -> dict[str, dict[str, Any]]:
    """What each node counted, from its "NAME: statistics" status on ``/diagnostics``
    (published once, at the end of the run)."""
    import json

    out: dict[str, dict[str, Any]] = {}
    for rec in read_bag(bag, [T.DIAGNOSTICS.name], []):
        for st in rec.msg.status:
            if st.name.endswith(STATS_SUFFIX):
                out[st.name[: -len(STATS_SUFFIX)]] = {
                    kv.key: json.loads(kv.value) for kv in st.values
                }
    return out


def _custom_from_parameters(params: dict[str, dict[str, Any]]) -> dict[str, str]:
    """The run settings ``hydro analyze`` needs, from the recorded parameters (bags written
    by ``ros2 launch`` carry no ``custom_data``)."""
    out: dict[str, str] = {}
    servo = params.get("force_servo", {})
    valve_side = params.get("plant_sim") or params.get("rig_emulator") or {}
    nominal = servo or valve_side
    if "balancer" in params:
        out["experiment"] = "pendulum"
        out["balancer_law"] = str(params["balancer"].get("law"))
        out["angle_limit_deg"] = repr(params["balancer"].get("angle_limit_deg"))
    elif "force_step" in params:
        out["experiment"] = "step"
        out["step_time_s"] = repr(params["force_step"].get("step_time_s"))
        out["force_ref_n"] = repr(params["force_step"].get("force_step_n"))
    if servo:
        out["servo"] = str(servo.get("servo"))
        out["control_start_s"] = repr(servo.get("enable_after_s"))
    for key in ("rate_hz", "cap_area_m2", "rod_area_m2", "cap_stroke_m", "rod_stroke_m"):
        if key in nominal:
            out[key] = repr(nominal[key])
    return out


def load_series(bag: str | Path) -> RunSeries:
    """Read the control topics of a bag into arrays; run settings from ``custom_data``,
    else from the parameters the nodes recorded."""
    damaged: list[DamagedFile] = []
    params = node_parameters(bag, damaged)
    custom = {**_custom_from_parameters(params), **read_custom_data(bag)}
    damaged.clear()  # reported once, from the pass over the control topics
    records = (
        (rec.topic, rec.msg) for rec in read_bag(bag, [t.name for t in T.CONTROL_TOPICS], damaged)
    )
    series = series_from_messages(records, custom, damaged)
    if series is None:
        raise ValueError(f"{bag}: no complete sensor samples on the control topics")
    return series


def series_from_messages(
    records: Iterable[tuple[str, Any]],
    custom: dict[str, str],
    damaged: list[DamagedFile] | None = None,
) -> RunSeries | None:
    """The run's arrays from ``(topic, message)`` pairs of the control topics (a bag's, or
    a lockstep run's kept in memory); None without a complete sensor sample."""
    cap: dict[int, float] = {}
    rod: dict[int, float] = {}
    js: dict[int, np.ndarray] = {}
    ref: list[tuple[int, float]] = []
    cmd: list[tuple[int, float]] = []
    counts: dict[str, int] = {}
    stops: list[int] = []
    for topic, msg in records:
        counts[topic] = counts.get(topic, 0) + 1
        st = stamp_ns(msg)
        if topic == T.CAP_PRESSURE.name:
            cap[st] = msg.fluid_pressure
        elif topic == T.ROD_PRESSURE.name:
            rod[st] = msg.fluid_pressure
        elif topic == T.JOINT_STATES.name:
            js[st] = np.asarray(msg.position)
        elif topic == T.FORCE_REF.name:
            ref.append((st, msg.wrench.force.x))
        elif topic == T.VALVE_COMMAND.name:
            command = parse_valve_command(msg)
            if command.spool_m is not None:
                cmd.append((st, command.spool_m))
            else:  # the servo's explicit stop: no command for this sample
                stops.append(st)
    stamps = sorted(set(cap) & set(rod) & set(js))
    if not stamps:
        return None
    t0 = stamps[0]  # times are relative to the first sample (DDS stamps are epoch times)
    t = (np.array(stamps, dtype=np.int64) - t0) / 1e9
    pc = np.array([cap[s] for s in stamps])
    pr = np.array([rod[s] for s in stamps])
    pos = np.array([js[s] for s in stamps])
    a_cap = float(custom.get("cap_area_m2", "nan"))
    a_rod = float(custom.get("rod_area_m2", "nan"))

    def since_t0(pairs: list[tuple[int, float]]) -> tuple[np.ndarray, np.ndarray]:
        # the stamps stay integers until t0 is off: an epoch stamp in float64 is only good
        # to 256 ns, and a command would no longer find its sample (real-time bags)
        st = np.array([p[0] for p in pairs], dtype=np.int64)
        return (st - t0) / 1e9, np.array([p[1] for p in pairs], dtype=np.float64)

    ref_t, ref_v = since_t0(ref)
    cmd_t, cmd_v = since_t0(cmd)
    return RunSeries(
        t,
        pc,
        pr,
        a_cap * pc - a_rod * pr,
        pos[:, 0],
        pos[:, 1],
        pos[:, 2],
        pos[:, 3],
        ref_t,
        ref_v,
        cmd_t,
        cmd_v,
        custom,
        counts,
        damaged if damaged is not None else [],
        len(stops),
        (np.array(stops, dtype=np.int64) - t0) / 1e9,
        int(t0),
    )


def step_metrics(r: RunSeries) -> dict[str, Any]:
    """Force-step figures: steady-state error (mean over the last 0.2 s), rise, overshoot."""
    t0 = float(r.custom.get("step_time_s", r.custom.get("control_start_s", "0")))
    f_ref = float(r.custom["force_ref_n"])
    after = r.t_s >= t0
    f0 = float(r.force_n[after][0])
    last = r.t_s >= r.t_s[-1] - 0.2
    err = abs(float(np.mean(r.force_n[last])) - f_ref)
    span = f_ref - f0
    tt, ff = r.t_s[after], r.force_n[after]
    prog = (ff - f0) / span if span else np.zeros_like(ff)
    i10 = np.argmax(prog >= 0.1) if (prog >= 0.1).any() else None
    i90 = np.argmax(prog >= 0.9) if (prog >= 0.9).any() else None
    rise = float(tt[i90] - tt[i10]) if i10 is not None and i90 is not None else None
    return {
        "force_ref_n": f_ref,
        "steady_state_error_n": err,
        "steady_state_error_rel": err / abs(f_ref) if f_ref else math.inf,
        "rise_time_s": rise,
        "overshoot_rel": max(0.0, float(np.max(prog)) - 1.0) if span else 0.0,
        "force_at_control_start_n": f0,
    }


def _first_settled_s(t_s: np.ndarray, th_deg: np.ndarray, hold_s: float = 1.0) -> float | None:
    """The first time from which |theta| stays below the band for ``hold_s``."""
    inside = np.abs(th_deg) < SETTLE_DEG
    edges = np.flatnonzero(np.diff(np.concatenate(([0], inside.astype(np.int8), [0]))))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if t_s[stop - 1] - t_s[start] >= hold_s:
            return float(t_s[start])
    return None


def pendulum_metrics(r: RunSeries) -> dict[str, Any]:
    """Balancing figures: settle time (|theta| < 1 deg from then on), swings, drift, the
    longest sustained oscillation; a run whose pendulum oscillates after it first settled
    is not balanced."""
    t0 = float(r.custom.get("control_start_s", "0"))
    th = np.degrees(r.pendulum_rad)
    outside = np.flatnonzero(np.abs(th) >= SETTLE_DEG)
    end = float(r.t_s[-1])
    if outside.size == 0:
        settle = float(r.t_s[0])
    elif outside[-1] + 1 < r.t_s.size:
        settle = float(r.t_s[outside[-1] + 1])
    else:
        settle = None
    last1 = r.t_s >= end - 1.0
    max_last = float(np.max(np.abs(th[last1])))
    window = (r.t_s >= t0) & (r.t_s <= (settle if settle is not None else end))
    sgn = np.sign(th[window])
    sgn = sgn[sgn != 0]
    crossings = int(np.count_nonzero(np.diff(sgn))) if sgn.size > 1 else 0
    limit = float(r.custom.get("angle_limit_deg", "90"))
    gave_up = bool(np.any(np.abs(th) > limit))
    osc, angle_osc_s = oscillation(r)
    first = _first_settled_s(r.t_s, th)
    relapsed = angle_osc_s is not None and first is not None and angle_osc_s >= first
    balanced = bool(
        settle is not None
        and max_last < SETTLE_DEG
        and not gave_up
        and end - settle >= 1.0
        and not relapsed
    )
    phi = np.degrees(r.joint_rad)
    late = r.cmd_t_s >= end / 2  # spool chatter once the catch is over
    chatter = float(np.std(r.cmd_m[late])) if late.any() else None
    return {
        "spool_command_std_m_second_half": chatter,
        "balanced": balanced,
        "settle_time_s": settle,
        "max_abs_theta_deg_last_1s": max_last,
        "oscillations": crossings,
        "oscillation": osc,
        "oscillated_after_settling": relapsed,
        "max_abs_joint_deg": float(np.max(np.abs(phi))),
        "joint_deg_final": float(phi[-1]),
        "max_abs_piston_m": float(np.max(np.abs(r.piston_m))),
    }


def summarize(
    bag: str | Path,
    realtime_factor: float | None = None,
    series: RunSeries | None = None,
    with_stats: bool = True,
) -> dict[str, Any]:
    """The run summary from the bag alone (``realtime_factor`` from the run, if given): the
    figures computed from the messages, then what the nodes counted (their statistics in the
    bag) and the live run's figures kept in its metadata."""
    r = series if series is not None else load_series(bag)
    c = r.custom
    duration = float(r.t_s[-1] - r.t_s[0])
    rate = float(c.get("rate_hz", "nan"))
    out: dict[str, Any] = {
        "experiment": c.get("experiment", "unknown"),
        "servo": c.get("servo", "unknown"),
        "rate_hz": rate,
        "duration_s": duration,
        "realtime_factor": realtime_factor
        if realtime_factor is not None
        else float(c.get("realtime_factor", "nan")),
        "samples": int(r.t_s.size),
        "message_counts": dict(sorted(r.counts.items())),
        # the software that wrote this summary, and the one that recorded the bag
        VERSION_KEY: HYDRO_VERSION,
        "recorded_with": c.get(VERSION_KEY, "hydro before 0.2.0 (no version in the bag)"),
    }
    out["stop_commands"] = r.stop_commands
    # a run kept in memory has no bag, and so no second set of parameters; a damaged bag
    # is read as far as it goes (load_series said so already)
    recorded = (Path(bag) / "metadata.yaml").is_file()
    out["parameter_changes"] = parameter_changes(bag, r.t0_ns, []) if recorded else []
    if r.damaged:
        out["damaged_files"] = [
            {"file": Path(d.path).name, "messages_read": d.messages_read, "reason": d.reason}
            for d in r.damaged
        ]
    if "balancer_law" in c:
        out["balancer_law"] = c["balancer_law"]
    if out["experiment"] == "step":
        out.update(step_metrics(r))
    elif out["experiment"] == "pendulum":
        out.update(pendulum_metrics(r))
    if with_stats:
        import json

        from .timing import off_time, timing_figures

        stats = node_stats(bag)
        for node, figures in stats.items():
            if node != "recorder":
                out.update({k: v for k, v in figures.items() if k != "loop"})
        out["timing"] = timing_figures(stats)
        out["off_time"] = off_time(out["timing"])
        if "launch_summary" in c:  # figures of the live run (CPU, timing), kept at its end
            out.update(json.loads(c["launch_summary"]))
    return out
