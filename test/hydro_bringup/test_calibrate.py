"""``hydro calibrate`` on the emulated rig: an uncalibrated rig's offsets and valve null are
measured, written as an overlay, and with it the driver publishes the true values."""

from __future__ import annotations

import json
import math
import re
import uuid

import pytest
import yaml

from hydro_bringup.cli import main
from hydro_bringup.experiments.runs import run_pendulum

from ..conftest import PARAMS

#: an uncalibrated rig: what its sensors read beside the truth, and its valve's null
RIG = {
    "cap_pressure_offset_pa": 35_000.0,
    "rod_pressure_offset_pa": -20_000.0,
    "piston_offset_m": 4.0e-4,
    "joint_offset_rad": math.radians(0.8),
    "pendulum_offset_rad": math.radians(-2.5),
    "valve_null_m": 1.2e-5,
}
ENCODER_RAD = 2 * math.pi / 16384


#: shorter than config/rig.yaml's steps (2 s of averages, 4 s each way): the test's time
SHORT = ["--set", "calibrate.average_s=1.0", "--set", "calibrate.null_sweep_s=2.0"]


def _emulated(*extra):
    rig = [a for k, v in RIG.items() for a in ("--set", f"rig_emulator.{k}={v!r}")]
    return [*rig, *SHORT, *extra]


def _calibrate(step, out, capsys, *extra):
    rc = main(["calibrate", step, "--emulate", "--json", "--out", str(out), *_emulated(*extra)])
    return rc, json.loads(capsys.readouterr().out.splitlines()[-1])


def test_both_steps_find_the_rigs_offsets_and_null_and_write_one_overlay(tmp_path, capsys):
    out = tmp_path / "calibration.yaml"
    rc, sensors = _calibrate("sensors", out, capsys)
    assert rc == 0 and sensors["calibration_error"] == "" and sensors["emulated"]
    rc, null = _calibrate("null", out, capsys)
    assert rc == 0 and null["calibration_error"] == ""
    values = yaml.safe_load(out.read_text())["can_driver"]["ros__parameters"]
    assert set(values) == set(RIG)  # both steps in one overlay
    # averaged over 2000 samples of a 2 kPa noise, 153 Pa quanta; one count of each sensor
    assert values["cap_pressure_offset_pa"] == pytest.approx(RIG["cap_pressure_offset_pa"], abs=300)
    assert values["rod_pressure_offset_pa"] == pytest.approx(RIG["rod_pressure_offset_pa"], abs=300)
    assert values["piston_offset_m"] == pytest.approx(RIG["piston_offset_m"], abs=1e-6)
    for key in ("joint_offset_rad", "pendulum_offset_rad"):
        assert values[key] == pytest.approx(RIG[key], abs=ENCODER_RAD)
    assert values["valve_null_m"] == pytest.approx(RIG["valve_null_m"], abs=0.5e-6)
    # the pressures lag the spool: the crossing on the way up lies above the one down
    report = null["calibration_report"]
    assert report["valve_null_up_m"] > values["valve_null_m"] > report["valve_null_down_m"]
    text = out.read_text()
    assert "# sensors: measured" in text and "# null: measured" in text
    # measured again through the calibrated driver: nothing left to correct
    again = tmp_path / "again.yaml"
    layered = ["--params", str(PARAMS), "--params", str(out)]
    for step in ("sensors", "null"):
        assert _calibrate(step, again, capsys, *layered)[0] == 0
    residual = yaml.safe_load(again.read_text())["can_driver"]["ros__parameters"]
    assert abs(residual["cap_pressure_offset_pa"]) < 300
    assert abs(residual["rod_pressure_offset_pa"]) < 300
    assert abs(residual["piston_offset_m"]) <= 1e-6
    assert abs(residual["joint_offset_rad"]) <= ENCODER_RAD
    assert abs(residual["pendulum_offset_rad"]) <= ENCODER_RAD
    assert abs(residual["valve_null_m"]) < 0.5e-6

    # with the overlay layered on the rig's parameters, the CAN path balances the pendulum
    # about the true upright and the valve's true null
    emulator = {"rig_emulator": dict(RIG)}
    r = run_pendulum(None, via_can=True, params=[PARAMS, out], overrides=emulator, record=False)
    assert r.summary["balanced"] is True and r.summary["settle_time_s"] <= 2.0


def test_the_driver_publishes_the_truth_with_the_overlay_and_the_reading_without():
    from hydro_bringup.setups import NODE_CLASSES, load_setup
    from hydro_runtime import topics as T
    from hydro_runtime.lockstep import LockstepGraph

    def run(driver):
        bus = {"can_interface": "virtual", "can_channel": f"cal-{uuid.uuid4().hex[:8]}"}
        s = load_setup(
            PARAMS,
            {
                "rig_emulator": {**RIG, **bus, "lock_piston": True},
                "can_driver": {**bus, "rx_thread": False, "arm_on_start": False, **driver},
            },
        )
        emu = NODE_CLASSES["rig_emulator"](s.values["rig_emulator"])
        drv = NODE_CLASSES["can_driver"](s.values["can_driver"])
        g = LockstepGraph([emu, drv], open_inputs=[T.VALVE_COMMAND.name])  # no servo
        got = {}
        g.tap(T.JOINT_STATES, lambda msg: got.update(js=list(msg.position)))
        g.tap(T.CAP_PRESSURE, lambda msg: got.update(cap=msg.fluid_pressure))
        g.run(0.05)
        truth = emu.plant.truth()
        g.shutdown()
        return got, truth

    got, truth = run({k: v for k, v in RIG.items()})
    assert got["js"][2] == pytest.approx(truth.pendulum_rad, abs=ENCODER_RAD)
    assert got["js"][1] == pytest.approx(truth.joint_rad, abs=ENCODER_RAD)
    assert got["cap"] == pytest.approx(truth.cap_pressure_pa, abs=10_000)
    got, truth = run({})  # uncalibrated: the reading, offsets and all
    assert got["js"][2] - truth.pendulum_rad == pytest.approx(
        RIG["pendulum_offset_rad"], abs=ENCODER_RAD
    )


def test_implausible_readings_fail_the_step_naming_the_sensor_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "calibration.yaml"
    # the pump still on: the pressures are far from zero gauge
    rc, res = _calibrate("sensors", out, capsys, "--set", "rig_emulator.pump_on=true")
    assert rc == 1 and not out.exists()
    assert re.search(r"p\+ \(cap\) pressure reads [1-7]\.\d{4} MPa where 0\.0000 MPa is",
                     res["calibration_error"])  # fmt: skip
    assert "beyond the plausible +-0.2000 MPa" in res["calibration_error"]
    # a null beyond the sweep: the load pressure never crosses zero
    rc, res = _calibrate("null", out, capsys, "--set", "rig_emulator.valve_null_m=8e-5")
    assert rc == 1 and not out.exists()
    assert "did not cross zero on the way up within +-50 um" in res["calibration_error"]
    # a pendulum that swings is not at rest in its jig
    rc, res = _calibrate(
        "sensors", out, capsys, "--set", "rig_emulator.lock_piston=false",
        "--set", "rig_emulator.pump_on=true", "--set", "rig_emulator.initial_pendulum_rad=0.3",
    )  # fmt: skip
    assert rc == 1 and "not steady" in res["calibration_error"]
