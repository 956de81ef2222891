"""The experiment node on the SIL plant (lockstep, recorded): it excites within its envelope,
aborts to the safe spool at once when the rig leaves it, and says why."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hydro_bringup.experiments.excite import run_experiment
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.bag import read_bag
from hydro_servo.excitation import Excitation

MS = 1_000_000


def _commands(bag):
    """(stamp, spool or None for the explicit stop) of every valve command."""
    out = []
    for rec in read_bag(bag, [T.VALVE_COMMAND.name]):
        pos = rec.msg.position
        out.append((m.stamp_ns(rec.msg), float(pos[0]) if len(pos) else None))
    return out


def _samples(bag):
    cap, rod, js = {}, {}, {}
    for rec in read_bag(bag, [t.name for t in T.CONTROL_TOPICS[:3]]):
        st = m.stamp_ns(rec.msg)
        if rec.topic == T.CAP_PRESSURE.name:
            cap[st] = rec.msg.fluid_pressure
        elif rec.topic == T.ROD_PRESSURE.name:
            rod[st] = rec.msg.fluid_pressure
        else:
            js[st] = rec.msg.position[0]
    return [(st, cap[st], rod[st], js[st]) for st in sorted(set(cap) & set(rod) & set(js))]


@pytest.mark.parametrize(
    ("name", "locked", "experiment", "violates", "reason"),
    [
        (  # a large spool step on a locked piston: the pressures run to the rails
            "steps",
            True,
            {"spool_amplitude_m": 1e-4, "hold_gain_1_s": 0.0, "start_s": 0.05},
            lambda s, e: (
                max(s[1], s[2]) > e["envelope_max_pressure_pa"]
                or min(s[1], s[2]) < e["envelope_min_pressure_pa"]
            ),
            "MPa",
        ),
        (  # the piston free: it moves past a 1 mm stroke window
            "steps",
            False,
            {"spool_amplitude_m": 1e-4, "envelope_stroke_m": 1e-3, "start_s": 0.05},
            lambda s, e: abs(s[3]) > e["envelope_stroke_m"],
            "piston at",
        ),
        (  # longer than allowed
            "chirp",
            True,
            {"excitation_s": 2.0, "envelope_duration_s": 0.3},
            lambda s, e: False,
            "duration limit 0.3 s",
        ),
    ],
    ids=["pressure", "stroke", "duration"],
)
def test_leaving_the_envelope_aborts_to_the_safe_spool_within_5_ms(
    tmp_path, name, locked, experiment, violates, reason
):
    res = run_experiment(tmp_path / "x", name, locked, {"experiment": experiment})
    report = json.loads((tmp_path / "x" / "experiment.json").read_text())
    assert reason in report["aborted"] and not report["finished"]
    env = {**report["envelope"]}
    samples = _samples(res.bag)
    t0 = samples[0][0]
    if reason.startswith("duration"):
        first_bad = t0 + round(env["envelope_duration_s"] * 1e9) + MS  # the first one past it
    else:
        first_bad = next(s[0] for s in samples if violates(s, env))
    cmds = _commands(res.bag)
    first_stop = next(t for t, u in cmds if u is None and t >= t0 + 1)
    assert 0 <= first_stop - first_bad <= 5 * MS
    assert all(u is None for t, u in cmds if t >= first_stop)  # it stays stopped
    # the e-stop is latched: the plant holds its safe state until a reset
    estops = [rec.msg.data for rec in read_bag(res.bag, [T.ESTOP.name])]
    assert estops == [True]
    assert abs(report["abort_time_s"] - (first_bad - t0) / 1e9) <= 0.005


def test_a_chirp_in_the_envelope_runs_to_its_end(tmp_path):
    res = run_experiment(tmp_path / "x", "chirp", True, {"experiment": {"excitation_s": 2.0}})
    r = res.report
    assert r["finished"] and not r["aborted"]
    u = np.array([u for _, u in _commands(res.bag) if u is not None])
    assert u.size >= 2400 and 0.5e-5 < np.max(np.abs(u)) < 1.5e-5  # amplitude + weak hold
    p = np.array([s[1] for s in _samples(res.bag)])
    assert 0.5e6 < p.min() and p.max() < 6.5e6


def test_force_chirp_drives_the_reference_through_the_servo(tmp_path):
    res = run_experiment(tmp_path / "x", "force-chirp", True, {"experiment": {"excitation_s": 1.0}})
    assert res.report["finished"] and res.report["mode"] == "force"
    ref = np.array([rec.msg.wrench.force.x for rec in read_bag(res.bag, [T.FORCE_REF.name])])
    assert ref.size > 1000 and np.ptp(ref) == pytest.approx(200.0, rel=0.05)
    servo_cmds = [u for _, u in _commands(res.bag) if u is not None]
    assert len(servo_cmds) > 1000  # the servo commanded the valve


@pytest.mark.parametrize("kind", ["chirp", "steps", "prbs"])
def test_excitation_signals_stay_within_their_amplitude(kind):
    e = Excitation(kind, 2.0, 1.0, f_start_hz=1.0, f_stop_hz=50.0, prbs_bit_s=0.002)
    x = np.array([e.sample(k / 1000) for k in range(1200)])
    assert np.max(np.abs(x)) <= 2.0 and np.all(x[1000:] == 0.0)
    if kind == "prbs":
        assert set(np.unique(x[:1000])) == {-2.0, 2.0}
    if kind == "steps":
        assert sorted(set(x[:1000])) == [-2.0, 2.0]  # two 0.5 s levels in the first second


def test_chirp_sweeps_exponentially():
    e = Excitation("chirp", 1.0, 10.0, f_start_hz=1.0, f_stop_hz=100.0)
    assert e.frequency_hz(0.0) == pytest.approx(1.0)
    assert e.frequency_hz(5.0) == pytest.approx(10.0)
    assert e.frequency_hz(10.0) == pytest.approx(100.0)
