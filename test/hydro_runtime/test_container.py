"""A container (several nodes in one DDS transport): in-process delivery, DDS for the rest."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic as DdsTopic

from hydro_runtime import messages as m
from hydro_runtime.cdr import decoder_for, encoder_for
from hydro_runtime.dds.idl import dds_topic_name, idl_type
from hydro_runtime.dds.transport import DdsTransport, dds_qos
from hydro_runtime.node import Node
from hydro_runtime.topics import Qos, Topic

from ..conftest import REPO
from ..realtime import FINISHED_CODES, judged_on_time, judged_recorded

#: real-time graphs: run one at a time, after the rest (Makefile)
pytestmark = pytest.mark.realtime

BIN = Path(sys.executable).parent
ENV = dict(
    os.environ, HYDRO_TRANSPORT="dds", CYCLONEDDS_URI=(REPO / "config" / "cyclonedds.xml").as_uri()
)
FP = "sensor_msgs/msg/FluidPressure"
A = Topic("/test/container/a", FP, Qos(True, 1000))
B = Topic("/test/container/b", FP, Qos(True, 1000))
C = Topic("/test/container/c", FP, Qos(True, 1000))
DOMAIN = 47


class Source(Node):
    """Publishes sample k on A each tick; notes the tick at which each echo on B came back.
    A thread of its own publishes once on C (as the CAN driver's receive thread does)."""

    NAME = "source"
    SPECS = ()

    def __init__(self) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.k = 0
        self.echo_ticks: list[tuple[int, int]] = []  # (sample k echoed, ticks done then)

    def setup(self, ctx):
        self._a = ctx.publisher(A)
        self._c = ctx.publisher(C)
        ctx.subscribe(B, lambda msg: self.echo_ticks.append((int(msg.fluid_pressure), self.k)))
        self.thread: threading.Thread | None = None

    def tick(self):
        self._a.publish(m.fluid_pressure(self.ctx.now_ns(), "src", float(self.k)))
        self.k += 1
        if self.k == 10:  # while the loop runs (a timer from setup could fire after it)
            sample = m.fluid_pressure(0, "thread", 7.0)
            self.thread = threading.Thread(target=lambda: self._c.publish(sample))
            self.thread.start()


class Echo(Node):
    """Sends every sample of A back on B; keeps what it got on A and C."""

    NAME = "echo"
    SPECS = ()

    def __init__(self) -> None:
        super().__init__({"rate_hz": 250.0})
        self.got: list[tuple[str, float]] = []
        self.on_c: list[float] = []

    def setup(self, ctx):
        self._b = ctx.publisher(B)
        ctx.subscribe(A, self._on_a)
        ctx.subscribe(C, lambda msg: self.on_c.append(msg.fluid_pressure))

    def _on_a(self, msg):
        self.got.append((msg.header.frame_id, msg.fluid_pressure))
        if msg.header.frame_id == "src":
            self._b.publish(msg)

    def tick(self):
        pass


def test_container_delivers_in_process_once_and_still_on_dds():
    source, echo = Source(), Echo()
    # a domain of its own: the graphs that later tests launch must not see these nodes
    transport = DdsTransport([source, echo], domain_id=DOMAIN, process_name="test_container")
    # another participant is another process to the container (its own writers are ignored)
    peer = DomainParticipant(DOMAIN)
    readers = {
        t.name: DataReader(
            peer, DdsTopic(peer, dds_topic_name(t.name), idl_type(FP)), dds_qos(t.qos, FP)
        )
        for t in (A, B)
    }
    ext = DataWriter(peer, DdsTopic(peer, dds_topic_name(A.name), idl_type(FP)), dds_qos(A.qos, FP))
    assert transport.wait_for_peers({"w:/test/container/a": 1, "r:/test/container/a": 1}, 10)
    encode, decode = encoder_for(FP), decoder_for(FP)
    ext_samples = 5

    def outside() -> None:
        time.sleep(0.1)
        for i in range(ext_samples):
            ext.write(idl_type(FP).deserialize(encode(m.fluid_pressure(0, "ext", 100.0 + i))))
            time.sleep(0.01)

    t = threading.Thread(target=outside)
    t.start()
    transport.spin(0.6)
    t.join()
    n = source.k
    assert n > 0  # a stalled machine runs fewer ticks; each one counts below
    # every sample reached the echo exactly once, in order: nothing came back through DDS
    assert [v for f, v in echo.got if f == "src"] == [float(k) for k in range(n)]
    # the outside writer's samples reached it too, once each
    assert [v for f, v in echo.got if f == "ext"] == [100.0 + i for i in range(ext_samples)]
    # each echo came back before the source's next tick: in the process, not over the wire
    assert all(done == k + 1 for k, done in source.echo_ticks)
    assert len(source.echo_ticks) == n
    # a message published on another thread (as the CAN driver's receive thread) reached the
    # process's own subscriber, once
    assert source.thread is not None
    source.thread.join(5)
    assert echo.on_c == [7.0]
    # and every message also went out on DDS
    time.sleep(0.2)
    seen = {
        name: [decode(bytes(s.serialize())) for s in r.take(N=10_000)]
        for name, r in readers.items()
    }
    assert [s.fluid_pressure for s in seen[A.name] if s.header.frame_id == "src"] == [
        float(k) for k in range(n)
    ]
    assert len(seen[B.name]) == n


def _refused(*args: str) -> str:
    """``hydro_container ARGS``: must exit 2 without a traceback; its stderr."""
    res = subprocess.run(
        [str(BIN / "hydro_container"), *args], env=ENV, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    return res.stderr


def test_container_rejects_unknown_nodes_by_name():
    assert "unknown node(s) ['force_sevro']" in _refused("plant_sim", "force_sevro")


def test_container_param_goes_to_the_nodes_that_have_it():
    err = _refused(
        "plant_sim", "force_servo", "--ros-args", "-p", "seed:=3", "-p", "kp_1_s:=20.0",
        "-p", "sead:=3",
    )  # fmt: skip
    # seed (plant) and kp_1_s (servo) were accepted: only the misspelt key is named
    assert "has parameter(s) ['sead']" in err


def test_launch_sim_container_balances_and_records_every_sample(tmp_path):
    """On any machine: two processes (the container and the recorder), every node's figures,
    its parameters in the bag. Where the recorder kept up: every sensor sample and every
    command in the bag; where the run kept time: balanced."""
    out = tmp_path / "run"
    res = subprocess.run(
        [
            str(BIN / "hydro"),
            "launch",
            "sim",
            "--container",
            "--duration",
            "4",
            "--out",
            str(out),
            "--json",
            # a threshold the catch's force transient crosses in any run: a live warning
            "--set",
            "plant_sim.oscillation_force_n=20",
        ],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode in FINISHED_CODES, res.stderr[-2000:]
    s = json.loads(res.stdout.strip().splitlines()[-1])
    assert s["exit_message"] == "finished" and (res.returncode == 0) == (not s["problems"])
    # the nodes' warnings reach the console while the graph runs (the launcher follows logs)
    assert "[warn] [plant_sim] sustained oscillation of the driving force" in res.stderr, (
        res.stderr[-2000:]
    )
    assert set(s["cpu_percent"]) == {"recorder", "control"}  # two processes
    assert set(s["period_jitter_p99_us"]) >= {"plant_sim", "force_servo", "balancer"}
    from hydro_bringup.analysis import node_parameters
    from hydro_runtime.bag import read_bag

    assert set(node_parameters(out / "bag")) == {"plant_sim", "force_servo", "balancer", "recorder"}
    # the recorder got every sensor sample and every command over DDS
    counts: dict[str, int] = {}
    for rec in read_bag(out / "bag", ["/rig/pressure/cap", "/rig/joint_states", "/valve/command"]):
        counts[rec.topic] = counts.get(rec.topic, 0) + 1
    plant = json.loads((out / "stats" / "plant_sim.json").read_text())
    servo = json.loads((out / "stats" / "force_servo.json").read_text())
    with judged_recorded(s, "every sample in the bag"):
        assert counts["/rig/pressure/cap"] == counts["/rig/joint_states"] == plant["plant_ticks"]
        assert counts["/valve/command"] == servo["servo_commands"] + servo["servo_stops"]
    with judged_on_time(s, "balance in real time"):
        assert s["balanced"] is True and res.returncode == 0, s["problems"]


class _Stalls(Node):
    """Counts its ticks; the tick ``stall_at`` sleeps ``stall_s`` (a stall shorter than the
    transport's catch-up limit, just before the run's end)."""

    SPECS = ()

    def __init__(self, name: str, stall_at: int | None, stall_s: float = 0.03) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.NAME = name
        self.ticks = 0
        self.stall_at, self.stall_s = stall_at, stall_s

    def setup(self, ctx):
        pass

    def tick(self):
        if self.ticks == self.stall_at:
            time.sleep(self.stall_s)
        self.ticks += 1


def test_a_run_ends_once_every_member_ran_every_tick_due_before_its_end():
    """A stall just before the end leaves a backlog the members work off: the run ends on
    its schedule, not on the wall clock, so a time-driven node keeps rate x duration + 1
    ticks (beyond the catch-up limit, the skipped ones count instead)."""
    first, second = _Stalls("first", 180), _Stalls("second", None)
    transport = DdsTransport([first, second], domain_id=DOMAIN + 1, process_name="test_end")
    transport.spin(0.2)
    for node, member in zip((first, second), transport.members, strict=True):
        ran = member.stats.ticks + member.stats.skipped
        assert node.ticks == member.stats.ticks and ran >= 201, (node.NAME, ran)
