"""The paper's two experiments on the SIL plant, as lockstep node graphs with a recorder.

* step:     piston locked at mid-stroke, ``F^d`` steps to ``force_n`` when control starts
* pendulum: the pendulum released from ``theta0``, balancer + servo from ``control_start_s``

Each writes ``OUT/bag`` (rosbag2, MCAP), ``OUT/summary.json`` (computed from the bag) and
figures in the manner of Figs. 6, 8 and 9.
"""

from __future__ import annotations

import gc
import json
import math
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.recorder_node import RecorderNode

from ..analysis import RunSeries, load_series, series_from_messages, summarize
from ..plots import run_figures
from ..setups import NODE_CLASSES, ParamsArg, Setup, load_setup

__all__ = [
    "CAN_VALVE_SIDE",
    "ExperimentResult",
    "lockstep_can",
    "pendulum_overrides",
    "run_metadata",
    "run_pendulum",
    "run_step",
    "set_custom",
]

CONTROL_START_S = 0.1  # the paper: control starts at t = 0.1 s


@dataclass(frozen=True)
class ExperimentResult:
    """Where a run wrote its outputs, and its summary (a run kept in memory: its series)."""

    out: Path
    bag: Path
    summary: dict[str, Any]
    figures: list[Path]
    series: RunSeries | None = None


def _merge(
    a: Mapping[str, Mapping[str, Any]], b: Mapping[str, Mapping[str, Any]]
) -> dict[str, dict[str, Any]]:
    out = {k: dict(v) for k, v in a.items()}
    for node, vals in b.items():
        out.setdefault(node, {}).update(vals)
    return out


def run_metadata(setup: Setup, experiment: str, extra: Mapping[str, str]) -> dict[str, str]:
    """What a bag's ``custom_data`` records about its run (``hydro analyze`` reads it)."""
    v = setup.values
    return {
        "experiment": experiment,
        "servo": v["force_servo"]["servo"],
        "rate_hz": repr(setup.rate_hz),
        "cap_area_m2": repr(v["plant_sim"]["cap_area_m2"]),
        "rod_area_m2": repr(v["plant_sim"]["rod_area_m2"]),
        "cap_stroke_m": repr(v["plant_sim"]["cap_stroke_m"]),
        "rod_stroke_m": repr(v["plant_sim"]["rod_stroke_m"]),
        "control_start_s": repr(v["force_servo"]["enable_after_s"]),
        "balancer_law": v["balancer"]["law"],
        "angle_limit_deg": repr(v["balancer"]["angle_limit_deg"]),
        "params_file": str(setup.path),
        **extra,
    }


def pendulum_overrides(servo: str, theta0_deg: float, law: str | None) -> dict[str, dict[str, Any]]:
    """Parameter overrides of the paper's pendulum run."""
    base: dict[str, dict[str, Any]] = {
        "plant_sim": {"initial_pendulum_rad": math.radians(theta0_deg)},
        "force_servo": {"servo": servo, "enable_after_s": CONTROL_START_S},
    }
    if law:
        base["balancer"] = {"law": law}
    return base


def set_custom(bag: Path, values: Mapping[str, str]) -> None:
    """Add entries to a finished bag's ``custom_data`` (run figures known only at the end)."""
    import yaml

    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    info["custom_data"] = {**(info.get("custom_data") or {}), **values}
    tmp = meta_path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    tmp.replace(meta_path)  # atomic: a reader sees the old or the new file, never half


def _run(
    experiment: str,
    reference_node: str,
    out: Path | None,
    duration_s: float,
    overrides: Mapping[str, Mapping[str, Any]],
    params: ParamsArg,
    progress: Callable[[float], None] | None,
    extra_custom: Mapping[str, str],
    valve_side: tuple[str, ...] = ("plant_sim",),
    record: bool = True,
) -> ExperimentResult:
    """One lockstep run. ``record``: write OUT/bag, summary.json and the figures (the
    summary from the bag); else keep the control topics in memory, no bag and no files
    (``out`` may be None; the summary from the same arrays, plus each node's counters)."""
    bag = Path(out) / "bag" if out is not None else Path()
    if record:
        if out is None:
            raise ValueError("a recorded run needs an output directory")
        if bag.exists():
            raise FileExistsError(f"{bag} exists; choose another --out or remove it")
        Path(out).mkdir(parents=True, exist_ok=True)
        overrides = _merge(overrides, {"recorder": {"bag_path": str(bag)}})
    setup = load_setup(params, overrides)
    v = setup.values
    custom = run_metadata(setup, experiment, extra_custom)
    nodes = [
        *(NODE_CLASSES[n](v[n]) for n in valve_side),
        NODE_CLASSES[reference_node](v[reference_node]),
        NODE_CLASSES["force_servo"](v["force_servo"]),
    ]
    recorder = RecorderNode(v["recorder"], custom_data=custom) if record else None
    graph = LockstepGraph([*nodes, recorder] if recorder is not None else nodes)
    kept: list[tuple[str, Any]] = []
    if recorder is None:
        for topic in T.CONTROL_TOPICS:
            graph.tap(topic, lambda msg, name=topic.name: kept.append((name, msg)))
    t0 = time.perf_counter()
    # the messages kept in memory are tens of thousands of small objects: the cyclic
    # collector would rescan them again and again (docs/robustness.md, speed of one run)
    collect = recorder is None and gc.isenabled()
    if collect:
        gc.disable()
    try:
        try:
            graph.run(duration_s, progress)
        finally:
            # the real-time factor includes finishing the bag (the recorder's share)
            graph.shutdown()
            rtf = graph.ticks * graph.tick_ns / 1e9 / (time.perf_counter() - t0)
            if recorder is not None and recorder.writer is not None:
                set_custom(bag, {"realtime_factor": repr(rtf)})
        series = series_from_messages(kept, custom) if recorder is None else None
    finally:
        # the graph (nodes, contexts, taps) is a reference cycle that holds the kept
        # messages: emptied here they go at once, not at a later full collection (in a
        # sweep: a long pause every few runs)
        kept.clear()
        if collect:
            gc.enable()
    if recorder is None:
        if series is None:
            raise RuntimeError(f"{experiment}: the run produced no complete sensor sample")
        summary = summarize(bag, rtf, series, with_stats=False)
        for node in nodes:
            summary.update({k: val for k, val in node.summary().items() if k != "loop"})
        return ExperimentResult(Path(out) if out is not None else Path(), bag, summary, [], series)
    assert out is not None
    series = load_series(bag)
    summary = summarize(bag, rtf, series)  # the nodes' own figures come from the bag too
    (Path(out) / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figures = run_figures(series, Path(out), summary)
    return ExperimentResult(Path(out), bag, summary, figures)


def run_step(
    out: Path | None,
    servo: str = "proposed",
    force_n: float = 500.0,
    duration_s: float = 1.0,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    params: ParamsArg = None,
    progress: Callable[[float], None] | None = None,
    record: bool = True,
) -> ExperimentResult:
    """Force step with the piston locked at mid-stroke (Fig. 8).

    The servo holds ``F^d = 0`` from ``t = 0`` and the reference steps at ``t = 0.1 s``, so
    both servos start the step from the same controlled steady state.
    """
    ov = _merge(
        {
            "plant_sim": {"lock_piston": True},
            "force_servo": {"servo": servo, "enable_after_s": 0.0},
            "force_step": {"force_step_n": force_n, "step_time_s": CONTROL_START_S},
        },
        overrides or {},
    )
    return _run(
        "step",
        "force_step",
        out,
        duration_s,
        ov,
        params,
        progress,
        {"force_ref_n": repr(float(force_n)), "step_time_s": repr(CONTROL_START_S)},
        record=record,
    )


#: the valve side in lockstep through the whole CAN path (emulated rig + driver)
CAN_VALVE_SIDE = ("rig_emulator", "can_driver")


def lockstep_can(
    overrides: Mapping[str, Mapping[str, Any]], prefix: str = "hydro"
) -> tuple[dict[str, dict[str, Any]], tuple[str, ...]]:
    """Overrides that put the emulated rig (the plant's values) and the CAN driver on a
    fresh python-can virtual bus, polled each tick and armed; and the valve-side nodes."""
    bus = {"can_interface": "virtual", "can_channel": f"{prefix}-{uuid.uuid4().hex[:8]}"}
    ov = _merge(
        overrides,
        {
            "rig_emulator": {**bus, **overrides.get("plant_sim", {})},
            "can_driver": {
                **bus,
                "rx_thread": False,
                "arm_on_start": True,  # the emulated rig arms itself
            },
        },
    )
    return ov, CAN_VALVE_SIDE


def run_pendulum(
    out: Path | None,
    servo: str = "proposed",
    theta0_deg: float = -16.0,
    duration_s: float = 10.0,
    law: str | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    params: ParamsArg = None,
    progress: Callable[[float], None] | None = None,
    via_can: bool = False,
    record: bool = True,
) -> ExperimentResult:
    """The paper's pendulum run: theta(0) = theta0, p+(0), p-(0) from the params file.

    ``via_can``: the emulated rig and the CAN driver on a python-can virtual bus instead of
    the plant node (the whole CAN path, frames and DBC included, in lockstep).
    """
    ov = _merge(pendulum_overrides(servo, theta0_deg, law), overrides or {})
    extra = {"theta0_deg": repr(float(theta0_deg))}
    valve_side: tuple[str, ...] = ("plant_sim",)
    if via_can:
        ov, valve_side = lockstep_can(ov)
        extra["transport"] = "lockstep, CAN (virtual bus)"
    return _run(
        "pendulum", "balancer", out, duration_s, ov, params, progress, extra, valve_side, record
    )
