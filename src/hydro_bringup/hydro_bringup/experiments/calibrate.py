"""``hydro calibrate``: one calibration step against the rig's bus (or the emulated rig), and
the parameter overlay it writes.

One process: the CAN driver (the CANopen master, its bus read in its tick) and the
calibration node (:mod:`hydro_can_driver.calibration_node`) in a lockstep graph paced by
the wall clock, so it runs against real devices without DDS or a launch; with ``emulate``
the emulated rig's devices join it on python-can's virtual bus, the graph unpaced (the
emulator is the clock). The emulated rig is put in the step's conditions: the mechanism
pinned, the pump off for ``sensors``, on for ``null``; ``--set rig_emulator.KEY=...`` of
its offsets (:data:`~hydro_can_driver.offsets.OFFSET_SPECS`) makes an uncalibrated rig.
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

from hydro_can_driver.calibration_node import CalibrationNode
from hydro_can_driver.offsets import OFFSET_SPECS
from hydro_runtime.lockstep import LockstepGraph

from ..setups import NODE_CLASSES, ParamsArg, load_setup

__all__ = ["CONDITIONS", "run_calibration", "write_overlay"]

#: what the operator must have done before each step
CONDITIONS = {
    "sensors": "pump off and the lines vented, the joint pinned in its reference pose, the "
    "pendulum upright in its jig",
    "null": "pump on at supply pressure, the joint still pinned (the cylinder's ports blocked)",
}
#: the driver section of the overlay
_DRIVER = "can_driver"


def run_calibration(
    step: str,
    params: ParamsArg = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    emulate: bool = False,
    progress: Callable[[float], None] | None = None,
) -> dict[str, Any]:
    """Run ``step`` (``sensors`` or ``null``); the calibration node's summary, with the
    parameter files used and the time it took on the graph's clock."""
    over = {k: dict(v) for k, v in (overrides or {}).items()}
    over.setdefault("calibrate", {})["step"] = step
    driver = {"rx_thread": False, "arm_on_start": False}
    if emulate:
        bus = {"can_interface": "virtual", "can_channel": f"calibrate-{uuid.uuid4().hex[:8]}"}
        pose = {"lock_piston": True, "pump_on": step == "null", "wait_for_driver_s": 0.0}
        over["rig_emulator"] = {**pose, **bus, **over.get("rig_emulator", {})}
        driver.update(bus)
    over[_DRIVER] = {**over.get(_DRIVER, {}), **driver}
    setup = load_setup(params, over)
    v = setup.values
    cal = CalibrationNode(v["calibrate"])
    nodes = [NODE_CLASSES[_DRIVER](v[_DRIVER]), cal]
    if emulate:
        nodes.insert(0, NODE_CLASSES["rig_emulator"](v["rig_emulator"]))
    c = v["calibrate"]
    if step == "sensors":
        budget = c["settle_s"] + c["average_s"] + 1.0
    else:
        budget = c["arm_timeout_s"] + c["settle_s"] + 2.5 * c["null_sweep_s"] + 1.0
    graph = LockstepGraph(nodes)
    try:
        graph.run(budget, progress, stop=lambda: cal.done, paced=not emulate)
    finally:
        graph.shutdown()
    out = cal.summary()
    if not cal.done:
        out["calibration_error"] = (
            f"no result within {budget:g} s: {cal.state}; the driver says "
            f"{cal.driver_says or 'nothing'}"
        )
    out["params"] = [str(p) for p in setup.paths]
    out["seconds"] = graph.ticks * graph.tick_ns / 1e9
    out["emulated"] = emulate
    return out


def write_overlay(path: Path, step: str, result: Mapping[str, float]) -> Path:
    """Merge ``result`` (driver parameters) into the overlay at ``path`` (a ROS 2 params
    file: created, or its ``can_driver`` values updated), with a line saying what ran."""
    known = {s.name for s in OFFSET_SPECS}
    unknown = sorted(set(result) - known)
    if unknown:
        raise ValueError(f"not calibration values: {', '.join(unknown)}")
    doc: dict[str, Any] = {}
    before = path.read_text() if path.is_file() else ""
    if before:
        doc = yaml.safe_load(before) or {}
        if not isinstance(doc, dict) or not isinstance(
            doc.get(_DRIVER, {}).get("ros__parameters", {}), dict
        ):
            raise ValueError(f"{path}: not a params overlay of `hydro calibrate`")
    values = doc.setdefault(_DRIVER, {}).setdefault("ros__parameters", {})
    values.update({k: float(f"{v:.6g}") for k, v in result.items()})
    when = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [line for line in before.splitlines() if line.startswith("# ")]
    if not lines:
        lines = [
            "# The CAN driver's calibration (`hydro calibrate`): layer it over the rig's "
            "parameters,",
            "#   hydro launch rig --params config/rig.yaml --params THIS_FILE",
        ]
    lines.append(f"# {step}: measured {when} ({CONDITIONS[step]})")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n" + yaml.safe_dump(doc, sort_keys=True))
    return path
