"""The headroom bench's judgement of a run, and the launch report's count of control messages
published but not recorded."""

from __future__ import annotations

from hydro_bringup.commands.launch import control_lost
from hydro_bringup.headroom import verdict

STATS = {
    "plant_sim": {"plant_ticks": 10001},
    "force_servo": {"servo_commands": 9990, "servo_stops": 2},
    "balancer": {"balancer_published": 10000},
}
ALL = {
    "/rig/pressure/cap": 10001,
    "/rig/pressure/rod": 10001,
    "/rig/joint_states": 10001,
    "/valve/command": 9992,
    "/servo/force_ref": 10000,
}


def test_lost_is_what_the_nodes_published_and_the_bag_lacks():
    assert control_lost(STATS, "plant_sim", ALL) == {}
    short = {**ALL, "/rig/joint_states": 9961, "/valve/command": 9990}
    assert control_lost(STATS, "plant_sim", short) == {
        "/rig/joint_states": 40,
        "/valve/command": 2,
    }
    assert control_lost(STATS, "plant_sim", None)["/servo/force_ref"] == 10000


def _quiet_run(**kw):
    run = {
        "late_fraction": 0.0003,
        "latency_p99_us": 310.0,
        "cpu_percent": {"control": 30.0, "recorder": 7.0},
        "expected_samples": 10000,
        "plant_ticks": 10001,
        "control_lost": {},
        "balanced": True,
        "settle_time_s": 1.0,
    }
    return {**run, **kw}


def test_a_quiet_run_meets_the_targets_or_says_which_it_missed():
    assert verdict(_quiet_run(), loaded=False) == []
    # a sample the servo skipped after a stall is late, not lost
    assert verdict(_quiet_run(late_fraction=0.0009), loaded=False) == []
    missed = verdict(
        _quiet_run(latency_p99_us=520.0, control_lost={"/valve/command": 3}, plant_ticks=9000),
        loaded=False,
    )
    assert len(missed) == 3
    assert any("p99" in m for m in missed) and any("lost" in m for m in missed)
    assert any("sampled 9000" in m for m in missed)
    assert verdict(_quiet_run(cpu_percent={"control": 45.0, "recorder": 20.0}), loaded=False)


def test_a_run_of_code_that_reports_no_publications_is_judged_by_its_bag_counts():
    old = _quiet_run(control_lost=None, min_control_topic_count=9998)
    assert verdict(old, loaded=False) == ["control samples 9998 < 10000"]
    assert verdict({**old, "min_control_topic_count": 10000}, loaded=False) == []


def test_a_loaded_run_keeps_late_within_1_percent_and_balances_within_2_s():
    assert verdict(_quiet_run(late_fraction=0.01, settle_time_s=2.0), loaded=True) == []
    assert verdict(_quiet_run(late_fraction=0.0101), loaded=True) == ["late 0.0101"]
    assert verdict(_quiet_run(late_fraction=None), loaded=True) == ["late None"]
    for missed in ({"balanced": False}, {"settle_time_s": 2.01}, {"settle_time_s": None}):
        assert verdict(_quiet_run(**missed), loaded=True) == [
            f"balanced {missed.get('balanced', True)}, settle {missed.get('settle_time_s', 1.0)}"
        ]
    # under load the quiet targets (p99, CPU, every sample) do not apply
    busy = _quiet_run(latency_p99_us=2000.0, cpu_percent={"control": 90.0}, plant_ticks=9000)
    assert verdict(busy, loaded=True) == []
    assert len(verdict(busy, loaded=False)) == 3


def test_the_emulated_rig_is_judged_by_the_loaded_targets_even_when_quiet():
    from hydro_bringup.headroom import judged_loaded

    assert judged_loaded(("sim",), loaded=False) is False
    assert judged_loaded(("sim",), loaded=True) is True
    assert judged_loaded(("rig", "--emulate"), loaded=False) is True
    assert judged_loaded(("rig", "--emulate"), loaded=True) is True


def test_another_checkout_runs_its_own_venv_when_it_has_one(tmp_path):
    """A checkout whose nodes differ from this one's cannot borrow this environment's entry
    points: with its own .venv its own hydro runs; without, its src/ shadows ours."""
    from hydro_bringup.headroom import Variant

    for pkg in ("hydro_model", "hydro_runtime"):
        (tmp_path / "src" / pkg).mkdir(parents=True)
        (tmp_path / "src" / pkg / "setup.py").write_text("")
    (tmp_path / "src" / "notes").mkdir()  # not a package: not on the path
    v = Variant("old", (), tmp_path)
    assert v.hydro() is None
    env = v.env()
    assert env is not None and env["PYTHONPATH"].split(":") == [
        str(tmp_path / "src" / "hydro_model"),
        str(tmp_path / "src" / "hydro_runtime"),
    ]
    own = tmp_path / ".venv" / "bin" / "hydro"
    own.parent.mkdir(parents=True)
    own.write_text("#!/bin/sh\n")
    assert v.hydro() == own and v.env() is None
    assert Variant("this").hydro() is None and Variant("this").env() is None
