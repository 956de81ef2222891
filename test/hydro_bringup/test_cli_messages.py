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
    for extra in ([], ["--overwrite"]):  # not even with --overwrite: no command wrote it
        assert main([*args, "--out", str(out), *extra]) == 2
        text = " ".join(capsys.readouterr().err.split())
        assert "holds files that no hydro command wrote" in text and "pass --overwrite" not in text
        assert (out / "notes.txt").read_text() == "mine"
    mine = tmp_path / "README.md"  # a file is never replaced, and --overwrite is not offered
    mine.write_text("mine")
    for extra in ([], ["--overwrite"]):
        assert main([*args, "--out", str(mine), *extra]) == 2
        text = " ".join(capsys.readouterr().err.split())
        assert "is a file, not a directory" in text and "--overwrite" not in text
        assert mine.read_text() == "mine"


def test_overwrite_replaces_a_run_directory_only(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "step", "--duration", "0.3", "--out", str(out)]) == 0
    assert (out / ".hydro-run").is_file()
    assert main(["sim", "step", "--duration", "0.3", "--out", str(out)]) == 2
    assert "holds an earlier run" in " ".join(capsys.readouterr().err.split())
    (out / "left-over.txt").write_text("x")  # inside a run directory: replaced with it
    assert main(["sim", "step", "--duration", "0.3", "--out", str(out), "--overwrite"]) == 0
    assert not (out / "left-over.txt").exists() and (out / "summary.json").is_file()


def test_analyze_writes_only_into_a_fresh_directory(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["sim", "step", "--duration", "0.2", "--out", str(run)]) == 0
    before = (run / "summary.json").read_text()
    assert main(["analyze", str(run / "bag"), "--out", str(run)]) == 2
    assert (run / "summary.json").read_text() == before
    assert main(["analyze", str(run / "bag"), "--out", str(tmp_path / "a"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["experiment"] == "step"
    # the run directory names its bag; a missing path and a foreign one each say what they are
    assert main(["analyze", str(run), "--out", str(tmp_path / "b"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["experiment"] == "step"
    assert main(["analyze", str(tmp_path / "nope"), "--out", str(tmp_path / "c")]) == 2
    assert "nope: no such file or directory" in " ".join(capsys.readouterr().err.split())
    assert main(["analyze", str(tmp_path / "a"), "--out", str(tmp_path / "d")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "is neither a rosbag2 directory (no metadata.yaml) nor a run directory" in err


@pytest.mark.realtime
def test_launch_rig_without_a_can_device_fails_and_says_why(tmp_path):
    proc = subprocess.run(
        [str(BIN / "hydro"), "launch", "rig", "--duration", "1", "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    text = " ".join(proc.stderr.split())
    # at start, naming interface and channel, not after the run's duration
    assert "exited with code 1 during start-up" in text
    assert "cannot open the CAN bus socketcan:can0" in text


@pytest.mark.realtime
def test_a_recorder_without_disk_space_stops_the_launch_at_start_and_says_why(tmp_path):
    """A node that refuses its parameters at start: the launch names it and its reason."""
    proc = subprocess.run(
        [str(BIN / "hydro"), "launch", "sim", "--duration", "1", "--out", str(tmp_path / "r"),
         "--set", "recorder.min_free_mb=1e7"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    text = " ".join(proc.stderr.split())
    assert proc.returncode == 1 and "node 'recorder' exited with code 2 during start-up" in text
    assert "MB free for" in text and "less than min_free_mb = 1e+07 MB" in text, text[-800:]


def test_a_recorder_without_disk_space_is_a_parameter_error_in_lockstep(tmp_path, capsys):
    args = ["sim", "pendulum", "--duration", "1", "--out", str(tmp_path / "r")]
    assert main([*args, "--set", "recorder.min_free_mb=1e7"]) == 2
    assert "parameter error: recorder:" in " ".join(capsys.readouterr().err.split())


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


@pytest.mark.parametrize(
    ("summary", "stats", "line"),
    [
        ({"balanced": False}, {}, "the pendulum was not balanced"),
        ({}, {"balancer": {"balancer_gave_up": True}}, "the balancer gave up"),
    ],
)
def test_a_run_that_did_not_balance_fails_and_says_why(summary, stats, line):
    from types import SimpleNamespace

    from hydro_bringup.commands.launch import _launch_problems

    res = SimpleNamespace(exit_code=0, message="finished", stats=stats)
    base = {"experiment": "pendulum", "balanced": True, "samples": 10000, "late_fraction": 0.0}
    assert any(p.startswith(line) for p in _launch_problems(res, {**base, **summary}))


@pytest.mark.realtime
def test_a_graph_that_never_gets_ready_is_not_reported_running(tmp_path):
    from hydro_bringup.launcher import launch

    mute = tmp_path / "mute_node"
    mute.write_text("#!/bin/sh\nexec sleep 60\n")  # never says "ready"
    mute.chmod(0o755)
    said: list[str] = []
    res = launch(
        tmp_path / "run",
        [("mute", str(mute), "")],
        1.0,
        {},
        {},
        say=said.append,
        ready_timeout_s=1.0,
    )
    assert res.exit_code == 1
    assert res.message.startswith("the graph did not start: 'mute' not ready within 1 s")
    assert not [s for s in said if "running" in s]


def _launch_and_interrupt(out: Path, after: str | None) -> subprocess.CompletedProcess[str]:
    """``hydro launch sim``, SIGINT once ``after`` is printed (None: at once)."""
    import signal
    import time

    proc = subprocess.Popen(
        [str(BIN / "hydro"), "launch", "sim", "--duration", "20", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        # as from a terminal: a runner started in the background (a shell's `&`) ignores
        # SIGINT, and a Python started with SIGINT ignored keeps it ignored until the
        # launcher sets its own handler
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stdout is not None
    seen = []
    t0 = time.monotonic()
    if after is None:
        time.sleep(1.0)
    else:
        for line in proc.stdout:
            seen.append(line)
            if after in line:
                time.sleep(1.0)
                break
    alive = proc.poll() is None
    t_signal = time.monotonic() - t0
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=120)
    # when each thing happened: a run that ended on its own instead shows why
    seen.append(f"\n[test: SIGINT {t_signal:.1f} s after the start, process alive: {alive}, "
                f"exited {time.monotonic() - t0:.1f} s after the start]\n")  # fmt: skip
    return subprocess.CompletedProcess(proc.args, proc.returncode, "".join(seen) + rest)


@pytest.mark.realtime
@pytest.mark.parametrize("after", ["all 2 processes running (4 nodes)", None])
def test_ctrl_c_says_interrupted_and_exits_130(after, tmp_path):
    res = _launch_and_interrupt(tmp_path / "run", after)
    text = " ".join(res.stdout.split())
    assert res.returncode == 130, text[-2500:]
    assert "interrupted" in text
    assert "None" not in text  # no table of figures that were never measured
    if after is not None:  # a bag of what ran, readable
        from hydro_runtime.bag import read_bag

        assert sum(1 for _ in read_bag(tmp_path / "run" / "bag", ["/rig/joint_states"])) > 0


@pytest.mark.realtime
def test_replay_names_a_truncated_file_and_plays_the_rest(tmp_path):
    import os

    run = tmp_path / "run"
    assert main(["sim", "step", "--duration", "2", "--out", str(run)]) == 0
    files = sorted((run / "bag").glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    files[0].write_bytes(files[0].read_bytes()[:5000])
    env = dict(os.environ, CYCLONEDDS_URI=(BIN.parents[1] / "config" / "cyclonedds.xml").as_uri())
    proc = subprocess.run(
        [
            str(BIN / "hydro"),
            "replay",
            str(run / "bag"),
            "--rate",
            "20",
            "--wait",
            "0",
            "--topics",
            "/rig/pressure/cap",
            "/rig/pressure/rod",
            "/rig/joint_states",
            "/valve/command",
            "/servo/force_ref",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    text = " ".join(proc.stderr.split())
    assert proc.returncode == 1 and "Traceback" not in text
    assert f"damaged bag file {files[0]}" in text and "the other files read on" in text
    published = int(text.split("published ")[1].split()[0])
    assert published >= 5000  # the second file's messages (1 s of five 1 kHz topics)


@pytest.mark.parametrize(
    "command", ["sim pendulum", "launch sim", "delay-margin", "faults", "identify"]
)
def test_help_shows_the_defaults(command, capsys):
    with pytest.raises(SystemExit):
        main([*command.split(), "--help"])
    text = capsys.readouterr().out
    assert "(default:" in text and "(default: None)" not in text


def test_delay_margin_prints_a_table_and_counts_its_runs(tmp_path, capsys, monkeypatch):
    from rich.progress import MofNCompleteColumn

    from hydro_bringup.commands import results

    bars = []
    real = results.progress

    def spy(count=False):
        bars.append(real(count))
        return bars[-1]

    monkeypatch.setattr(results, "progress", spy)
    out = tmp_path / "dm"
    args = ["delay-margin", "--max-delay", "1", "--duration", "0.3", "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "F^d late" in printed and "|---" not in printed  # a table, not raw markdown
    (bar,) = bars
    assert any(isinstance(c, MofNCompleteColumn) for c in bar.columns)
    (task,) = bar.tasks
    assert task.total == 4 and task.completed == 4  # 2 delays x 2 servos, n/4 shown


def test_the_operators_commands_start_without_the_rest_of_the_cli():
    """`hydro estop` and `hydro arm` parse and run from their own module: no model, numba or
    scipy import stands between the operator and the e-stop."""
    code = (
        "import sys\n"
        "from hydro_bringup.console import main\n"
        "for cmd in (['estop', '--help'], ['arm', '--help']):\n"
        "    try:\n"
        "        main(cmd)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = [m for m in ('numpy', 'scipy', 'numba', 'hydro_model', 'hydro_bringup.cli')\n"
        "         if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "--reset" in out.stdout and "--answer-s" in out.stdout  # both helps printed
    assert "HEAVY []" in out.stdout, out.stdout[-500:]


def test_the_cli_parses_and_helps_without_the_models():
    """`hydro --help` and every command's --help build the whole parser with no model,
    numba or scipy import (they come with the command that runs): the CLI answers at once."""
    code = (
        "import sys\n"
        "from hydro_bringup.cli import build_parser\n"
        "parser = build_parser()\n"
        "sub = next(a for a in parser._actions if a.dest == 'command')\n"
        "for name in sub.choices:\n"
        "    try:\n"
        "        parser.parse_args([name, '--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print('COMMANDS', len(sub.choices))\n"
        "heavy = [m for m in ('numpy', 'scipy', 'numba', 'hydro_model', 'hydro_plant_sim')\n"
        "         if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "COMMANDS 23" in out.stdout and "--servo" in out.stdout, out.stdout[-500:]
    assert "HEAVY []" in out.stdout, out.stdout[-500:]


def test_a_parameter_error_is_still_one_line_and_exit_2(tmp_path):
    """The CLI catches the model's ParamError without importing the model up front."""
    from hydro_bringup.cli import main

    assert main(["params", "check", "--set", "force_servo.kp_1_s=-5"]) == 2


@pytest.mark.realtime
def test_the_operator_console_beats_the_dead_man_and_its_end_latches_the_e_stop(tmp_path):
    """`hydro operator` on a graph whose valve side watches the operator's heartbeat: while
    the console runs the graph runs on; once it quits, the dead-man latches the e-stop. The
    2 s timeout is far past any stall of a busy 2-core machine (beats at 10 Hz)."""
    import time

    out = tmp_path / "run"
    graph = subprocess.Popen(
        [str(BIN / "hydro"), "launch", "sim", "--duration", "16", "--json", "--out", str(out),
         "--set", "plant_sim.operator_heartbeat_timeout_s=2.0"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    console = subprocess.Popen(
        [str(BIN / "hydro"), "operator", "--json", "--wait", "60"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert console.stdout is not None and console.stdin is not None
        ready = json.loads(console.stdout.readline())
        assert ready["event"] == "ready" and ready["readers"] >= 1, ready
        time.sleep(4.0)
        quit_ns = time.time_ns()
        console.stdin.write("q\n")
        console.stdin.flush()
        assert console.wait(timeout=30) == 0
        summary = json.loads(graph.communicate(timeout=120)[0].strip().splitlines()[-1])
    finally:
        for p in (console, graph):
            if p.poll() is None:
                p.kill()
    latches = [ln for ln in summary["latches"] if "operator heartbeat lost" in ln]
    assert latches, summary["latches"]
    stats = json.loads((out / "stats" / "plant_sim.json").read_text())
    first = stats["latches"][0]
    assert "operator heartbeat lost" in first["why"]
    assert first["t_ns"] > quit_ns  # not while the console was beating
