"""The paper's two experiments in SIL: acceptance figures, bags, summaries, analysis."""

from __future__ import annotations

import itertools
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


def _from_the_bag(bag) -> dict:
    """The summary's figures recomputed here from the bag alone, read with the mcap library
    (not hydro's reader) and decoded with rosbags, by the definitions docs/results.md gives:
    settle time (|theta| < 1 deg from then on), sign changes of theta from the control start
    to it, the largest |theta| of the last second, the joint's largest |phi|, balanced (settled
    at least 1 s before the end, |theta| under 1 deg in the last second, never past the
    balancer's angle limit); the force step's error (mean F of the last 0.2 s against F^d)
    and overshoot (past the span from the force at the step)."""
    import numpy as np
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    cap, rod, js, params = {}, {}, {}, {}
    for f in sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1])):
        with f.open("rb") as fh:
            for schema, channel, msg in make_reader(fh).iter_messages():
                m = store.deserialize_cdr(msg.data, schema.name)
                if channel.topic == T.PARAMETERS.name:
                    params[m.node.lstrip("/")] = {p.name: p.value for p in m.new_parameters}
                    continue
                if not hasattr(m, "header"):
                    continue
                st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                if channel.topic == T.CAP_PRESSURE.name:
                    cap[st] = m.fluid_pressure
                elif channel.topic == T.ROD_PRESSURE.name:
                    rod[st] = m.fluid_pressure
                elif channel.topic == T.JOINT_STATES.name:
                    js[st] = np.array(m.position)
    stamps = sorted(set(cap) & set(rod) & set(js))
    t = (np.array(stamps) - stamps[0]) / 1e9
    plant = params["plant_sim"]
    force = np.array(
        [plant["cap_area_m2"].double_value * cap[s] - plant["rod_area_m2"].double_value * rod[s]
         for s in stamps]
    )  # fmt: skip
    out = {"samples": len(stamps)}
    if "force_step" in params:
        step = params["force_step"]
        f_ref = step["force_step_n"].double_value
        last = t >= t[-1] - 0.2
        out["steady_state_error_n"] = abs(float(force[last].mean()) - f_ref)
        after = t >= step["step_time_s"].double_value
        f0 = force[after][0]
        out["overshoot_rel"] = max(0.0, float((force[after] - f0).max() / (f_ref - f0)) - 1.0)
        return out
    theta = np.degrees([js[s][2] for s in stamps])
    phi = np.degrees([js[s][1] for s in stamps])
    outside = [i for i, th in enumerate(theta) if abs(th) >= 1.0]
    settle = float(t[outside[-1] + 1]) if outside and outside[-1] + 1 < t.size else None
    if not outside:
        settle = float(t[0])
    start = params["force_servo"]["enable_after_s"].double_value
    window = theta[(t >= start) & (t <= (settle if settle is not None else t[-1]))]
    signs = [np.sign(x) for x in window if np.sign(x) != 0]
    limit = params["balancer"]["angle_limit_deg"].double_value
    max_last = float(np.abs(theta[t >= t[-1] - 1.0]).max())
    out.update(
        settle_time_s=settle,
        oscillations=sum(a != b for a, b in itertools.pairwise(signs)),
        max_abs_theta_deg_last_1s=max_last,
        max_abs_joint_deg=float(np.abs(phi).max()),
        balanced=bool(
            settle is not None
            and max_last < 1.0
            and not (np.abs(theta) > limit).any()
            and t[-1] - settle >= 1.0
        ),
    )
    return out


@pytest.mark.parametrize("key", [("pendulum", "proposed"), ("step", "conventional")])
def test_the_summary_holds_what_the_bag_holds(runs, key):
    """summary.json against the figures recomputed from the bag by other code (above)."""
    r = runs[key]
    run = json.loads((r.out / "summary.json").read_text())
    for k, v in _from_the_bag(r.bag).items():
        assert run[k] == (pytest.approx(v, rel=1e-9) if isinstance(v, float) else v), k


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
    out = tmp_path / ("a-long-directory-name-" * 4) / "demo"  # longer than a terminal line
    assert main(["sim", "pendulum", "--duration", "2", "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "settle_time_s" in text.out and "balanced" in text.out
    assert str(out / "bag") in text.err
    assert main(["sim", "pendulum", "--duration", "2", "--out", str(out)]) == 2  # no overwrite


def test_paper_law_is_selectable(tmp_path):
    """The paper's law F^d = K_theta theta runs (the bag records it) and, as docs/results.md
    finds for every K_theta, does not keep the SIL pendulum up: the balancer gives up."""
    from hydro_bringup.analysis import node_parameters

    r = run_pendulum(tmp_path / "paper", law="paper", duration_s=3.0)
    assert r.summary["balancer_law"] == "paper"
    assert node_parameters(r.bag)["balancer"]["law"] == "paper"
    assert r.summary["balanced"] is False and r.summary["balancer_gave_up"] is True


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
    (read back with the mcap library), but the recorder's bag_path parameter; a run with
    another sensor-noise seed differs in its sensor samples."""
    from mcap.reader import make_reader

    def messages(out, seed=1):
        run_step(out, "proposed", duration_s=0.3, overrides={"plant_sim": {"seed": seed}})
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
    c = messages(tmp_path / "c", seed=2)
    caps = [[d for topic, _, d in run if topic == T.CAP_PRESSURE.name] for run in (a, c)]
    assert len(caps[0]) == len(caps[1]) == 300
    assert sum(x != y for x, y in zip(*caps, strict=True)) > 250  # the noise differs
