"""The real-time rig campaign is judged too: with a fault's detector taken out (a parameter
that puts it out of reach, or its code made to do nothing in the processes of the graph:
``test/mutation/sitecustomize.py``), `hydro faults --realtime --graph rig --emulate`
reports that fault as failed (against the shipped configuration's limit), from the bus
alone.

One real-time run each, 10-25 s: ``make mutations`` runs them (not part of ``make test``).
A run in which the rig had latched before the fault (a stalled machine) cannot show
anything: it is tried again, up to three times, then skipped with its notes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hydro_bringup.experiments.faults_rig import RIG_FAULTS, is_judged, limit_ms

from ..conftest import PARAMS

HARNESS = Path(__file__).resolve().parents[1] / "mutation"
TRIES = 3

WATCHDOGS = "hydro_can_driver.emulated:EmulatedValve._watch"  # the valve's own deadlines
#: a silent sensor: the driver's sensor timeout, and the chain behind it (no sample: the
#: servo stops, or computes nothing and the driver's command timeout acts)
SILENT = {
    "can_driver": {
        "sensor_timeout_s": 10.0,
        "heartbeat_timeout_s": 60.0,
        "command_timeout_s": 10.0,
    },
    "force_servo": {"input_timeout_s": 10.0},
}

#: fault -> its detector taken out: parameter overrides per node, or methods made to do
#: nothing (``module:Class.method``)
DETECTORS: dict[str, dict[str, Any] | str] = {
    "driver SIGKILL": WATCHDOGS,
    "driver SIGSTOP": WATCHDOGS,
    "container SIGKILL": WATCHDOGS,
    "container SIGSTOP": WATCHDOGS,
    "servo SIGSTOP": {"can_driver": {"command_timeout_s": 10.0}},
    "valve silent": SILENT,
    "pressure sensors silent": SILENT,
    "position sensors silent": SILENT,
    "valve heartbeat lost": {"can_driver": {"heartbeat_timeout_s": 60.0}},
    "frozen pressure PDO": {"can_driver": {"frozen_pdo_cycles": 0}},
    # the valve's own fault reaction and the driver's EMCY consumer
    "valve EMCY": "hydro_can_driver.emulated:EmulatedValve.trip,"
    "hydro_can_driver.node:CanDriverNode._on_emcy",
    "bus-off": "hydro_can_driver.node:CanDriverNode._error_frame",
    # the guard's latch, and the servo falling silent on it: two detectors, both out
    "operator e-stop": "hydro_runtime.safety:ValveGuard.estop,hydro_servo.node:ServoNode._on_estop",
    "hydro estop": "hydro_runtime.safety:ValveGuard.estop,hydro_servo.node:ServoNode._on_estop",
}


def test_every_fault_of_the_rig_campaign_has_a_mutation():
    assert set(DETECTORS) == {name for name, _, _ in RIG_FAULTS}


def _python(code: str, mutations: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(HARNESS), HYDRO_MUTATIONS=mutations)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


def test_the_harness_makes_a_named_method_do_nothing_where_its_module_is_imported():
    probe = (
        "import sys; from hydro_can_driver.node import CanDriverNode as C; "
        "print(C._error_frame(None, 1), C._on_emcy.__name__)"
    )
    out = _python(probe, DETECTORS["bus-off"])
    assert out.returncode == 0 and out.stdout.split() == ["None", "_on_emcy"], out.stderr
    # a process that does not import the module does not import it for the harness
    out = _python("import sys; print('hydro_can_driver.node' in sys.modules)", DETECTORS["bus-off"])
    assert out.stdout.strip() == "False", out.stderr
    # a mutation that misses says so
    out = _python("import hydro_can_driver.node", "hydro_can_driver.node:CanDriverNode._nope")
    assert out.returncode != 0 and "_nope" in out.stderr


@pytest.mark.realtime
@pytest.mark.mutation
@pytest.mark.parametrize("fault", list(DETECTORS))
def test_the_campaign_fails_a_fault_whose_detector_is_taken_out(fault, tmp_path, monkeypatch):
    from hydro_bringup.experiments.faults_rig import run_rig_faults

    how = DETECTORS[fault]
    overrides = how if isinstance(how, dict) else None
    if isinstance(how, str):
        path = os.pathsep.join(filter(None, [str(HARNESS), os.environ.get("PYTHONPATH")]))
        monkeypatch.setenv("PYTHONPATH", path)
        monkeypatch.setenv("HYDRO_MUTATIONS", how)
    # the campaign's limits follow the run's parameters: a detector put out of reach by one
    # is judged against the shipped configuration's limit
    from hydro_bringup.setups import load_setup

    target = next(t for name, t, _ in RIG_FAULTS if name == fault)
    shipped = limit_ms(fault, target, load_setup(PARAMS).values["can_driver"])
    notes = []
    for k in range(TRIES):
        (row,) = run_rig_faults(tmp_path / str(k), runs=1, only=(fault,), overrides=overrides)
        if is_judged(row.note):
            assert not row.passed or row.to_safe_ms > shipped, (row, shipped)
            return
        notes.append(row.note)
    pytest.skip(f"{fault}: no run could be judged: {'; '.join(notes)}")
