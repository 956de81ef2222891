"""Identification experiments on the node graph: the ``experiment`` node excites the valve
(or ``F^d`` through the servo) inside its envelope; the recorder writes the same rosbag2 MCAP
bag as every run, and ``OUT/experiment.json`` says what was excited, the limits, and any
abort. ``hydro identify BAG`` fits from that bag alone.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.recorder_node import RecorderNode

from ..graph import contained
from ..setups import NODE_CLASSES, load_setup
from .experiment_kinds import EXPERIMENTS
from .runs import CONTROL_START_S, _merge, lockstep_can, run_metadata

__all__ = [
    "EXPERIMENTS",
    "ExcitationResult",
    "experiment_overrides",
    "graph_of",
    "run_experiment",
    "run_experiment_dds",
]

BALANCE_THETA0_DEG = -16.0
BALANCE_S = 10.0

_ENVELOPE_KEYS = (
    "envelope_min_pressure_pa",
    "envelope_max_pressure_pa",
    "envelope_stroke_m",
    "envelope_duration_s",
)


@dataclass(frozen=True)
class ExcitationResult:
    """Where the experiment wrote, and what ``experiment.json`` holds."""

    out: Path
    bag: Path
    report: dict[str, Any]


def experiment_overrides(name: str, locked: bool) -> dict[str, dict[str, Any]]:
    """Parameter overrides of experiment ``name`` (piston locked or free; ``balance``
    always runs free)."""
    if name not in EXPERIMENTS:
        raise ValueError(f"experiment '{name}': choose one of {sorted(EXPERIMENTS)}")
    mode, excitation = EXPERIMENTS[name]
    if mode == "watch":
        return {
            "experiment": {
                "mode": mode,
                "excitation": excitation,
                "start_s": 0.0,
                "excitation_s": BALANCE_S,
            },
            "plant_sim": {
                "lock_piston": False,
                "initial_pendulum_rad": math.radians(BALANCE_THETA0_DEG),
            },
            "force_servo": {"enable_after_s": CONTROL_START_S},
        }
    ov: dict[str, dict[str, Any]] = {
        "experiment": {"mode": mode, "excitation": excitation},
        "plant_sim": {"lock_piston": locked},
    }
    if mode == "force":
        ov["force_servo"] = {"enable_after_s": 0.0}
    return ov


def _report(
    name: str,
    setup: Any,
    graph: str,
    stats: Mapping[str, Any],
    interrupted: bool,
    bag: Path,
) -> dict[str, Any]:
    """What ``experiment.json`` holds: what was excited, the limits, how it ended."""
    exp = setup.values["experiment"]
    spool = exp["mode"] == "spool"
    return {
        "experiment": name,
        "mode": exp["mode"],
        "excitation": exp["excitation"],
        "lock_piston": bool(setup.values["plant_sim"]["lock_piston"]),
        "graph": graph,
        "amplitude": exp["spool_amplitude_m" if spool else "force_amplitude_n"],
        "amplitude_unit": "m" if spool else "N",
        "start_s": exp["start_s"],
        "excitation_s": exp["excitation_s"],
        "f_start_hz": exp["f_start_hz"],
        "f_stop_hz": exp["f_stop_hz"],
        "hold_gain_1_s": exp["hold_gain_1_s"],
        "envelope": {k: exp[k] for k in _ENVELOPE_KEYS},
        "aborted": stats.get("experiment_aborted") or ("interrupted" if interrupted else ""),
        "abort_time_s": stats.get("experiment_abort_time_s"),
        "finished": bool(stats.get("experiment_finished")),
        "samples": stats.get("experiment_samples"),
        "bag": str(bag),
        "params_files": [str(p) for p in setup.paths],
    }


def _duration_s(exp: Mapping[str, Any]) -> float:
    """How long the graph runs: the excitation and 0.1 s of safe state after it."""
    return float(min(exp["start_s"] + exp["excitation_s"] + 0.1, exp["envelope_duration_s"] + 0.1))


def run_experiment(
    out: Path,
    name: str,
    locked: bool = True,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    params: Any = None,
    progress: Callable[[float], None] | None = None,
    can: bool = False,
) -> ExcitationResult:
    """Experiment ``name`` as a lockstep graph (``can``: through the emulated CAN rig and
    the driver instead of the plant node); stops 0.1 s after an abort or at its end."""
    out = Path(out)
    bag = out / "bag"
    if bag.exists():
        raise FileExistsError(f"{bag} exists; choose another --out or remove it")
    ov = _merge(experiment_overrides(name, locked), overrides or {})
    valve_side: tuple[str, ...] = ("plant_sim",)
    if can:
        ov, valve_side = lockstep_can(ov, "hydro-exp")
    setup = load_setup(params, _merge(ov, {"recorder": {"bag_path": str(bag)}}))
    v = setup.values
    exp = v["experiment"]
    out.mkdir(parents=True, exist_ok=True)
    custom = run_metadata(
        setup, f"identification:{name}", {"lock_piston": repr(v["plant_sim"]["lock_piston"])}
    )
    experiment = NODE_CLASSES["experiment"](exp)
    nodes = [*(NODE_CLASSES[n](v[n]) for n in valve_side), experiment]
    if exp["mode"] == "watch":
        nodes.append(NODE_CLASSES["balancer"](v["balancer"]))
    if exp["mode"] in ("force", "watch"):
        nodes.append(NODE_CLASSES["force_servo"](v["force_servo"]))
    recorder = RecorderNode(v["recorder"], custom_data=custom)
    graph = LockstepGraph([*nodes, recorder])
    duration_s = _duration_s(exp)
    after: dict[str, int] = {}

    def stop() -> bool:
        if experiment.aborted or experiment.finished:
            after["n"] = after.get("n", 0) + 1
        return after.get("n", 0) > 100  # 0.1 s of the safe state in the bag

    interrupted = False
    try:
        graph.run(duration_s, progress, stop)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        graph.shutdown()
    stats = experiment.summary()  # the node ran in this process: no need to read the bag
    graph_name = "lockstep (CAN path)" if can else "lockstep"
    report = _report(name, setup, graph_name, stats, interrupted, bag)
    (out / "experiment.json").write_text(json.dumps(report, indent=2) + "\n")
    if interrupted:
        raise KeyboardInterrupt
    return ExcitationResult(out, bag, report)


def graph_of(
    mode: str, valve_side: tuple[str, str], container: bool = False
) -> list[tuple[str, str, str]]:
    """The launched graph of an experiment: recorder, experiment node, (force mode) the
    servo, then the valve side (the clock), with the start-up waits of :mod:`..graph`.

    ``container``: the valve side, the experiment node and the controllers in one process
    (as ``hydro launch``): it waits for the recorder on each topic it writes."""
    readers = {"force": 3, "watch": 4}.get(mode, 2)  # recorder + experiment (+ controllers)
    nodes = [("recorder", "recorder", "")]
    if mode == "watch":
        nodes += [
            ("experiment", "experiment", "r:/rig/joint_states=1"),
            ("balancer", "balancer", "w:/servo/force_ref=2;r:/rig/joint_states=1"),
            ("force_servo", "force_servo", "w:/valve/command=2;r:/servo/force_ref=1"),
        ]
    elif mode == "force":
        nodes += [
            ("experiment", "experiment", "w:/servo/force_ref=2;r:/rig/joint_states=1"),
            ("force_servo", "force_servo", "w:/valve/command=2;r:/servo/force_ref=1"),
        ]
    else:
        nodes.append(("experiment", "experiment", "w:/valve/command=2;r:/rig/joint_states=1"))
    wait = ";".join([f"w:{t.name}={readers}" for t in T.SENSOR_TOPICS] + ["r:/valve/command=1"])
    nodes.append((valve_side[0], valve_side[1], wait))
    if not container:
        return nodes
    written = [*T.SENSOR_TOPICS, T.VALVE_COMMAND]
    if mode in ("force", "watch"):
        written.append(T.FORCE_REF)
    return contained(
        nodes, ("experiment", "force_servo", "balancer"), ";".join(f"w:{t.name}=1" for t in written)
    )


def run_experiment_dds(
    out: Path,
    name: str,
    locked: bool = True,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    params: Any = None,
    say: Callable[[str], None] = print,
    valve: str = "plant",
    container: bool = True,
) -> ExcitationResult:
    """Experiment ``name`` in real time on DDS (``hydro launch``). ``valve``: ``plant`` (the
    SIL plant node), ``rig`` (the CAN driver on the configured bus: hardware) or
    ``rig-emulated`` (the driver on the emulated rig's bus, socketcand over loopback TCP).
    ``container``: the valve side, the experiment node and the controllers in one process
    (in-process delivery, as ``hydro launch``); else every node its own process."""
    from ..graph import EMULATOR
    from ..launcher import emulated_rig, launch
    from ..timing import off_time, timing_figures

    if valve not in ("plant", "rig", "rig-emulated"):
        raise ValueError(f"valve '{valve}': plant, rig or rig-emulated")
    out = Path(out)
    ov = _merge(experiment_overrides(name, locked), overrides or {})
    side = ("plant_sim", "plant_sim") if valve == "plant" else ("can_driver", "can_driver")
    clock = None
    graph = graph_of(ov["experiment"]["mode"], side, container)
    if valve == "rig-emulated":
        ov, port = emulated_rig(ov)
        say(f"CAN bus: socketcand on 127.0.0.1:{port}")
        graph.insert(0, EMULATOR)
        clock = EMULATOR[0]
    setup = load_setup(params, ov)
    exp = setup.values["experiment"]
    graph_name = {"plant": "dds", "rig": "rig (CAN)", "rig-emulated": "rig (emulated CAN)"}
    custom = run_metadata(
        setup,
        f"identification:{name}",
        {
            "lock_piston": repr(setup.values["plant_sim"]["lock_piston"]),
            "transport": f"dds, {graph_name[valve]}",
        },
    )
    res = launch(
        out,
        graph,
        _duration_s(exp),
        ov,
        custom,
        params,
        say=say,
        clock=clock,
        await_line={EMULATOR[0]: "serving the CAN bus"},
    )
    stats = res.stats.get("experiment", {})
    report = _report(name, setup, graph_name[valve], stats, res.exit_code == 130, res.bag)
    report["exit_message"] = res.message
    report["timing"] = timing_figures(res.stats)
    report["off_time"] = off_time(report["timing"])
    (out / "experiment.json").write_text(json.dumps(report, indent=2) + "\n")
    return ExcitationResult(out, res.bag, report)
