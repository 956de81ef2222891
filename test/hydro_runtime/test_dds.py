"""DDS transport against plain cyclonedds peers, a node process, replay and the launcher."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from ..conftest import REPO

#: real-time graphs: run one at a time, after the rest (Makefile)
pytestmark = pytest.mark.realtime

BIN = Path(sys.executable).parent
ENV = dict(
    os.environ, HYDRO_TRANSPORT="dds", CYCLONEDDS_URI=(REPO / "config" / "cyclonedds.xml").as_uri()
)

# a peer that knows nothing of hydro: its own IDL types named by the ROS 2 mapping
PEER = textwrap.dedent("""
    import sys, time
    from dataclasses import dataclass
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.topic import Topic
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.core import Qos, Policy
    from cyclonedds.util import duration
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.annotations import final
    import cyclonedds.idl.types as t

    @final
    @dataclass
    class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: t.int32
        nanosec: t.uint32

    @final
    @dataclass
    class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: Time_
        frame_id: str

    @final
    @dataclass
    class FluidPressure_(IdlStruct, typename="sensor_msgs::msg::dds_::FluidPressure_"):
        header: Header_
        fluid_pressure: t.float64
        variance: t.float64

    @final
    @dataclass
    class JointState_(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
        header: Header_
        name: t.sequence[str]
        position: t.sequence[t.float64]
        velocity: t.sequence[t.float64]
        effort: t.sequence[t.float64]

    qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(50),
              Policy.DataRepresentation(use_cdrv0_representation=True))
    dp = DomainParticipant(0)
    cap = DataReader(dp, Topic(dp, "rt/rig/pressure/cap", FluidPressure_), qos)
    js = DataReader(dp, Topic(dp, "rt/rig/joint_states", JointState_), qos)
    cmd = DataWriter(dp, Topic(dp, "rt/valve/command", JointState_), qos)
    got, spool, before = [], [], None
    end = time.time() + 20
    while time.time() < end and (len(got) < 50 or not spool or spool[-1] < 1e-4):
        for s in cap.take(N=100):
            got.append((s.header.frame_id, s.fluid_pressure))
        if len(got) >= 50:
            before = len(got) if before is None else before  # taken before any command
            now = time.time_ns()
            cmd.write(JointState_(Header_(Time_(now // 10**9, now % 10**9), ""),
                                  ["valve_spool"], [3e-4], [], []))
            for s in js.take(N=100):
                spool.append(s.position[3])
        time.sleep(0.001)
    print("frames", sorted({f for f, _ in got}))
    print("pressure", sum(p for _, p in got[:before]) / max(1, len(got[:before])))
    print("spool", max(spool) if spool else 0.0)
""")


def test_plain_cyclonedds_peer_reads_pressures_and_drives_the_valve(tmp_path):
    plant = subprocess.Popen(
        [str(BIN / "plant_sim"), "--ros-args", "-p", "lock_piston:=true"],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        peer = subprocess.run(
            [sys.executable, "-c", PEER], env=ENV, capture_output=True, text=True, timeout=60
        )
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.wait(timeout=10)
    assert "import hydro" not in PEER
    lines = dict(line.split(" ", 1) for line in peer.stdout.splitlines() if " " in line)
    assert lines.get("frames") == "['cap']", peer.stdout + peer.stderr
    # before the peer's command (valve at null, piston locked) p+ drifts by leakage from
    # p+(0) = 2.9 MPa towards P/2; after it, it rises as fast as the machine runs the plant
    assert 2.85e6 < float(lines["pressure"]) < 3.5e6
    assert float(lines["spool"]) > 1e-4  # the peer's command moved the simulated spool


def test_replay_reaches_a_plain_subscriber_in_order_at_rate(tmp_path):
    """On any machine: every message, in order. Where the replayer kept the recorded timing
    (its own latest write): the writes span the recorded second, by their DDS source
    timestamps (the subscriber's own wake-ups do not count)."""
    from hydro_bringup.experiments.runs import run_step

    run = run_step(tmp_path / "rec", duration_s=1.0)
    script = textwrap.dedent("""
        import sys, time
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.topic import Topic
        from cyclonedds.sub import DataReader
        from cyclonedds.core import Qos, Policy
        from cyclonedds.util import duration
        from hydro_runtime.dds.idl import idl_type
        qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)),
                  Policy.History.KeepLast(2000),
                  Policy.DataRepresentation(use_cdrv0_representation=True))
        dp = DomainParticipant(0)
        r = DataReader(dp, Topic(dp, "rt/rig/pressure/cap",
                                 idl_type("sensor_msgs/msg/FluidPressure")), qos)
        print("ready", flush=True)
        vals, times = [], []
        end = time.time() + 60
        while time.time() < end and len(vals) < 1000:
            for s in r.take(N=200):
                vals.append(s.fluid_pressure); times.append(s.sample_info.source_timestamp)
            time.sleep(0.0005)
        print(len(vals), (times[-1] - times[0]) / 1e9 if times else 0.0)
        print(" ".join(repr(v) for v in vals))
    """)
    sub = subprocess.Popen(
        [sys.executable, "-c", script], env=ENV, stdout=subprocess.PIPE, text=True
    )
    assert sub.stdout.readline().strip() == "ready"
    from hydro_runtime.bag import read_bag
    from hydro_runtime.dds.replay import replay

    os.environ.setdefault("CYCLONEDDS_URI", ENV["CYCLONEDDS_URI"])
    res = replay(run.bag, rate=1.0, topics=["/rig/pressure/cap"], wait_for_readers_s=10)
    out, _ = sub.communicate(timeout=90)
    count, span = out.splitlines()[0].split()
    got = [float(v) for v in out.splitlines()[1].split()]
    want = [m.msg.fluid_pressure for m in read_bag(run.bag, ["/rig/pressure/cap"])]
    assert res.sent == 1000 and int(count) == 1000
    assert got == want  # the same messages, in order
    if res.late_max_s > 0.02:
        late_ms = 1e3 * res.late_max_s
        pytest.skip(f"the replay's rate: not judged, its writes ran up to {late_ms:.0f} ms "
                    "behind the recorded timing (limit 20 ms)")  # fmt: skip
    assert float(span) == pytest.approx(0.999, abs=0.02)  # at the recorded rate


def test_launch_kill_one_node_stops_all_and_names_it(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            str(BIN / "hydro"),
            "launch",
            "sim",
            "--no-container",
            "--duration",
            "60",
            "--out",
            str(out),
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        victim = None
        end = time.time() + 60
        while time.time() < end and victim is None:
            for child in psutil.Process(proc.pid).children(recursive=True):
                if (
                    "force_servo" in " ".join(child.cmdline())
                    and (out / "logs" / "plant_sim.log").is_file()
                    and b"ready" in (out / "logs" / "plant_sim.log").read_bytes()
                ):
                    victim = child
            time.sleep(0.1)
        assert victim is not None, "the graph never came up"
        time.sleep(1.0)
        victim.kill()
        t_kill = time.monotonic()
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:  # SIGTERM: the launcher stops its nodes (a kill orphans them)
            proc.terminate()
            try:
                proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
    assert proc.returncode != 0
    assert "force_servo" in stderr and "-9" in stderr
    summary = json.loads(stdout)
    assert "force_servo" in summary["exit_message"]
    # the supervisor noticed within a second (its own stop takes a little longer)
    from hydro_runtime.bag import read_bag

    assert sum(1 for _ in read_bag(out / "bag", ["/rig/pressure/cap"])) > 0
    assert time.monotonic() - t_kill < 15


def test_ros_discovery_info_names_the_node():
    script = textwrap.dedent("""
        import time
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.topic import Topic
        from cyclonedds.sub import DataReader
        from hydro_runtime.dds.idl import idl_type
        from hydro_runtime.dds.transport import dds_qos
        from hydro_runtime.topics import Qos
        dp = DomainParticipant(0)
        r = DataReader(dp, Topic(dp, "ros_discovery_info",
                                 idl_type("rmw_dds_common/msg/ParticipantEntitiesInfo")),
                       dds_qos(Qos(True, 1, True)))
        end = time.time() + 20
        while time.time() < end:
            for s in r.take(N=10):
                for n in s.node_entities_info_seq:
                    print(n.node_name, len(n.reader_gid_seq), len(n.writer_gid_seq), flush=True)
                    if n.node_name == "plant_two":
                        raise SystemExit(0)
            time.sleep(0.05)
    """)
    plant = subprocess.Popen(
        [str(BIN / "plant_sim"), "--ros-args", "-r", "__node:=plant_two"],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    try:
        out = subprocess.run(
            [sys.executable, "-c", script], env=ENV, capture_output=True, text=True, timeout=60
        ).stdout
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.wait(timeout=10)
    line = next(x for x in out.splitlines() if x.startswith("plant_two"))
    _, readers, writers = line.split()
    # readers: command, estop, estop reset, the requests of 8 services (e-stop, reset, 6
    # parameter services); writers: 3 sensors, diagnostics, parameters, parameter events,
    # 8 services' replies
    assert int(readers) == 11 and int(writers) == 14


def test_launch_sigterm_stops_all_and_finalises_the_bag(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [str(BIN / "hydro"), "launch", "sim", "--out", str(out), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    log = out / "logs" / "control.log"  # the container (plant, servo, balancer) is the clock
    end = time.time() + 60
    while time.time() < end and not (log.is_file() and b"ready" in log.read_bytes()):
        time.sleep(0.1)
    time.sleep(2.0)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130  # interrupted, and it says so
    assert "interrupted" in " ".join(stderr.split())
    summary = json.loads(stdout)
    assert "interrupted" in summary["exit_message"]
    children = [
        p for p in psutil.process_iter(["cmdline"]) if str(out) in " ".join(p.info["cmdline"] or [])
    ]
    assert children == []  # every node process is gone
    from hydro_runtime.bag import read_bag

    assert sum(1 for _ in read_bag(out / "bag", ["/rig/joint_states"])) > 0
    # the bag alone gives back every key of the run's summary: the nodes' statistics are in
    # it, the live run's figures (CPU, timing) in its metadata
    again = subprocess.run(
        [str(BIN / "hydro"), "analyze", str(out / "bag"), "--out", str(tmp_path / "a"), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert again.returncode == 0, again.stderr
    re_summary = json.loads(again.stdout.strip().splitlines()[-1])
    run = json.loads((out / "summary.json").read_text())
    assert {"safe_cycles", "servo_commands", "cpu_percent", "latency_p99_us"} <= set(run)
    assert {k: re_summary.get(k) for k in run} == run
