"""The judge of the real-time rig faults (:func:`judge_frames`): from bus frames alone, on
frames as the emulated devices and the driver put them on the wire."""

from __future__ import annotations

import pytest

from hydro_bringup.experiments.faults_rig import (
    _fail_safe_counts,
    _Frame,
    device_limit_ms,
    judge_frames,
)
from hydro_can_driver.cia import SPOOL_FULL_SCALE, ValveState

from ..conftest import PARAMS

MS = 1_000_000
T0 = 1_700_000_000 * 10**9  # wall-clock ns, as the frames carry


@pytest.fixture(scope="module")
def p():
    from hydro_bringup.setups import load_setup

    return load_setup(PARAMS).values["can_driver"]


def _valve(t_ns: int, state: ValveState, spool: int) -> _Frame:
    data = int(state).to_bytes(2, "little") + spool.to_bytes(2, "little", signed=True)
    return _Frame(t_ns, 0x181, data)


def _setpoint(t_ns: int, counts: int) -> _Frame:
    return _Frame(
        t_ns, 0x201, (0x7).to_bytes(2, "little") + counts.to_bytes(2, "little", signed=True)
    )


def _valve_run(p, fault_at_ms: float, spool_lag_ms: float) -> list[_Frame]:
    """1 kHz valve TPDOs: ACTIVE at 4000 counts, FAULT_DISABLED from ``fault_at_ms`` after
    T0, the actual spool at the fail-safe position ``spool_lag_ms`` later."""
    fs = _fail_safe_counts(p)
    out = []
    for k in range(-20, 40):
        t = T0 + k * MS
        if k < fault_at_ms:
            out.append(_valve(t, ValveState.ACTIVE, 4000))
        else:
            there = k >= fault_at_ms + spool_lag_ms
            out.append(_valve(t, ValveState.FAULT_DISABLED, fs if there else 2000))
    return out


def test_a_valve_at_fail_safe_within_the_deadline_passes(p):
    row = judge_frames("driver SIGKILL", 0, "driver", _valve_run(p, 6, 3), T0, None, p)
    assert row.to_safe_ms == 6.0 and row.limit_ms == p["setpoint_timeout_s"] * 1e3 + 2.0
    assert row.spool_at_fail_safe_ms == 9.0 and row.passed


def test_a_valve_late_to_fail_safe_fails(p):
    late = p["setpoint_timeout_s"] * 1e3 + 3
    row = judge_frames("driver SIGKILL", 0, "driver", _valve_run(p, late, 1), T0, None, p)
    assert row.to_safe_ms == late and not row.passed


def test_a_valve_that_stays_active_fails_and_says_so(p):
    frames = [_valve(T0 + k * MS, ValveState.ACTIVE, 4000) for k in range(-10, 40)]
    row = judge_frames("container SIGSTOP", 0, "control", frames, T0, T0 + 200 * MS, p)
    assert row.to_safe_ms is None and not row.passed
    assert "never reported a fail-safe state" in row.note


def test_frames_before_the_signal_do_not_count(p):
    frames = [_valve(T0 - 25 * MS, ValveState.FAULT_DISABLED, 0), *_valve_run(p, 4, 1)]
    frames.sort(key=lambda f: f.t_ns)
    row = judge_frames("driver SIGKILL", 0, "driver", frames, T0, None, p)
    assert row.to_safe_ms == 4.0


def test_a_valve_already_safe_at_the_signal_is_not_judged(p):
    """A rig that latched before the fault reports fail-safe at once: no time to safe."""
    frames = [_valve(T0 + k * MS, ValveState.FAULT_DISABLED, 0) for k in range(-20, 40)]
    row = judge_frames("driver SIGSTOP", 0, "driver", frames, T0, T0 + 200 * MS, p)
    assert row.to_safe_ms is None and not row.passed
    assert row.note.startswith("not judged: the valve FAULT_DISABLED before the fault")


def test_a_servo_freeze_is_judged_on_the_setpoints_and_the_resumption(p):
    safe = round(p["safe_spool_m"] / p["spool_limit_m"] * SPOOL_FULL_SCALE)
    frames = []
    for k in range(-10, 300):
        t = T0 + k * MS
        # the servo's commands, then the guard's safe setpoint 5 ms after the freeze, then
        # the servo's again 4 ms after SIGCONT (at 200 ms)
        frames.append(_setpoint(t, safe if 5 <= k < 204 else 3000 + k))
        frames.append(_valve(t, ValveState.ACTIVE, 3000))  # the valve follows throughout
    # a single setpoint that happens to equal the safe one is not "safe"
    frames[24] = _setpoint(T0 + 2 * MS, safe)
    row = judge_frames("servo SIGSTOP", 0, "servo", frames, T0, T0 + 200 * MS, p)
    assert row.to_safe_ms == 5.0 and row.back_after_resume_ms == 4.0 and row.passed
    never = [f if f.t_ns < T0 + 5 * MS else _setpoint(f.t_ns, safe) for f in frames]
    row = judge_frames("servo SIGSTOP", 0, "servo", never, T0, T0 + 200 * MS, p)
    assert not row.passed and "never back" in row.note


def _driver_run(p, react_at_ms: float, word: int = 0x7, off: int = 0) -> list[_Frame]:
    """The valve ACTIVE throughout; the driver's setpoints follow the servo, then from
    ``react_at_ms`` the safe setpoint (``off`` counts away: a slew limit on the way) with
    control word ``word``."""
    safe = round(p["safe_spool_m"] / p["spool_limit_m"] * SPOOL_FULL_SCALE) + off
    frames = []
    for k in range(-10, 100):
        t = T0 + k * MS
        if k < react_at_ms:
            frames.append(_setpoint(t, 3000 + k))
        else:
            data = word.to_bytes(2, "little") + safe.to_bytes(2, "little", signed=True)
            frames.append(_Frame(t, 0x201, data))
        frames.append(_valve(t, ValveState.ACTIVE, 3000))
    return frames


def test_device_fault_limits_are_each_detectors_own_time(p):
    cycle = 1e3 / p["rate_hz"]
    assert device_limit_ms("valve silent", p) == p["sensor_timeout_s"] * 1e3 + cycle + 2.0
    hb = p["heartbeat_timeout_s"] * 1e3
    assert device_limit_ms("valve heartbeat lost", p) == pytest.approx(hb + cycle + 2.0)
    frozen = (1 + p["frozen_pdo_cycles"]) * cycle  # from the first frozen PDO
    assert device_limit_ms("frozen pressure PDO", p) == pytest.approx(frozen + cycle + 2.0)
    assert device_limit_ms("valve EMCY", p) == device_limit_ms("bus-off", p) == 2 * cycle + 2


def test_a_device_fault_is_judged_on_the_drivers_frames(p):
    silent = judge_frames("valve silent", 0, "devices", _driver_run(p, 4), T0, None, p)
    assert silent.to_safe_ms == 4.0 and silent.passed  # the safe setpoint, still ACTIVE
    late = p["sensor_timeout_s"] * 1e3 + 5
    row = judge_frames("valve silent", 0, "devices", _driver_run(p, late), T0, None, p)
    assert row.to_safe_ms == late and not row.passed
    # a latch: the control word leaves ACTIVE (DISABLED: 0x1), the setpoint still on its way
    frames = _driver_run(p, 2, word=0x1, off=500)
    emcy = judge_frames("valve EMCY", 0, "devices", frames, T0, None, p)
    assert emcy.to_safe_ms == 2.0 and emcy.passed
    never = judge_frames("bus-off", 0, "devices", _driver_run(p, 1000), T0, None, p)
    assert not never.passed and never.note == "the driver never made the valve safe"


def test_the_operators_estop_is_judged_on_the_drivers_frames_within_100_ms(p):
    from hydro_bringup.experiments.faults_rig import ESTOP_WITHIN_MS, RIG_FAULTS

    assert ("operator e-stop", "operator", "console") in RIG_FAULTS
    assert ("hydro estop", "operator", "cli") in RIG_FAULTS
    # the e-stop latches: the control word leaves ACTIVE (DISABLED), the setpoint slewing
    row = judge_frames("operator e-stop", 0, "operator", _driver_run(p, 40, word=0x1, off=900),
                       T0, None, p)  # fmt: skip
    assert row.limit_ms == ESTOP_WITHIN_MS == 100.0
    assert row.to_safe_ms == 40.0 and row.passed
    never = judge_frames("operator e-stop", 0, "operator", _driver_run(p, 1000), T0, None, p)
    assert never.to_safe_ms is None and not never.passed
    # written after the run had ended (a slow start): not judged, not a failure of the rig
    frames = [f for f in _driver_run(p, 40) if f.t_ns < T0]
    late = judge_frames("operator e-stop", 0, "operator", frames, T0, None, p)
    assert late.note == "not judged: no frame after the fault (the run had ended)"
    from hydro_bringup.experiments.faults_rig import is_judged

    assert not is_judged(late.note) and is_judged(never.note) and is_judged(row.note)


@pytest.mark.realtime
def test_the_operator_console_disables_the_valve_on_the_bus_of_the_emulated_rig(tmp_path):
    """The resident operator console (`hydro operator`, started before the rig arms) against
    the real-time emulated rig, judged from a bus listener of its own: where the rig was
    running when the e-stop came (judged), Enable = 0 or the safe setpoint on the bus within
    100 ms of the key's write (26.7 ms at worst beside a CPU hog on the 2-core development
    machine: bench --only estop). The one-shot command (`hydro estop`, the campaign's
    "hydro estop") takes the same path from its write on; it runs in `make mutations` and
    the campaign, not here: on this machine class a process starting beside the rig delays
    the driver past the valve's 5 ms setpoint deadline, so the rig often latched while the
    command was still starting, and there was nothing left to judge."""
    from hydro_bringup.experiments.faults_rig import is_judged, run_rig_faults

    rows = run_rig_faults(tmp_path, runs=1, only=("operator e-stop",))
    assert [r.fault for r in rows] == ["operator e-stop"]
    judged = [r for r in rows if is_judged(r.note)]
    if not judged:
        pytest.skip(f"the e-stop's time: {'; '.join(r.note for r in rows)}")
    for row in judged:
        assert row.command_to_write_ms is not None and row.command_to_write_ms > 0
        assert row.passed and row.to_safe_ms <= 100.0, row
