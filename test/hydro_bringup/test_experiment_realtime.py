"""``hydro experiment --graph rig --emulate``: the identification experiment in real time on
the emulated CAN rig (the driver on socketcand over loopback TCP, real Cyclone DDS, the valve
side, the experiment node and the controllers in one container process), fitted from its bag
as the lockstep bag of the same experiment is."""

from __future__ import annotations

import json

import pytest

from hydro_bringup.cli import main


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.splitlines()[0])


def test_a_real_time_chirp_on_the_emulated_rig_fits_as_in_lockstep(tmp_path, capsys):
    from mcap.reader import make_reader

    from hydro_runtime.topics import CAP_PRESSURE

    args = ["experiment", "chirp", "--excitation-s", "10", "--json"]
    rt, ls = tmp_path / "rt", tmp_path / "ls"
    assert main([*args, "--graph", "rig", "--emulate", "--out", str(rt)]) == 0
    rep = _json(capsys)
    assert rep["graph"] == "rig (emulated CAN)" and rep["finished"] and not rep["aborted"]
    assert main([*args, "--out", str(ls)]) == 0
    capsys.readouterr()
    n = 0
    for split in (rt / "bag").glob("*.mcap"):  # read back by the mcap library
        with split.open("rb") as f:
            n += sum(1 for _ in make_reader(f).iter_messages(topics=[CAP_PRESSURE.name]))
    assert n >= 10_000  # a sample every 1 ms through the chirp
    fits = {}
    for name, d in (("rt", rt), ("ls", ls)):
        assert main(["identify", str(d / "bag"), "--out", str(d / "fit.yaml"), "--json"]) == 0
        fits[name] = _json(capsys)
    got, ref = fits["rt"], fits["ls"]
    assert got["mean_coherence_in_band"] > 0.95
    assert got["u3"] == pytest.approx(ref["u3"], rel=0.03)
    # every command on its sample (epoch stamps): u1 as in lockstep, not 3-5 % low
    assert got["u1"] == pytest.approx(ref["u1"], rel=0.03)
    for side in ("cap", "rod"):  # b K per edge: a locked bag's products
        p_rt = got["chambers"][side]["products_bK_a_bK_b_bG"]
        p_ls = ref["chambers"][side]["products_bK_a_bK_b_bG"]
        assert p_rt[:2] == pytest.approx(p_ls[:2], rel=0.03), side
