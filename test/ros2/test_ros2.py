"""Against real ROS 2 Jazzy (/opt/ros/jazzy): colcon, ros2 run, ros2 launch, rclpy, ros2cli.

Skipped where ROS 2 is not installed; `.ci/run` installs ../shared/ros2 first, so CI runs
them. The workspace is built once per module with plain `colcon build` (no flags) and the
project's .venv first on PATH, as the README's ROS 2 section says.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from ..conftest import PARAMS, REPO
from ..realtime import FINISHED_CODES, judged_on_time, judged_recorded, read_stats

ROS_SETUP = Path("/opt/ros/jazzy/setup.bash")
VENV_BIN = Path(sys.executable).parent

pytestmark = [
    pytest.mark.realtime,
    pytest.mark.skipif(
        not ROS_SETUP.is_file(), reason="ROS 2 Jazzy not installed at /opt/ros/jazzy"
    ),
]


def _sourced(*scripts: Path) -> dict[str, str]:
    """The environment after sourcing ``scripts`` on top of the venv (as a rig PC shell)."""
    base = dict(
        os.environ,
        PATH=f"{VENV_BIN}:{os.environ.get('PATH', '')}",
        VIRTUAL_ENV=str(VENV_BIN.parent),
    )
    for k in ("HYDRO_TRANSPORT", "HYDRO_PARAMS", "HYDRO_WAIT", "HYDRO_DURATION_S"):
        base.pop(k, None)
    cmd = " && ".join(f"source {s}" for s in scripts) + " && env -0"
    out = subprocess.run(
        ["bash", "-c", cmd], env=base, capture_output=True, check=True, timeout=60
    ).stdout
    env = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
    env.update(
        RMW_IMPLEMENTATION="rmw_cyclonedds_cpp",
        CYCLONEDDS_URI=(REPO / "config" / "cyclonedds.xml").as_uri(),
        ROS_DOMAIN_ID="23",
        PYTHONUNBUFFERED="1",
    )
    return env


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A colcon workspace holding the repo, built with plain `colcon build`."""
    root = tmp_path_factory.mktemp("ws")
    (root / "src").mkdir()
    (root / "src" / "hydro").symlink_to(REPO)
    env = _sourced(ROS_SETUP)
    res = subprocess.run(
        ["colcon", "build"], cwd=root, env=env, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return root


@pytest.fixture(scope="module")
def env(ws: Path) -> dict[str, str]:
    return _sourced(ROS_SETUP, ws / "install" / "setup.bash")


def _clean(text: str) -> None:
    """No traceback, no interrupted shutdown, no rmw warning in a process's output."""
    for bad in ("Traceback", "KeyboardInterrupt", "Exception ignored", "[rmw_cyclonedds_cpp]"):
        assert bad not in text, f"{bad!r} in output:\n{text[-4000:]}"


#: every Proc started and not yet reaped: killed with its process group after each test
_LIVE: list[Proc] = []


@pytest.fixture(autouse=True)
def _no_orphans():
    """A test that fails half-way leaves no graph running into the next (its nodes would
    publish into the next test's domain: a bag of one test holding another's parameters)."""
    yield
    while _LIVE:
        p = _LIVE.pop()
        if p.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.proc.pid, signal.SIGKILL)
            p.proc.wait()


class Proc:
    """A process whose output goes to a file, so it can be read while it runs."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        self._fh = log.open("w")
        # a session of its own: a launch that hangs is killed with all its nodes, so no
        # orphaned graph runs on into the next test
        self.proc = subprocess.Popen(
            args, env=env, stdout=self._fh, stderr=subprocess.STDOUT, start_new_session=True
        )
        _LIVE.append(self)

    @property
    def output(self) -> str:
        return self.log.read_text()

    def nodes(self) -> list[Any]:
        """The node processes it started (psutil; those with ``--ros-args``)."""
        import psutil

        return [c for c in psutil.Process(self.proc.pid).children(recursive=True)
                if "--ros-args" in c.cmdline()]  # fmt: skip

    def wait_for(self, pattern: str, timeout: float) -> None:
        """Until a line matches ``pattern`` (fails on timeout or exit)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if re.search(pattern, self.output):
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        pytest.fail(f"no line matching {pattern!r} within {timeout} s:\n{self.output[-3000:]}")

    def wait(self, timeout: float) -> str:
        """Until it exits by itself; its output."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            pytest.fail(f"did not finish within {timeout} s:\n{self.output[-3000:]}")
        self._fh.close()
        return self.output

    def stop(self, timeout: float = 30.0, group: bool = False) -> str:
        """SIGINT (as Ctrl-C), then its whole output. ``group``: to the whole process group,
        as a terminal does: ``ros2 run`` leaves the signal to its child, which gets it from
        the terminal."""
        if self.proc.poll() is None:
            if group:
                os.killpg(self.proc.pid, signal.SIGINT)
            else:
                self.proc.send_signal(signal.SIGINT)
        return self.wait(timeout)


def _verdict(summary: dict) -> str:
    """What a summary says about balance, in a line."""
    keys = ("problems", "settle_time_s", "max_abs_theta_deg_last_1s", "oscillations")
    return ", ".join(f"{k} {summary[k]}" for k in keys if summary.get(k) is not None)


def _analyze(bag: Path, out: Path, env: dict[str, str]) -> dict:
    res = subprocess.run(
        [str(VENV_BIN / "hydro"), "analyze", str(bag), "--out", str(out), "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_plain_colcon_build_installs_subpackages_scripts_and_config(ws: Path):
    inst = ws / "install"
    site = "lib/python3.11/site-packages"
    for mod in ("hydro_runtime/dds/transport.py", "hydro_bringup/experiments/runs.py"):
        pkg = mod.split("/")[0]
        f = inst / pkg / site / mod
        assert f.is_file() and not f.is_symlink(), f
    script = inst / "hydro_servo" / "lib" / "hydro_servo" / "force_servo"
    interpreter = Path(script.read_text().splitlines()[0].removeprefix("#!"))
    assert interpreter.parent == VENV_BIN and interpreter.name.startswith("python"), interpreter
    assert (inst / "hydro_bringup" / "share" / "hydro_bringup" / "config" / "rig.dbc").is_file()


def test_config_found_through_ament_index_in_the_isolated_layout(env: dict[str, str]):
    """The installed copy (not the sources) finds the DBC through ament_index."""
    code = (
        "import hydro_runtime.config_paths as c; print(c.__file__); print(c.find_config('rig.dbc'))"
    )
    res = subprocess.run(
        ["python3", "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    mod, dbc = res.stdout.split()
    assert "/install/hydro_runtime/" in mod
    assert dbc.endswith("install/hydro_bringup/share/hydro_bringup/config/rig.dbc")


RUNS = {
    ("hydro_plant_sim", "plant_sim"): [],
    ("hydro_servo", "force_servo"): [],
    ("hydro_pendulum", "balancer"): [],
    ("hydro_runtime", "recorder"): ["-p", "bag_path:={tmp}/bag"],
    ("hydro_can_driver", "can_driver"): [
        "-p",
        "can_interface:=virtual",
        "-p",
        "bootup_timeout_s:=1.0",
    ],
    ("hydro_can_driver", "rig_emulator"): ["-p", "can_interface:=virtual"],
}
#: alone on a bus of its own, a CANopen master finds no device: it must say so and exit 1
#: (the rig launch test runs it against the emulated devices)
REFUSES = {"can_driver": "valve (node 1): no boot-up message within 1 s of NMT reset"}


def test_ros2_run_every_console_script(env, tmp_path):
    """Each console script under ``ros2 run``, all at once, each in a DDS domain of its own:
    ready, a clean exit after its duration, nothing alarming in its output; the CAN driver
    without devices: a clear refusal."""
    procs = {}
    for i, (pkg, exe) in enumerate(sorted(RUNS)):
        extra = [a.format(tmp=tmp_path) for a in RUNS[(pkg, exe)]]
        procs[exe] = subprocess.Popen(
            ["ros2", "run", pkg, exe, "--ros-args", "--params-file", str(PARAMS), *extra],
            env={**env, "HYDRO_DURATION_S": "1.5", "ROS_DOMAIN_ID": str(60 + i)},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    for exe, proc in procs.items():
        try:
            stdout, stderr = proc.communicate(timeout=180)
        finally:
            proc.kill()
        if exe in REFUSES:
            assert proc.returncode == 1, exe + stdout[-2000:] + stderr[-2000:]
            assert REFUSES[exe] in stdout + stderr and "Traceback" not in stdout + stderr
            continue
        assert proc.returncode == 0, exe + stdout[-2000:] + stderr[-2000:]
        assert f"{exe}: ready" in stdout
        _clean(stdout + stderr)


def test_ros2_run_takes_p_and_shows_parameters(env, tmp_path):
    proc = Proc(
        [
            "ros2",
            "run",
            "hydro_plant_sim",
            "plant_sim",
            "--ros-args",
            "--params-file",
            str(PARAMS),
            "-p",
            "seed:=3",
        ],
        {**env, "HYDRO_DURATION_S": "30"},
        tmp_path / "plant.log",
    )
    try:
        proc.wait_for("plant_sim: ready", 60)
        get = subprocess.run(
            ["ros2", "param", "get", "/plant_sim", "seed"],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert get.stdout.strip() == "Integer value is: 3", get.stdout + get.stderr
        desc = subprocess.run(
            ["ros2", "param", "describe", "/plant_sim", "supply_pressure_pa"],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        ).stdout
        assert "Read only: true" in desc and "[Pa]" in desc
    finally:
        out = proc.stop(group=True)
    _clean(out)


def test_ros2_param_set_tunes_the_servo_while_it_runs(env, tmp_path):
    """Live tuning from the real ros2cli under rclpy (hydro's DDS: the ros2cli test of the
    DDS graph): a tunable gain is taken (logged, described as tunable), a read-only
    parameter and an out-of-range value are refused with the reason."""
    proc = Proc(
        ["ros2", "run", "hydro_servo", "force_servo", "--ros-args", "--params-file", str(PARAMS)],
        {**env, "HYDRO_DURATION_S": "60", "HYDRO_TRANSPORT": "rclpy"},
        tmp_path / "servo.log",
    )
    try:
        proc.wait_for("force_servo: ready", 60)
        ok = _ros2(env, "param", "set", "/force_servo", "kp_1_s", "20.0")
        assert ok.stdout.strip() == "Set parameter successful", ok.stdout + ok.stderr
        got = _ros2(env, "param", "get", "/force_servo", "kp_1_s")
        assert got.stdout.strip() == "Double value is: 20.0", got.stdout
        proc.wait_for(r"retuned: kp_1_s = 20\.0", 30)
        bad = _ros2(env, "param", "set", "/force_servo", "kp_1_s", "-3.0")
        assert "out of range" in bad.stdout + bad.stderr, bad.stdout + bad.stderr
        ro = _ros2(env, "param", "set", "/force_servo", "servo", "conventional")
        assert "read-only" in (ro.stdout + ro.stderr).lower(), ro.stdout + ro.stderr
        desc = _ros2(env, "param", "describe", "/force_servo", "kp_1_s").stdout
        assert "Read only" not in desc and "tunable while running" in desc, desc
    finally:
        out = proc.stop(group=True)
    _clean(out)


@pytest.mark.parametrize("transport", ["rclpy", "dds"])
def test_unknown_p_key_is_a_clear_error_on_both_transports(env, transport):
    res = subprocess.run(
        [
            "ros2",
            "run",
            "hydro_plant_sim",
            "plant_sim",
            "--ros-args",
            "--params-file",
            str(PARAMS),
            "-p",
            "sead:=3",
        ],
        env={**env, "HYDRO_TRANSPORT": transport},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert "unknown parameter(s) 'sead' (did you mean 'seed'?) of node 'plant_sim'" in res.stderr
    assert "Traceback" not in res.stderr


def test_sim_launch_arguments_win_and_the_bag_records_them(env, tmp_path):
    """On any machine: four clean exits, the arguments win and the bag records them, with
    no CYCLONEDDS_URI exported (the launch file gives every node loopback-only DDS). Where
    the run kept time (its nodes' statistics): the conventional servo balanced."""

    bag = tmp_path / "sim_bag"
    user_env = {k: v for k, v in env.items() if k != "CYCLONEDDS_URI"}
    proc = Proc(
        [
            "ros2",
            "launch",
            "hydro_bringup",
            "sim.launch.py",
            "servo:=conventional",
            "record:=true",
            f"bag:={bag}",
            f"stats_dir:={tmp_path / 'stats'}",
        ],
        user_env,
        tmp_path / "launch.log",
    )
    proc.wait_for("plant_sim: ready", 90)
    nodes = proc.nodes()
    assert len(nodes) == 4
    for node in nodes:
        node_env = node.environ()
        assert node_env["CYCLONEDDS_URI"].endswith("/config/cyclonedds.xml"), node.cmdline()
        assert node_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    time.sleep(8.0)  # the catch takes about a second, balanced needs a second more
    out = proc.stop()
    _clean(out)
    assert out.count("process has finished cleanly") == 4, out[-3000:]
    summary = _analyze(bag, tmp_path / "analysis", env)
    assert summary["servo"] == "conventional"

    from hydro_bringup.analysis import node_parameters

    params = node_parameters(bag)
    assert set(params) == {"plant_sim", "force_servo", "balancer", "recorder"}
    assert params["force_servo"]["servo"] == "conventional"
    assert params["recorder"]["bag_path"] == str(bag)
    assert params["plant_sim"]["initial_pendulum_rad"] == pytest.approx(-0.2792526803190927)
    stats = read_stats(tmp_path / "stats")
    assert set(stats) == {"plant_sim", "force_servo", "balancer", "recorder"}
    with judged_on_time(stats, "balance under ros2 launch"):
        assert summary["balanced"] is True, f"not balanced: {_verdict(summary)}"


@pytest.mark.parametrize(
    ("launch_file", "argument", "said"),
    [
        (
            "sim.launch.py",
            "servo:=foo",
            "Valid options are: ['proposed', 'conventional', 'proposed_i']",
        ),
        ("sim.launch.py", "params_file:=/nope.yaml", "params_file:=/nope.yaml: no such file"),
        ("sim.launch.py", "record:=maybe", "record:=maybe: expected true or false"),
        ("rig.launch.py", "can_port:=http", "can_port:=http: expected a TCP port (1-65535)"),
        ("rig.launch.py", "theta0:=nan", "theta0:=nan: expected a finite number"),
        ("sim.launch.py", "secure:=true container:=true", "drop container:=true"),
        ("rig.launch.py", "secure:=true keystore:=/nope", "secure:=true: /nope: not a keystore"),
    ],
)
def test_a_wrong_launch_argument_stops_the_launch_before_any_node(
    env, tmp_path, launch_file, argument, said
):
    """`servo:=foo`, a missing params file, a flag or a number that does not read, a secure
    graph that cannot be: one error naming the argument (and the choices) and no node
    started."""
    res = subprocess.run(
        ["ros2", "launch", "hydro_bringup", launch_file, *argument.split(),
         f"bag:={tmp_path / 'b'}"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    out = res.stdout + res.stderr
    assert res.returncode != 0 and said in out, out[-2000:]
    assert "process started" not in out and not (tmp_path / "b").exists(), out[-2000:]


def test_an_existing_bag_stops_the_launch_before_any_node(env, tmp_path):
    (tmp_path / "b").mkdir()
    res = subprocess.run(
        ["ros2", "launch", "hydro_bringup", "sim.launch.py", f"bag:={tmp_path / 'b'}"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    out = res.stdout + res.stderr
    assert res.returncode != 0 and "exists (the recorder creates it" in out, out[-2000:]
    assert "process started" not in out


def _recording_sim_launch(env, bag: Path, log: Path) -> tuple[Proc, list[Any]]:
    """``sim.launch.py`` recording to ``bag``, its four nodes ready and running 1 s."""
    proc = Proc(
        ["ros2", "launch", "hydro_bringup", "sim.launch.py", "record:=true", f"bag:={bag}"],
        env,
        log,
    )
    proc.wait_for("plant_sim: ready", 90)
    nodes = proc.nodes()
    assert len(nodes) == 4
    time.sleep(1.0)
    return proc, nodes


def _none_left(nodes: list[Any]) -> None:
    """Every one of ``nodes`` ends within 30 s (those left are killed: no orphan graph runs
    into the next tests)."""
    import psutil

    _, alive = psutil.wait_procs(nodes, timeout=30)
    for p in alive:
        p.kill()
    assert not alive, [p.cmdline() for p in alive]


def test_sigterm_to_ros2_launch_leaves_no_node_running(env, tmp_path):
    """``ros2 launch`` ends on SIGTERM without waiting for its nodes; each node sees its
    supervisor gone and stops (rclpy's loop), the recorder finishing the bag."""
    bag = tmp_path / "bag"
    proc, nodes = _recording_sim_launch(env, bag, tmp_path / "launch.log")
    proc.proc.send_signal(signal.SIGTERM)  # to launch alone, as a service manager does
    proc.wait(30)
    _none_left(nodes)
    assert (bag / "metadata.yaml").exists()
    summary = _analyze(bag, tmp_path / "analysis", env)
    assert summary["samples"] > 0


def test_the_recorders_end_ends_the_launch_and_every_node(env, tmp_path):
    """The graph does not run unrecorded: the recorder killed, `ros2 launch` shuts down and
    every other node stops as on Ctrl-C."""
    proc, nodes = _recording_sim_launch(env, tmp_path / "bag", tmp_path / "launch.log")
    (recorder,) = [n for n in nodes if "__node:=recorder" in " ".join(n.cmdline())]
    recorder.kill()
    out = proc.wait(60)
    _none_left([n for n in nodes if n.pid != recorder.pid])
    assert "process[recorder-1] was required: shutting down launched system" in out, out[-3000:]


def test_sim_launch_container_one_process_every_node_seen_by_ros2cli(env, tmp_path):
    """container:=true: the plant, servo and balancer in one process; ros2cli lists each
    node, and the recorder (a process of its own, on rclpy) records every sample (where it
    kept up); balanced where the run kept time."""
    bag = tmp_path / "sim_bag"
    proc = Proc(
        ["ros2", "launch", "hydro_bringup", "sim.launch.py", "container:=true", f"bag:={bag}",
         f"stats_dir:={tmp_path / 'stats'}"],
        env,
        tmp_path / "launch.log",
    )  # fmt: skip
    proc.wait_for("control: ready", 90)
    nodes = _ros2(env, "node", "list")
    time.sleep(6.0)
    out = proc.stop()
    _clean(out)
    assert set(nodes.stdout.split()) >= {"/plant_sim", "/force_servo", "/balancer", "/recorder"}
    assert out.count("process has finished cleanly") == 2, out[-3000:]  # container, recorder
    summary = _analyze(bag, tmp_path / "analysis", env)

    from hydro_bringup.analysis import node_parameters

    params = node_parameters(bag)
    assert set(params) == {"plant_sim", "force_servo", "balancer", "recorder"}
    assert params["force_servo"]["enable_after_s"] == pytest.approx(0.1)  # the launch file's
    stats = read_stats(tmp_path / "stats")
    with judged_recorded(stats, "every sample in the bag"):
        assert summary["samples"] == stats["plant_sim"]["plant_ticks"]
    with judged_on_time(stats, "balance in the container"):
        assert summary["balanced"] is True, f"not balanced: {_verdict(summary)}"


def test_rig_launch_emulated_runs_the_can_path(env, tmp_path):
    """On any machine: five clean exits, the emulated rig on its bus, every sample the
    driver published in the bag (where the recorder kept up). Balanced where the run kept
    time."""
    bag = tmp_path / "rig_bag"
    proc = Proc(
        ["ros2", "launch", "hydro_bringup", "rig.launch.py", "emulate:=true", f"bag:={bag}",
         f"stats_dir:={tmp_path / 'stats'}"],
        env,
        tmp_path / "launch.log",
    )  # fmt: skip
    proc.wait_for("can_driver: ready", 90)
    time.sleep(8.0)
    out = proc.stop()
    assert out.count("process has finished cleanly") == 5, out[-3000:]
    summary = _analyze(bag, tmp_path / "analysis", env)

    from hydro_bringup.analysis import node_parameters

    params = node_parameters(bag)
    assert params["can_driver"]["can_interface"] == "socketcand"
    assert params["rig_emulator"]["can_interface"] == "socketcand_server"
    stats = read_stats(tmp_path / "stats")
    assert stats["can_driver"]["samples"] > 0 and stats["can_driver"]["rejected_frames"] == {}
    # every sample the driver published while its loop ran (its statistics, recorded at the
    # loop's end) is in the bag; the ones its receive thread sent while every process was
    # stopping at once may not be
    from hydro_bringup.analysis import node_stats

    at_stop = node_stats(bag)["can_driver"]["samples"]
    assert summary["samples"] <= stats["can_driver"]["samples"]
    with judged_recorded(stats, "every sample in the bag"):
        assert at_stop <= summary["samples"], (at_stop, summary["samples"])
    # the driver, servo, balancer and recorder on rclpy; the emulated rig (the hardware's
    # stand-in) on hydro's DDS transport: under rclpy its clock jittered by 28-33 ms
    with judged_on_time(stats, "balance on the emulated rig under ros2 launch"):
        assert summary["balanced"], f"not balanced: {_verdict(summary)}"


def _launch_hydro(env, out: Path, transport: str, duration: float | None) -> Proc:
    """``hydro launch sim`` on ``transport`` for ``duration`` [s] (None: until stopped); its
    console beside ``out`` (``out`` is the run's: a file of ours in it would be refused)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    run_for = ["--duration", str(duration)] if duration is not None else []
    return Proc(
        [str(VENV_BIN / "hydro"), "launch", "sim", "--transport", transport, *run_for,
         "--out", str(out), "--json"],
        env,
        out.parent / f"{out.name}.console.log",
    )  # fmt: skip


def _ros2(env, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ros2", *args], env=env, capture_output=True, text=True, timeout=60)


def _ros2_each(env, calls: list[tuple[str, ...]]) -> list[subprocess.CompletedProcess[str]]:
    """Each ``ros2 ARGS`` of ``calls``, three at a time (a ros2cli call is mostly its own
    start and discovery), their results in the order of ``calls``."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(3) as pool:
        return list(pool.map(lambda args: _ros2(env, *args), calls))


def _subscribed(env, topic: str, pid: int) -> bool:
    """Whether the ros2cli process ``pid`` (its node: ``_ros2cli_PID``) subscribes ``topic``."""
    info = _ros2(env, "topic", "info", "-v", topic).stdout.split("Subscription count:")[-1]
    return f"Node name: _ros2cli_{pid}\n" in info


def _type_hashes(info: str) -> list[str]:
    return re.findall(r"Topic type hash: (\S+)", info)


def test_mixed_graph_plant_on_dds_controllers_on_rclpy(env, tmp_path):
    """One type hash across the DDS publisher and the rclpy and DDS subscribers, always.
    Every sample and command in the bag where the recorder kept up, balanced where the run
    kept time."""
    proc = _launch_hydro(env, tmp_path / "mixed", "mixed", 8.0)
    try:
        proc.wait_for(r"processes running \(4 nodes\)", 120)
        time.sleep(2.0)
        info = _ros2(env, "topic", "info", "-v", "/rig/pressure/cap")
    finally:
        out = proc.wait(120)
    assert proc.proc.returncode in FINISHED_CODES, out[-3000:]
    # one DDS publisher (plant), rclpy and DDS subscribers (servo, recorder): one valid hash
    hashes = _type_hashes(info.stdout)
    assert len(hashes) >= 3 and len(set(hashes)) == 1 and hashes[0].startswith("RIHS01_")
    _clean(info.stderr)
    # stdout and stderr share the log: the JSON line, then any warnings
    summary = json.loads(next(ln for ln in out.splitlines()[::-1] if ln.startswith("{")))
    assert summary["exit_message"] == "finished"
    assert (proc.proc.returncode == 0) == (not summary["problems"])
    counts = summary["message_counts"]
    with judged_recorded(summary, "every sample in the bag"):
        for topic in ("/rig/pressure/cap", "/rig/pressure/rod", "/rig/joint_states"):
            assert counts[topic] == summary["plant_ticks"], counts
        assert summary["control_lost"] == {}
    with judged_on_time(summary, "balance on the mixed graph"):
        assert summary["plant_ticks"] >= summary["expected_samples"]
        assert summary["balanced"] is True, f"not balanced: {_verdict(summary)}"


def test_ros2cli_sees_the_dds_graph_as_a_ros_graph(env, tmp_path):
    """ros2cli against `hydro launch sim` (hydro's DDS transport): nodes, every topic with
    its type hash and data; live tuning with `ros2 param set` (taken, or refused with the
    reason), the change on /parameter_events, in the bag and in the run's summary."""
    from hydro_bringup.analysis import parameter_changes
    from hydro_runtime.topics import ARM, ESTOP, ESTOP_RESET, OPERATOR_HEARTBEAT, TOPICS

    # until stopped: on a slow machine each ros2cli call takes seconds, a fixed duration
    # could end the graph before the last topic is echoed
    out = tmp_path / "dds"
    proc = _launch_hydro(env, out, "dds", None)
    try:
        proc.wait_for(r"processes running \(4 nodes\)", 120)
        # ROS 2's /parameter_events, as an rclpy node would publish it, read by ros2cli:
        # started first, subscribed (a ros2cli start: seconds) while the topics are read
        events = subprocess.Popen(
            ["ros2", "topic", "echo", "--once", "--filter", "m.node == '/force_servo'",
             "/parameter_events"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            nodes = _ros2(env, "node", "list")
            assert set(nodes.stdout.split()) >= {
                "/plant_sim", "/force_servo", "/balancer", "/recorder"
            }  # fmt: skip
            _clean(nodes.stderr)
            # the operator's topics: nothing publishes them in this graph, nothing to echo
            quiet = (ESTOP, ESTOP_RESET, ARM, OPERATOR_HEARTBEAT)
            echoed = [t for t in TOPICS if t not in quiet]
            said = _ros2_each(
                env,
                [("topic", "info", "-v", t.name) for t in TOPICS]
                + [("topic", "echo", "--once", t.name) for t in echoed],
            )
            for topic, info in zip(TOPICS, said[: len(TOPICS)], strict=True):
                _clean(info.stdout + info.stderr)
                hashes = _type_hashes(info.stdout)
                assert hashes and all(h.startswith("RIHS01_") for h in hashes), topic.name
                assert len(set(hashes)) == 1, info.stdout
            for topic, echo in zip(echoed, said[len(TOPICS) :], strict=True):
                assert echo.returncode == 0 and echo.stdout.strip(), (topic.name, echo.stderr)
                _clean(echo.stderr)
            # events are not latched: the change only once the echo has subscribed
            end = time.monotonic() + 60
            while not _subscribed(env, "/parameter_events", events.pid):
                assert time.monotonic() < end, "ros2 topic echo never subscribed"
                time.sleep(0.5)
            res = _ros2(env, "param", "set", "/force_servo", "kp_1_s", "20.0")
            event, _ = events.communicate(timeout=60)
        finally:
            events.kill()
        assert res.stdout.strip() == "Set parameter successful", res.stdout + res.stderr
        assert "node: /force_servo" in event and "name: kp_1_s" in event, event
        assert "double_value: 20.0" in event.split("changed_parameters:")[1], event
        got = _ros2(env, "param", "get", "/force_servo", "kp_1_s")
        assert got.stdout.strip() == "Double value is: 20.0", got.stdout
        bad = _ros2(env, "param", "set", "/force_servo", "servo", "conventional")
        assert "Setting parameter failed: 'servo' is read-only" in bad.stdout + bad.stderr, bad
        time.sleep(0.5)
    finally:
        output = proc.stop(120)
    summary = json.loads(next(ln for ln in output.splitlines()[::-1] if ln.startswith("{")))
    changes = [c for c in summary["parameter_changes"] if c["node"] == "force_servo"]
    assert [(c["name"], c["to"]) for c in changes] == [("kp_1_s", 20.0)], changes
    assert 0.0 < changes[0]["t_s"] < summary["duration_s"]
    in_bag = parameter_changes(out / "bag")  # stamped on the epoch without a first sample
    assert [(c["node"], c["name"], c["to"]) for c in in_bag] == [("force_servo", "kp_1_s", 20.0)]


def _lifecycle(env, *args: str) -> str:
    """``ros2 lifecycle ARGS``: what it said (a refusal goes to stderr, with exit code 1)."""
    res = _ros2(env, "lifecycle", *args, "--no-daemon")
    _clean(res.stderr)
    return (res.stdout + res.stderr).strip()


def _trigger(env, service: str) -> str:
    res = _ros2(env, "service", "call", service, "std_srvs/srv/Trigger")
    assert res.returncode == 0, res.stderr
    return res.stdout


@pytest.mark.parametrize("transport", ["dds", "rclpy"])
def test_ros2_lifecycle_and_services_manage_the_can_driver(env, tmp_path, transport):
    """The real ros2cli against the CAN driver on either transport (hydro launch: hydro's
    DDS; ros2 launch: rclpy), on the emulated rig: a managed node; the e-stop service
    latches and answers with the state reached; activate is refused while latched, with
    the reason in the driver's log; shutdown finalizes it. On any machine: a stall that
    latches the rig before the e-stop changes only the latch's reason."""
    if transport == "dds":
        cmd = [str(VENV_BIN / "hydro"), "launch", "rig", "--emulate", "--out",
               str(tmp_path / "run")]  # fmt: skip
        ready = r"processes running"
    else:
        cmd = ["ros2", "launch", "hydro_bringup", "rig.launch.py", "emulate:=true",
               "record:=false"]  # fmt: skip
        ready = "can_driver: ready"
    proc = Proc(cmd, env, tmp_path / "launch.log")
    try:
        proc.wait_for(ready, 120)
        assert _lifecycle(env, "nodes").split() == ["/can_driver"]
        assert _lifecycle(env, "get", "/can_driver") in ("active [3]", "activating [13]",
                                                        "inactive [2]")  # fmt: skip
        said = _trigger(env, "/can_driver/estop")
        assert "success=True" in said and "message='latched: " in said, said
        assert _lifecycle(env, "get", "/can_driver") == "inactive [2]"
        listed = _lifecycle(env, "list", "/can_driver")
        assert re.findall(r"^- (\w+) \[(\d)\]", listed, re.M) == [("activate", "3"),
                                                                   ("shutdown", "6")]  # fmt: skip
        assert _lifecycle(env, "set", "/can_driver", "activate") == "Transitioning failed"
        reset = _trigger(env, "/can_driver/estop_reset")
        assert "success=" in reset and "message='" in reset, reset
        assert _lifecycle(env, "set", "/can_driver", "shutdown") == "Transitioning successful"
        assert _lifecycle(env, "get", "/can_driver") == "finalized [4]"
        assert _lifecycle(env, "set", "/can_driver", "activate").startswith(
            "Unknown transition requested"
        )
    finally:
        out = proc.stop(120)
    # the node's log: on the console under ros2 launch, in the run's logs under hydro launch
    logs = out + "".join(f.read_text() for f in (tmp_path / "run" / "logs").glob("*.log"))
    assert "activate refused: latched: " in logs, logs[-3000:]
    assert "Traceback" not in logs, logs[-3000:]


def test_sim_launch_view_serves_foxglove_from_rclpy(env, tmp_path):
    """``view:=true``: the viewer runs as a ROS 2 node (rclpy) and serves the topics, on any
    machine; every sample of 4 s where the graph kept time and the viewer kept up."""
    from hydro_bringup.launcher import free_port
    from hydro_runtime.messages import stamp_ns
    from test.hydro_bringup.test_view import SpecClient

    port = free_port()
    proc = Proc(
        ["ros2", "launch", "hydro_bringup", "sim.launch.py", "record:=false", "view:=true",
         f"view_port:={port}", f"stats_dir:={tmp_path / 'stats'}"],
        env,
        tmp_path / "launch.log",
    )  # fmt: skip
    try:
        proc.wait_for("viewer: serving", 90)
        client = SpecClient(f"ws://127.0.0.1:{port}", ["/rig/pressure/cap", "/view/casimir"])
        client.wait_for_data("/rig/pressure/cap", 90.0)
        time.sleep(4.0)
        caps = client.decoded("/rig/pressure/cap")
        casimir = client.decoded("/view/casimir")
    finally:
        out = proc.stop()
    _clean(out)
    assert caps and 1e5 < caps[-1].fluid_pressure < 7e6
    assert casimir
    stats = read_stats(tmp_path / "stats")
    with (
        judged_on_time(stats, "the viewer's full rate"),
        judged_recorded(stats, "the viewer's full rate", "viewer"),
    ):
        for served in (caps, casimir):  # 1 kHz (a slow test client may see the SDK drop some)
            stamps = sorted(stamp_ns(m) for m in served)
            span_s = (stamps[-1] - stamps[0]) / 1e9
            assert span_s > 3.0 and len(stamps) > 0.75 * 1000 * span_s, (len(stamps), span_s)


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, str], Path]:
    """ROS 2 sourced (hydro's own launcher, no workspace) and a keystore of the rig's policy
    made by `hydro keystore init` with real sros2."""
    env = _sourced(ROS_SETUP)
    ks = tmp_path_factory.mktemp("keystore") / "ks"
    res = subprocess.run([str(VENV_BIN / "hydro"), "keystore", "init", str(ks)],
                         env=env, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    assert "9 enclaves" in res.stdout + res.stderr
    return env, ks


_TRY_PUBLISH = """
import sys, rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
rclpy.init(args=["--ros-args", "--enclave", sys.argv[1]])
node = rclpy.create_node(sys.argv[1].rsplit("/", 1)[1])
for topic, kind in (("/valve/command", JointState), ("/rig/arm", Bool), ("/rig/estop", Bool)):
    try:
        node.create_publisher(kind, topic, 10)
        print(topic, "allowed", flush=True)
    except Exception as exc:
        print(topic, "denied", type(exc).__name__, flush=True)
"""


def test_each_enclave_publishes_only_what_the_policy_allows(secure):
    """Access control from the keystore, enforced by rmw_cyclonedds's security plugins: the
    valve's command only from the servo, arming only from the operator, a stop from all."""
    from concurrent.futures import ThreadPoolExecutor

    from hydro_bringup.security import secure_env

    env, ks = secure
    env = {**env, **secure_env(ks)}

    def run(name: str) -> dict[str, str]:
        res = subprocess.run([sys.executable, "-c", _TRY_PUBLISH, f"/hydro/{name}"], env=env,
                             capture_output=True, text=True, timeout=60)  # fmt: skip
        said = dict(ln.split(" ", 1) for ln in res.stdout.splitlines() if ln.startswith("/"))
        assert len(said) == 3, res.stdout + res.stderr[-2000:]
        return {t: s.split()[0] for t, s in said.items()}

    with ThreadPoolExecutor(3) as pool:
        balancer, servo, operator = pool.map(run, ("balancer", "force_servo", "operator"))
    assert balancer == {"/valve/command": "denied", "/rig/arm": "denied", "/rig/estop": "allowed"}
    assert servo == {"/valve/command": "allowed", "/rig/arm": "denied", "/rig/estop": "allowed"}
    assert operator == {"/valve/command": "denied", "/rig/arm": "allowed", "/rig/estop": "allowed"}


def test_a_secure_graph_runs_and_an_unsecured_participant_cannot_stop_it(secure, tmp_path):
    """`hydro launch sim --secure`: every node in its enclave. The same `ros2 topic pub` of
    an e-stop, started at once in the operator's enclave and without security: the
    operator's latches the plant; the plain one, given the operator's time and 3 s more,
    finds no subscriber (it cannot authenticate) and sends nothing."""
    from hydro_bringup.security import secure_env

    env, ks = secure
    proc = Proc([str(VENV_BIN / "hydro"), "launch", "sim", "--secure", str(ks), "--duration",
                 "90", "--out", str(tmp_path / "run"), "--json"], env,
                tmp_path / "console.log")  # fmt: skip
    # the e-stop is latched (transient local): a volatile publisher would match no reader.
    # It waits for its three readers (plant, servo, recorder): matched with the recorder
    # alone it can go out and end before the plant has authenticated (which takes seconds
    # with busy participants)
    pub = ["ros2", "topic", "pub", "--once", "-w", "3", "--max-wait-time-secs", "60",
           "--keep-alive", "1", "--qos-durability", "transient_local", "--qos-depth", "1",
           "/rig/estop", "std_msgs/msg/Bool", "{data: true}"]  # fmt: skip
    operator_env = {**env, **secure_env(ks), "ROS_SECURITY_ENCLAVE_OVERRIDE": "/hydro/operator"}
    try:
        proc.wait_for(r"processes running \(4 nodes\)", 120)
        plain = Proc(pub, env, tmp_path / "plain.log")
        operator = Proc(pub, operator_env, tmp_path / "operator.log")
        operator.wait(90)
        time.sleep(3.0)
        plain_still_waiting = plain.proc.poll() is None
        plain.stop(10)
    finally:
        out = proc.stop(60)
    assert "publishing #1" in operator.output, operator.output[-2000:]
    assert plain_still_waiting and "publishing #1" not in plain.output, plain.output[-2000:]
    summary = json.loads(next(ln for ln in out.splitlines()[::-1] if ln.startswith("{")))
    assert len(summary["latches"]) == 1 and "e-stop" in summary["latches"][0], summary["latches"]
    for node in ("plant_sim", "force_servo", "balancer", "recorder"):
        log = (tmp_path / "run" / "logs" / f"{node}.log").read_text()
        assert "Traceback" not in log and "Found security directory" in log, log[-2000:]
