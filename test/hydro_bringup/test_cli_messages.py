"""A first day at the rig: clear messages and exit codes instead of silent defaults."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hydro_bringup.cli import main

BIN = Path(sys.executable).parent


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["params", "check", "--set", "balancer.law=lqrr"], "--set balancer.KEY=VALUE"),
        (["params", "check", "--set", "force_servo.kp_1_s=-5"], "out of range"),
        (["params", "check", "--set", "srvo.kp_1_s=20"], "unknown node(s) srvo"),
        (["params", "check", "--set", "force_servo.kp=20"], "did you mean 'kp_1_s'"),
    ],
)
def test_params_check_applies_set(args, text, capsys):
    assert main(args) == 2
    assert text in " ".join(capsys.readouterr().err.split())


def test_unknown_set_node_stops_a_run_before_it_writes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "pendulum", "--out", str(out), "--set", "srvo.kp_1_s=20"]) == 2
    assert "unknown node(s) srvo" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_duration_must_be_positive(value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim", "pendulum", "--out", "x", "--duration", value])
    assert exc.value.code == 2
    assert "must be a finite number > 0" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args",
    [
        ["delay-margin", "--max-delay", "0", "--duration", "0.1"],
        ["results"],
        ["sim", "step", "--duration", "0.1"],
    ],
)
def test_nothing_the_user_had_is_replaced(args, tmp_path, capsys):
    out = tmp_path / "precious"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main([*args, "--out", str(out)]) == 2
    assert "pass --overwrite" in " ".join(capsys.readouterr().err.split())
    assert (out / "notes.txt").read_text() == "mine"


def test_analyze_writes_only_into_a_fresh_directory(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["sim", "step", "--duration", "0.2", "--out", str(run)]) == 0
    before = (run / "summary.json").read_text()
    assert main(["analyze", str(run / "bag"), "--out", str(run)]) == 2
    assert (run / "summary.json").read_text() == before
    assert main(["analyze", str(run / "bag"), "--out", str(tmp_path / "a"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["experiment"] == "step"


def test_launch_rig_without_a_can_device_fails_and_says_why(tmp_path):
    proc = subprocess.run(
        [str(BIN / "hydro"), "launch", "rig", "--duration", "1", "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    text = " ".join(proc.stderr.split())
    assert "no samples from the CAN bus: bus error: cannot open bus" in text


def test_analyze_names_a_truncated_file_and_uses_the_rest(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["sim", "pendulum", "--duration", "3", "--out", str(run)]) == 0
    capsys.readouterr()
    files = sorted((run / "bag").glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    assert len(files) == 3
    data = files[1].read_bytes()
    files[1].write_bytes(data[: len(data) // 3])
    assert main(["analyze", str(run / "bag"), "--out", str(tmp_path / "a"), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.splitlines()[-1])
    assert [d["file"] for d in summary["damaged_files"]] == [files[1].name]
    assert 2000 < summary["samples"] < 3000
    assert f"damaged bag file {files[1]}" in " ".join(captured.err.split())


@pytest.mark.parametrize(
    ("late", "stale", "problem", "warning"),
    [
        (0.0, 0, False, False),
        (0.019, 20, False, True),  # a loaded run: told, not failed
        (0.0, 700, True, False),  # F^d stale for 7 % of the run: failed
        (0.08, 0, True, False),
    ],
)
def test_realtime_shortfalls_warn_below_the_failure_limit(late, stale, problem, warning):
    from types import SimpleNamespace

    from hydro_bringup.commands.launch import _launch_problems, _launch_warnings

    res = SimpleNamespace(
        exit_code=0, message="finished", stats={"force_servo": {"servo_skipped_stale_ref": stale}}
    )
    summary = {"experiment": "pendulum", "balanced": True, "samples": 10000, "late_fraction": late}
    assert bool(_launch_problems(res, summary)) is problem
    assert bool(_launch_warnings(res, summary)) is warning
