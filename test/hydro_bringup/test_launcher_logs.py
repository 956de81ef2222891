"""The launcher's live view of the nodes' logs: each new warning or error line once, whole
lines only, the rest of a log left to the log."""

from __future__ import annotations

from hydro_bringup.launcher import NodeProc, _LogFollower


def test_each_new_warning_or_error_line_is_said_once_and_only_whole(tmp_path):
    a, b = tmp_path / "plant_sim.log", tmp_path / "force_servo.log"
    a.write_text("plant_sim: ready\n[warn] [plant_sim] first\n[info] [plant_sim] chatter\n")
    procs = [NodeProc("plant_sim", "x", {}, log=a), NodeProc("force_servo", "x", {}, log=b),
             NodeProc("no_log", "x", {})]  # fmt: skip
    follow = _LogFollower()
    assert follow.new(procs) == ["[warn] [plant_sim] first"]  # b not there yet: no error
    with a.open("a") as f:
        f.write("[error] [plant_sim] second\n[warn] [plant_sim] half a li")
    b.write_text("[warn] [force_servo] third\n")
    assert follow.new(procs) == ["[error] [plant_sim] second", "[warn] [force_servo] third"]
    assert follow.new(procs) == []
    with a.open("a") as f:
        f.write("ne\n")
    assert follow.new(procs) == ["[warn] [plant_sim] half a line"]
