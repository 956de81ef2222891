"""The paper's two experiments in SIL: acceptance figures, bags, summaries, analysis."""

from __future__ import annotations

import json
import math

import pytest
from rosbags.rosbag2 import Reader

from hydro_bringup.cli import main
from hydro_bringup.experiments.runs import run_pendulum, run_step
from hydro_runtime import topics as T

WALL_CLOCK_KEYS = {"realtime_factor"}
COMMON_KEYS = {"experiment", "servo", "rate_hz", "duration_s", "realtime_factor"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    return {
        ("pendulum", s): run_pendulum(base / f"pendulum_{s}", s)
        for s in ("proposed", "conventional")
    } | {("step", s): run_step(base / f"step_{s}", s) for s in ("proposed", "conventional")}


def test_pendulum_proposed_balances_within_2s(runs):
    s = runs[("pendulum", "proposed")].summary
    assert s["balanced"] is True
    assert s["settle_time_s"] <= 2.0
    assert s["max_abs_theta_deg_last_1s"] < 1.0


def test_step_proposed_steady_state_error(runs):
    s = runs[("step", "proposed")].summary
    assert s["force_ref_n"] == 500.0
    assert s["steady_state_error_rel"] <= 0.056


@pytest.mark.parametrize("exp", ["pendulum", "step"])
def test_conventional_runs_with_the_same_parameters_but_the_servo(runs, exp):
    """What every node ran with, read back from each bag (/hydro/parameters): the two runs
    of a pair differ in the servo and the bag path only."""
    from hydro_bringup.analysis import node_parameters

    a, b = runs[(exp, "proposed")], runs[(exp, "conventional")]
    pa, pb = node_parameters(a.bag), node_parameters(b.bag)
    assert set(pa) == set(pb) >= {"force_servo", "plant_sim"}
    assert pa["force_servo"]["servo"] == "proposed" and pb["force_servo"]["servo"] == "conventional"
    differ = {(node, key) for node in pa for key in pa[node] if pa[node][key] != pb[node].get(key)}
    assert differ == {("force_servo", "servo"), ("recorder", "bag_path")}
    assert pa["force_servo"]["kp_1_s"] == pb["force_servo"]["kp_1_s"] == 30.0
    assert b.summary["servo"] == "conventional"


def test_summary_keys(runs):
    for (exp, _), r in runs.items():
        s = json.loads((r.out / "summary.json").read_text())
        assert COMMON_KEYS <= set(s)
        if exp == "step":
            assert {
                "force_ref_n",
                "steady_state_error_n",
                "steady_state_error_rel",
                "rise_time_s",
                "overshoot_rel",
            } <= set(s)
        else:
            assert {
                "balanced",
                "settle_time_s",
                "max_abs_theta_deg_last_1s",
                "oscillations",
            } <= set(s)
        for fig in r.figures:
            assert fig.stat().st_size > 10_000


def test_bag_holds_every_control_sample(runs):
    r = runs[("pendulum", "proposed")]
    with Reader(r.bag) as reader:
        counts = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
    for topic in T.CONTROL_TOPICS:
        assert counts[topic.name] == 10_000


@pytest.mark.parametrize("key", [("pendulum", "proposed"), ("step", "conventional")])
def test_analyze_reproduces_the_run_summary(runs, key, tmp_path, capsys):
    """From the bag alone, every key of the run's summary.json, the nodes' own counters
    (latency, safe cycles, servo skips ...) included: they reach the bag as statistics."""
    r = runs[key]
    assert main(["analyze", str(r.bag), "--out", str(tmp_path), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    run = json.loads((r.out / "summary.json").read_text())
    assert {"safe_cycles", "servo_commands", "latency_p50_us", "plant_ticks"} <= set(run)
    assert {k: again.get(k) for k in run} == run
    assert math.isclose(again["realtime_factor"], r.summary["realtime_factor"])


def test_cli_sim_pendulum_prints_table_and_paths(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["sim", "pendulum", "--duration", "2", "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "settle_time_s" in text.out and "balanced" in text.out
    assert str(out / "bag") in text.err
    assert main(["sim", "pendulum", "--duration", "2", "--out", str(out)]) == 2  # no overwrite


def test_paper_law_is_selectable(tmp_path):
    r = run_pendulum(tmp_path / "paper", law="paper", duration_s=3.0)
    assert r.summary["balancer_law"] == "paper"
    assert "balanced" in r.summary


def test_proposed_i_removes_the_step_error_the_leak_leaves_and_balances(runs, tmp_path):
    """Integral action on C_f: the 500 N step's steady-state error below 0.5 % with the
    valve's null leakage in the plant (the proposed servo's is larger), and the pendulum
    caught from -16 deg."""
    from hydro_bringup.setups import load_setup

    assert load_setup(None).values["plant_sim"]["valve_null_leakage_m3_s"] > 0.0
    step = run_step(tmp_path / "step", "proposed_i").summary
    assert step["servo"] == "proposed_i"
    assert step["steady_state_error_rel"] < 0.005
    assert (
        step["steady_state_error_rel"]
        < runs[("step", "proposed")].summary["steady_state_error_rel"]
    )
    pend = run_pendulum(tmp_path / "pendulum", "proposed_i").summary
    assert pend["balanced"] is True and pend["settle_time_s"] <= 2.0


def test_the_same_seed_gives_the_same_bag_bytes(tmp_path):
    """Two recorded runs of one spec: every message of every topic byte for byte the same
    (read back with the mcap library), but the recorder's bag_path parameter."""
    from mcap.reader import make_reader

    def messages(out):
        run_step(out, "proposed", duration_s=0.3)
        got = []
        for f in sorted((out / "bag").glob("*.mcap")):
            with open(f, "rb") as fh:
                for _, channel, msg in make_reader(fh).iter_messages():
                    data = msg.data
                    if channel.topic == T.PARAMETERS.name and b"bag_path" in data:
                        data = data.replace(str(out).encode(), b"OUT")
                    got.append((channel.topic, msg.log_time, data))
        return got

    a, b = messages(tmp_path / "a"), messages(tmp_path / "b")
    assert len(a) > 5 * 300 and a == b
