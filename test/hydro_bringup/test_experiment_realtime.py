"""``hydro experiment --graph rig --emulate``: the identification experiment in real time on
the emulated CAN rig (the driver on socketcand over loopback TCP, real Cyclone DDS, the valve
side, the experiment node and the controllers in one container process), fitted from its bag
as the lockstep bag of the same experiment is.

On any machine: the graph comes up, runs the chirp to its end, every sample the driver
published is in the bag and the fit takes every command at its own sample. Where the run
kept real time (its own timing figures): the fit agrees with lockstep."""

from __future__ import annotations

import json

import pytest

from hydro_bringup.cli import main

from ..realtime import judged_on_time, judged_recorded

#: real-time graphs: run one at a time, after the rest (Makefile)
pytestmark = pytest.mark.realtime


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.splitlines()[0])


def test_a_real_time_chirp_on_the_emulated_rig_fits_as_in_lockstep(tmp_path, capsys):
    from mcap.reader import make_reader

    from hydro_bringup.analysis import load_series
    from hydro_bringup.experiments.fit_bag import command_match
    from hydro_runtime.topics import CAP_PRESSURE, VALVE_COMMAND

    args = ["experiment", "chirp", "--excitation-s", "10", "--json"]
    rt, ls = tmp_path / "rt", tmp_path / "ls"
    assert main([*args, "--graph", "rig", "--emulate", "--out", str(rt)]) == 0
    rep = _json(capsys)
    assert rep["graph"] == "rig (emulated CAN)" and rep["finished"] and not rep["aborted"]
    assert rep["exit_message"] == "finished"
    assert main([*args, "--out", str(ls)]) == 0
    capsys.readouterr()
    counts = {CAP_PRESSURE.name: 0, VALVE_COMMAND.name: 0}
    for split in (rt / "bag").glob("*.mcap"):  # read back by the mcap library
        with split.open("rb") as f:
            for _, channel, _ in make_reader(f).iter_messages(topics=list(counts)):
                counts[channel.topic] += 1
    driver = json.loads((rt / "stats" / "can_driver.json").read_text())
    # every command on its own sample, also with epoch stamps (float64 holds them to 256 ns
    # only; computed through it, a tenth of the commands missed their sample). A recorder
    # starved of CPU loses messages: a command may then miss its sample, but never more
    # commands than samples are missing
    match = command_match(load_series(rt / "bag"))
    lost_samples = driver["samples"] - counts[CAP_PRESSURE.name]
    assert match["commands"] > 0 and 0 <= lost_samples
    assert match["commands"] - match["on_own_sample"] <= lost_samples
    ref_match = command_match(load_series(ls / "bag"))
    assert ref_match["on_own_sample"] == ref_match["commands"]
    with judged_recorded(rep, "every published sample in the bag"):
        assert match["commands"] > 5000  # a starved recorder keeps fewer (2348 seen)
        assert counts[CAP_PRESSURE.name] == driver["samples"] > 10_000
        assert match["on_own_sample"] == match["commands"]
    fits = {}
    for name, d in (("rt", rt), ("ls", ls)):
        assert main(["identify", str(d / "bag"), "--out", str(d / "fit.yaml"), "--json"]) == 0
        fits[name] = _json(capsys)
    got, ref = fits["rt"], fits["ls"]
    assert got["commands"][0] == match
    # the fit needs the excitation as planned: a run off time excites what it could
    with judged_on_time(rep, "the fit against lockstep"):
        assert got["mean_coherence_in_band"] > 0.95
        assert got["u3"] == pytest.approx(ref["u3"], rel=0.03)
        assert got["u1"] == pytest.approx(ref["u1"], rel=0.03)
        for side in ("cap", "rod"):  # b K per edge: a locked bag's products
            p_rt = got["chambers"][side]["products_bK_a_bK_b_bG"]
            p_ls = ref["chambers"][side]["products_bK_a_bK_b_bG"]
            assert p_rt[:2] == pytest.approx(p_ls[:2], rel=0.03), side
