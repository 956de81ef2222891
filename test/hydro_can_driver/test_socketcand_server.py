"""The socketcand server bus against python-can's own socketcand client, and the rig over it."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import can
import pytest

from hydro_bringup.setups import load_setup
from hydro_can_driver.emulator_node import RigEmulatorNode
from hydro_can_driver.node import CanDriverNode
from hydro_can_driver.socketcand_server import SocketcandServerBus
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS
from ..realtime import FINISHED_CODES, judged_recorded

#: real-time graphs: run one at a time, after the rest (Makefile)
pytestmark = pytest.mark.realtime

BIN = Path(sys.executable).parent


def _client(port: int) -> can.BusABC:
    return can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="vcan0")


def _recv_n(bus: can.BusABC, n: int, timeout_s: float = 2.0) -> list[can.Message]:
    got: list[can.Message] = []
    end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < end:
        if (msg := bus.recv(timeout=0.05)) is not None:
            got.append(msg)
    return got


def _serve_until(
    server: SocketcandServerBus, cond, timeout_s: float = 2.0, got: list | None = None
) -> None:
    """Serve (accept, handshake, relay) until ``cond()``; frames for the owner go to ``got``."""
    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        if (msg := server.recv(timeout=0.01)) is not None and got is not None:
            got.append(msg)
    assert cond()


@pytest.fixture
def server():
    bus = SocketcandServerBus(port=0)
    yield bus
    bus.shutdown()


def _connect(server: SocketcandServerBus) -> can.BusABC:
    """python-can's client handshakes synchronously: serve while it connects."""
    holder: dict[str, can.BusABC] = {}
    t = threading.Thread(target=lambda: holder.setdefault("bus", _client(server.address[1])))
    t.start()
    want = server.clients + 1
    _serve_until(server, lambda: server.clients >= want and not t.is_alive())
    t.join()
    time.sleep(0.03)  # past the join delay: frames reach it from now on
    return holder["bus"]


def test_frames_both_ways_and_between_clients(server):
    a, b = _connect(server), _connect(server)
    try:
        a.send(can.Message(arbitration_id=0x200, data=bytes([1, 2, 3, 4]), is_extended_id=False))
        got: list[can.Message] = []
        _serve_until(server, lambda: len(got) >= 1, got=got)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x200, b"\1\2\3\4")]
        relayed = _recv_n(b, 1)  # the other client sees it as on a shared bus
        assert [(m.arbitration_id, bytes(m.data)) for m in relayed] == [(0x200, b"\1\2\3\4")]
        assert _recv_n(a, 1, 0.2) == []  # not echoed to the sender
        with server.batch():
            for i in range(3):
                server.send(can.Message(arbitration_id=0x181 + i, data=bytes([i] * 8)))
        for cl in (a, b):
            frames = _recv_n(cl, 3)
            assert [(m.arbitration_id, bytes(m.data)) for m in frames] == [
                (0x181 + i, bytes([i] * 8)) for i in range(3)
            ]
        server.send(can.Message(arbitration_id=0x123, is_error_frame=True))
        err = _recv_n(a, 1)
        assert err and err[0].is_error_frame
    finally:
        a.shutdown()
        b.shutdown()


def test_a_frame_sent_while_a_client_joins_reaches_it(server):
    """A boot-up sent right after a client's ``< rawmode >`` (the device answering the
    reset a master sends the moment it connects) is held until the client reads frames,
    not dropped."""
    holder: dict[str, can.BusABC] = {}
    t = threading.Thread(target=lambda: holder.setdefault("bus", _client(server.address[1])))
    t.start()
    _serve_until(server, lambda: server.clients >= 1)
    server.send(can.Message(arbitration_id=0x701, data=b"\x00", is_extended_id=False))
    _serve_until(server, lambda: not t.is_alive())
    t.join()
    got: list[can.Message] = []
    end = time.monotonic() + 2.0
    while not got and time.monotonic() < end:
        server.recv(timeout=0.01)  # serve: the held frame goes out after the join delay
        if (msg := holder["bus"].recv(timeout=0.01)) is not None:
            got.append(msg)
    holder["bus"].shutdown()
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x701, b"\x00")]


def test_malformed_commands_are_counted_and_the_client_leaving_is_noticed(server):
    import socket

    raw = socket.create_connection(server.address)
    _serve_until(server, lambda: len(server._clients) == 1)
    assert raw.recv(64) == b"< hi >"
    raw.sendall(b"< open vcan0 >< rawmode >")
    _serve_until(server, lambda: server.clients == 1)
    raw.sendall(b"< send 200 >< send 200 2 zz 00 >< bogus >< send 7FF 1 05 >")
    got: list[can.Message] = []
    _serve_until(server, lambda: server.bad_commands >= 3 and len(got) == 1, got=got)
    assert bytes(got[0].data) == b"\x05"  # the good frame still gets through
    raw.close()
    _serve_until(server, lambda: server.dropped_clients == 1)


class _Emulated:
    """The emulated rig serving its bus (``SocketcandServerBus``) on a thread of its own,
    a cycle a millisecond: the other end of a socketcand link, as in ``hydro launch rig
    --emulate``."""

    def __init__(self) -> None:
        s = load_setup(PARAMS, {"rig_emulator": {"lock_piston": True}})
        self.server = SocketcandServerBus(port=0)
        self.port = self.server.address[1]
        self.emu = RigEmulatorNode(s.values["rig_emulator"], bus=self.server)
        self.graph = LockstepGraph([self.emu])
        self._stop = threading.Event()
        self._t: threading.Thread | None = None
        self.start()

    def start(self) -> None:
        self._stop.clear()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.graph.run(0.001)
            time.sleep(0.001)

    def pause(self) -> None:
        self._stop.set()
        assert self._t is not None
        self._t.join()

    def drop_server(self) -> None:
        """The server goes away (the socketcand daemon stops); the devices stay as they are."""
        self.pause()
        self.server.shutdown()

    def serve_again(self) -> None:
        """A server on the same port, in front of the same devices."""
        self.server = SocketcandServerBus(port=self.port)
        self.emu.bus = self.server
        self.emu.network.bus = self.server
        self.start()

    def close(self) -> None:
        if not self._stop.is_set():
            self.pause()
        self.graph.shutdown()
        self.server.shutdown()


class _Diagnostics(Node):
    NAME = "diagnostics_probe"
    SPECS = ()

    def __init__(self) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.texts: list[str] = []

    def setup(self, ctx):
        ctx.subscribe(T.DIAGNOSTICS, lambda msg: self.texts.extend(s.message for s in msg.status))

    def tick(self) -> None:
        pass


def test_the_client_raises_once_the_server_closed_the_connection():
    """python-can's socketcand client reads the empty read of a closed connection as "no
    frame yet" and polls again at once (a busy loop, at SCHED_FIFO a CPU taken from the
    node's loop); the driver's client raises instead, before the receive's timeout."""
    from hydro_can_driver.bus import open_bus

    server = SocketcandServerBus("vcan0", "127.0.0.1", 0)
    pump = threading.Thread(target=lambda: [server.recv(0.01) for _ in range(50)], daemon=True)
    pump.start()  # the server answers the client's handshake
    client = open_bus({"can_interface": "socketcand", "can_channel": "vcan0",
                       "can_host": "127.0.0.1", "can_port": server.address[1]})  # fmt: skip
    try:
        pump.join()
        server.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
        got = client.recv(2.0)  # the connection works
        assert got is not None and got.arbitration_id == 0x181
        assert client.recv(0.05) is None  # nothing more: a timeout, not an error
        server.shutdown()
        t0 = time.monotonic()
        with pytest.raises(can.CanOperationError, match="closed the connection"):
            client.recv(30.0)
        assert time.monotonic() - t0 < 30.0  # raised, not the timeout
    finally:
        client.shutdown()


def test_driver_survives_its_bus_going_away_and_reconnects():
    """The socketcand server stops: the driver's socket breaks (an OSError, not a
    CanError); it goes safe, says so, and reopens the bus once the server is back; the
    devices' PDOs reach it again, and the latch it set stays until a reset."""
    rig = _Emulated()
    s = load_setup(
        PARAMS,
        {
            "can_driver": {
                "can_interface": "socketcand",
                "can_channel": "vcan0",
                "can_port": rig.port,
                "reconnect_period_s": 0.05,
                "arm_on_start": False,
            }
        },
    )
    drv = CanDriverNode(s.values["can_driver"])
    diag = _Diagnostics()
    # setup: the bring-up over TCP, the emulator answering; no servo: the valve held safe
    g = LockstepGraph([drv, diag], open_inputs=["/valve/command"])
    try:
        end = time.monotonic() + 30  # the rig running: the devices took NMT start
        while drv.stats["samples"] == 0 and time.monotonic() < end:
            g.run(0.001)
            time.sleep(0.001)
        assert drv.stats["samples"] > 0 and drv.stats["bus_errors"] == 0
        rig.drop_server()
        for _ in range(2000):  # the peer is gone: the next sends or reads fail
            g.run(0.001)
            if drv.stats["bus_errors"]:
                break
        g.run(0.002)
        assert drv.stats["bus_errors"] >= 1 and drv.bus is None
        assert any(text.startswith("bus error") for text in diag.texts), diag.texts
        rig.serve_again()
        for _ in range(200):  # reconnect_period_s = 0.05 in lockstep time
            g.run(0.01)
            if drv.bus is not None:
                break
        assert drv.stats["reconnects"] >= 1 and drv.bus is not None
        tx, samples = drv.stats["frames_tx"], drv.stats["samples"]
        end = time.monotonic() + 10
        while drv.stats["samples"] <= samples and time.monotonic() < end:
            g.run(0.001)
            time.sleep(0.001)
        assert drv.stats["frames_tx"] > tx  # setpoints flow again
        assert drv.stats["samples"] > samples  # and the devices' PDOs arrive
        assert drv.guard.latched.startswith("bus failed"), drv.guard.latched
    finally:
        g.shutdown()
        rig.close()


def test_can_hub_relays_between_two_python_can_clients(tmp_path):
    log = tmp_path / "hub.log"
    with log.open("wb") as fh:
        hub = subprocess.Popen([str(BIN / "can_hub"), "--port", "0"], stdout=fh)
    try:
        end = time.monotonic() + 10
        while b"listening" not in log.read_bytes() and time.monotonic() < end:
            time.sleep(0.05)
        port = int(log.read_text().split(":")[-1])
        a, b = _client(port), _client(port)
        time.sleep(0.05)
        a.send(can.Message(arbitration_id=0x182, data=b"\x10\x20", is_extended_id=False))
        got = _recv_n(b, 1)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x182, b"\x10\x20")]
        a.shutdown()
        b.shutdown()
    finally:
        hub.terminate()
        assert hub.wait(timeout=10) == 0


def test_launch_rig_emulate_runs_the_graph_over_tcp(tmp_path):
    """The emulated rig serving its bus, the container (driver, servo, balancer), recorder,
    for 10 s with a CAN log. On any machine: the graph comes up in the right order, every
    cycle the emulator ran (its ticks and those it skipped after a stall make up the run)
    sent its three PDOs, each arrived, each cycle's became a sample, none is rejected; the
    CAN log holds every frame the driver's counters saw, on the bag's clock. Where the
    recorder kept up: every sample in the bag. Balance depends on the machine's timing: not
    judged here."""
    out = tmp_path / "rig"
    can_log = out / "can.blf"
    cmd = [str(BIN / "hydro"), "launch", "rig", "--emulate", "--duration", "10", "--json",
           "--can-log", str(can_log)]  # fmt: skip
    proc = subprocess.run(
        [*cmd, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    # exit 0, or 1 when the run came out too late on this machine (the problems say so), or
    # 4 when the recorder could not keep up
    assert proc.returncode in FINISHED_CODES, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["exit_message"] == "finished"
    assert proc.returncode == 0 or summary["problems"]
    drv = json.loads((out / "stats" / "can_driver.json").read_text())
    emu = json.loads((out / "stats" / "rig_emulator.json").read_text())
    # the emulator's cycles from the driver's first setpoint (its clock) and those it
    # skipped after a stall: 10 s at 1 kHz and the first sample (a stall across the end
    # skips to the instant it ends: more)
    assert emu["emulator_ticks"] + emu["skipped_ticks"] >= 10001 >= emu["emulator_ticks"]
    # each of the three devices sends its TPDO every cycle; each one arrives
    assert drv["pdos_rx"] == emu["emulator_pdos_tx"] == 3 * emu["emulator_ticks"]
    assert drv["samples"] == emu["emulator_ticks"] and drv["rejected_frames"] == {}
    # the line that watches the bus, with the port it needs, works as printed (test_docs)
    printed = " ".join(proc.stderr.split())
    assert "cantools monitor config/rig.dbc -i socketcand -c vcan0 --bus-kwargs " in printed
    # a launched run writes its figures too, from its bag: where the recorder kept up (a
    # recorder starved of CPU can close a bag without a complete sample)
    with judged_recorded(summary, "the run's figures from its bag"):
        assert (out / "time_response.png").is_file(), summary.get("problems")
    for log in (out / "logs").glob("*.log"):  # the emulator stops first: no traceback anywhere
        assert "Traceback" not in log.read_text(), log.name
    driver_log = (out / "logs" / "control.log").read_text()  # the container's
    # it stops last: its bus gone with the emulator, or (a late stop) it disables the valve
    assert "the valve's own watchdogs hold it safe" in driver_log or (
        "valve disabled" in driver_log
    )
    _check_can_log(can_log, drv, out / "bag")
    with judged_recorded(summary, "every sample in the bag"):
        assert summary["message_counts"]["/rig/joint_states"] == drv["samples"]


def _check_can_log(path, drv, bag):
    """The CAN log read back by python-can against the driver's own counters: each TPDO it
    received, each setpoint and heartbeat it sent, and the frames its counters do not
    see (the SDOs and NMT of the bring-up), on the bag's clock."""
    from hydro_can_driver.cia import heartbeat_id, rpdo1_id, sdo_rx_id, sdo_tx_id, tpdo1_id
    from hydro_runtime.bag import read_bag
    from hydro_runtime.messages import stamp_ns

    frames = list(can.LogReader(str(path)))
    assert drv["can_log_error"] == ""
    assert len(frames) == drv["can_log_frames_rx"] + drv["can_log_frames_tx"] > 40_000
    rx = Counter(f.arbitration_id for f in frames if f.is_rx)
    tx = Counter(f.arbitration_id for f in frames if not f.is_rx)
    assert sum(rx[tpdo1_id(n)] for n in (1, 2, 3)) == drv["pdos_rx"]
    assert tx[rpdo1_id(1)] + tx[heartbeat_id(100)] == drv["frames_tx"]
    for n in (1, 2, 3):
        assert tx[sdo_rx_id(n)] == rx[sdo_tx_id(n)] >= 10  # every request answered
    # the bag's samples lie inside the log's span: one clock (a 1 s margin for start-up)
    stamps = [stamp_ns(r.msg) / 1e9 for r in read_bag(bag, ["/rig/pressure/cap"])]
    assert frames[0].timestamp - 1.0 < min(stamps) and max(stamps) < frames[-1].timestamp + 1.0


def test_opening_socketcand_without_a_server_fails_at_once():
    """python-can's socketcand client retries a refused connection for 10 s; the driver's
    reopen (every reconnect_period_s, in the node's loop) must not stall that long."""
    from hydro_bringup.launcher import free_port
    from hydro_can_driver.bus import open_bus

    port = free_port()  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(can.CanError, match=f"no socketcand server at 127.0.0.1:{port}"):
        open_bus(
            {"can_interface": "socketcand", "can_channel": "vcan0", "can_host": "127.0.0.1",
             "can_port": port, "can_bitrate": 1_000_000}
        )  # fmt: skip
    assert time.monotonic() - t0 < 5.0  # far from the 10 s of retries, on any machine


@contextlib.contextmanager
def _emulated_rig(out, env, duration_s: float, *args: str):
    """`hydro launch rig --emulate` (its real-time scheduling, as configured) until its
    driver is ready; stopped (SIGTERM to its group) at the end of the block."""
    launch = subprocess.Popen(
        [str(BIN / "hydro"), "launch", "rig", "--emulate", "--duration",
         str(duration_s), "--out", str(out), *args],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        log = out / "logs" / "control.log"
        end = time.monotonic() + 90
        while time.monotonic() < end and b"ready" not in (
            log.read_bytes() if log.is_file() else b""
        ):
            time.sleep(0.2)
        yield
    finally:
        os.killpg(launch.pid, signal.SIGTERM)
        launch.wait(timeout=60)


def test_hydro_arm_estop_and_reset_print_the_drivers_answers(tmp_path):
    """One emulated rig that waits for `hydro arm`: `hydro arm` (the driver's lifecycle
    activate) arms it and prints "armed" with the latency, and says so again on an armed
    rig; `hydro estop` latches it and prints the state its estop service reached; `hydro
    arm` is then refused with the reason (exit 1); `hydro estop --reset` calls the CAN
    driver's estop_reset service (hydro's DDS transport serves it) and prints its answer with
    the latency: released and disarmed, or refused with the reason (a cause a stalled machine
    can leave, exit 1). With no valve side on the domain each exits 1 at once, saying so.
    Only the first arm depends on the machine (a stall before it latches the rig: then a
    reset and another arm, as an operator does); where every try was refused so, the rest
    still runs and the test then skips with the last refusal."""
    env = dict(os.environ, ROS_DOMAIN_ID="94")

    def hydro(*args: str, domain: str = "94") -> tuple[int, str]:
        res = subprocess.run([str(BIN / "hydro"), *args], env={**env, "ROS_DOMAIN_ID": domain},
                             capture_output=True, text=True, timeout=120)  # fmt: skip
        return res.returncode, " ".join((res.stdout + res.stderr).split())  # console: stderr

    with _emulated_rig(tmp_path / "rig", env, 60, "--set", "can_driver.arm_on_start=false"):
        resets = 0
        for _ in range(13):
            code, text = hydro("arm", "--wait", "20")
            if "devices not alive" in text:  # the driver is ready before the devices' PDOs
                time.sleep(0.5)
            elif "refused: latched" in text and resets < 3:  # a stall latched the rig
                resets += 1
                hydro("estop", "--reset", "--wait", "20")  # as an operator: reset, arm again
            else:
                break
        first_arm = None if code == 0 else text
        if code == 0:
            assert re.search(r"armed: the valve follows the servo \(\d+ ms\)", text), text
            code, text = hydro("arm", "--wait", "20")  # an armed rig: said, not refused
            assert code == 0 and "armed: the valve follows the servo" in text, text
        else:  # refused by a latch after a stall, or granted but not ACTIVE in time
            assert code == 1 and re.search(r"arm (refused: .+|granted: .+ did not report "
                                           r"ACTIVE .+) \(\d+ ms\)", text), text  # fmt: skip
        code, text = hydro("estop", "--wait", "20")
        assert code == 0 and "e-stop pressed" in text, text
        assert re.search(r"can_driver: latched: .+; the valve is safe \(\d+ ms\)", text), text
        code, text = hydro("arm", "--wait", "20")
        assert code == 1 and re.search(r"arm refused: latched: .+ \(\d+ ms\)", text), text
        code, text = hydro("estop", "--reset", "--wait", "20")
        assert "e-stop released" in text, text
        # released at once, or after the valve's own fault reset (asked again: by then it
        # is not latched), or refused with the reason
        said = re.search(r"can_driver: (reset refused: .+|latch released; the valve is disarmed "
                         r"\(activate to arm\)|not latched; the valve is disarmed) \(\d+ ms\)",
                         text)  # fmt: skip
        assert said and (code == 0) == (not said[1].startswith("reset refused")), (code, text)
        assert "plant_sim" not in text  # no SIL plant on the rig's graph
    code, text = hydro("arm", "--wait", "1", domain="95")
    assert code == 1 and "no CAN driver offers /can_driver/change_state" in text, text
    code, text = hydro("estop", "--wait", "1", domain="95")
    assert code == 1 and "no node listens on /rig/estop" in text, text
    code, text = hydro("estop", "--reset", "--wait", "1", domain="95")
    assert code == 1 and "no node listens on /rig/estop" in text, text
    if first_arm is not None:
        pytest.skip(f"the first arm: not judged, the machine refused it: {first_arm}")
