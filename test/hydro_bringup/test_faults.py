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


def test_limits_are_the_ones_asked_for(rows):
    for name, r in rows.items():
        assert r.bag_readable, name
        if r.limit_ms is not None:
            # 5 ms, or a silent CAN device: the driver's 3 ms sensor timeout + 1 ms
            assert r.time_to_safe_ms <= r.limit_ms <= 5.0, name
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


def test_backlog_is_dropped_not_applied(rows):
    r = rows["backlog of 50 old commands"]
    assert r.detected and "backlog dropped" in r.note
