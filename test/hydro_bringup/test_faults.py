"""The fault campaign: every fault detected, safe in time, nothing lost, recovered."""

from __future__ import annotations

import json

import pytest

from hydro_bringup.experiments.faults import FAULTS, run_campaign


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults")
    result = run_campaign(out)
    written = json.loads((out / "faults.json").read_text())
    assert [r["fault"] for r in written] == [f.name for f in FAULTS]
    return {r.fault: r for r in result}


def test_every_fault_passes(rows):
    failed = {name: r for name, r in rows.items() if not r.passed}
    assert not failed


#: faults whose detector waits longer than 5 ms: the heartbeat consumers' 50 ms after the
#: last heartbeat (up to 10 ms before the fault), 50 cycles of a frozen PDO; + 2 ms
SLOW = {"valve heartbeat lost (CAN)", "driver heartbeat lost (CAN)", "frozen pressure PDO (CAN)"}
#: a failed recorder: the e-stop within one split period (1 s)
SPLIT = {"recorder killed"}


def test_limits_are_the_ones_asked_for(rows):
    for name, r in rows.items():
        assert r.bag_readable, name
        if r.limit_ms is not None:
            # 5 ms, or a silent CAN device: the driver's 3 ms sensor timeout + 1 ms
            bound = 1000.0 if name in SPLIT else 52.0 if name in SLOW else 5.0
            assert r.time_to_safe_ms <= r.limit_ms <= bound, name
            assert r.max_spool_after_fault_m == 0.0, name
            assert r.recovered_after_reset, name
    assert rows["NaN on the cap pressure"].time_to_safe_ms <= 1.0  # the servo's explicit stop
    assert rows["valve EMCY (CAN)"].time_to_safe_ms == 0.0


def test_latched_faults_hold_until_the_reset(rows):
    for name in ("e-stop, then reset", "valve EMCY (CAN)", "bus-off (CAN)"):
        assert rows[name].max_spool_after_fault_m == 0.0 and rows[name].recovered_after_reset


def test_recorder_kill_loses_at_most_one_split_period(rows):
    r = rows["recorder killed"]
    assert r.detected and r.bag_readable and r.passed
    assert 0 < r.messages_lost  # the open file is lost: the test would notice a no-op kill
    # the valve side safe (the e-stop the recorder latched) at the recorder's next tick
    assert r.time_to_safe_ms <= 20.0 and r.recovered_after_reset


def test_backlog_is_dropped_not_applied(rows):
    r = rows["backlog of 50 old commands"]
    assert r.detected and "backlog dropped" in r.note


def _mutate(*patches):
    """Patches for the monkeypatch fixture: (target, attribute, replacement) each."""
    return [patches[i : i + 3] for i in range(0, len(patches), 3)]


def _detectors():
    """(fault, how its detector is taken out: parameter overrides or a patch)."""
    from hydro_can_driver.emulated import EmulatedValve
    from hydro_can_driver.node import CanDriverNode
    from hydro_runtime.bag import BackgroundBagWriter
    from hydro_runtime.safety import ValveGuard
    from hydro_servo.node import ServoNode

    guard_command = ValveGuard.command

    def no_range_check(self, u_m, *args):  # every command within the travel
        return guard_command(self, max(-self.limit_m, min(self.limit_m, u_m)), *args)

    def _blind_poll(self):  # nor does the recorder's tick hear of it
        pass

    def write_blind(self, topic, t_ns, data):  # the writer's death goes unnoticed
        self._buf.append((topic, t_ns, data))
        self._counts[topic] += 1
        if len(self._buf) >= self._batch:
            try:
                self._conn.send(self._buf)
            except OSError:
                pass
            self._buf = []

    servo_part = ServoNode._part

    def no_finite_check(self, stamp, index, value):  # a NaN becomes a plausible value
        return servo_part(
            self, stamp, index, value if value == value and abs(value) != float("inf") else 1.0
        )

    return [
        ("stale command (20 ms old sample)", {"plant_sim": {"command_timeout_s": 1.0}}),
        (
            "cap pressure topic silent",
            {"plant_sim": {"command_timeout_s": 1.0}, "force_servo": {"input_timeout_s": 1.0}},
        ),
        ("out-of-range valve command", _mutate(ValveGuard, "command", no_range_check)),
        ("NaN on the cap pressure", _mutate(ServoNode, "_part", no_finite_check)),
        # the guard latches, and the servo falls silent: two detectors, both taken out
        (
            "e-stop, then reset",
            _mutate(
                ValveGuard,
                "estop",
                lambda self, active: None,
                ServoNode,
                "_on_estop",
                lambda self, msg: None,
            ),
        ),
        (
            "recorder killed",
            _mutate(
                BackgroundBagWriter, "write", write_blind, BackgroundBagWriter, "poll", _blind_poll
            ),
        ),
        (
            "valve silent (CAN)",
            {"can_driver": {"sensor_timeout_s": 10.0, "heartbeat_timeout_s": 60.0}},
        ),
        ("garbled pressure PDOs (CAN)", {"can_driver": {"sensor_timeout_s": 10.0}}),
        # the valve's own fault reaction, the driver's EMCY consumer and its status check
        (
            "valve EMCY (CAN)",
            _mutate(
                EmulatedValve,
                "trip",
                lambda self, code, why, reg=0: None,
                CanDriverNode,
                "_on_emcy",
                lambda self, event: None,
            ),
        ),
        ("bus-off (CAN)", _mutate(CanDriverNode, "_error_frame", lambda self, frame: None)),
        ("error frames (CAN)", _mutate(CanDriverNode, "_error_frame", lambda self, frame: None)),
        ("valve heartbeat lost (CAN)", {"can_driver": {"heartbeat_timeout_s": 60.0}}),
        ("driver heartbeat lost (CAN)", _mutate(EmulatedValve, "_watch", lambda self, now: None)),
        ("frozen pressure PDO (CAN)", {"can_driver": {"frozen_pdo_cycles": 0}}),
    ]


@pytest.mark.parametrize("case", range(14), ids=lambda i: _detectors()[i][0])
def test_the_campaign_fails_a_fault_whose_detector_is_taken_out(case, tmp_path, monkeypatch):
    """The judge is judged: with the detector of a fault disabled (a parameter that puts it
    out of reach, or the code replaced), the campaign reports that fault as failed."""
    from hydro_bringup.experiments.faults import run_fault

    name, how = _detectors()[case]
    fault = next(f for f in FAULTS if f.name == name)
    overrides = None
    if isinstance(how, list):
        for patch in how:
            monkeypatch.setattr(*patch)
    else:
        overrides = how
    row = run_fault(fault, tmp_path / "f", overrides=overrides)
    assert not row.passed, row
