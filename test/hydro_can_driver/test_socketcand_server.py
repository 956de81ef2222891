"""The socketcand server bus against python-can's own socketcand client, and the rig over it."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from hydro_bringup.setups import load_setup
from hydro_can_driver.node import CanDriverNode
from hydro_can_driver.socketcand_server import SocketcandServerBus
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS
from ..realtime import require_recorded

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


class _Served:
    """A server bus served by a background thread (the owner side of the emulated rig)."""

    def __init__(self, port: int = 0) -> None:
        import threading

        self.bus = SocketcandServerBus(port=port)
        self.port = self.bus.address[1]
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop:
            self.bus.recv(timeout=0.01)

    def close(self) -> None:
        self._stop = True
        self._t.join()
        self.bus.shutdown()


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


def test_driver_survives_its_bus_going_away_and_reconnects():
    """The emulated rig (the server) stops: the driver's socket breaks (an OSError, not a
    CanError); it goes safe, says so, and reopens the bus once the server is back."""
    served = _Served()
    s = load_setup(
        PARAMS,
        {
            "can_driver": {
                "can_interface": "socketcand",
                "can_channel": "vcan0",
                "can_port": served.port,
                "reconnect_period_s": 0.05,
            }
        },
    )
    drv = CanDriverNode(s.values["can_driver"])
    diag = _Diagnostics()
    g = LockstepGraph([drv, diag])
    try:
        g.run(0.01)
        assert drv.stats["frames_tx"] >= 5 and drv.stats["bus_errors"] == 0
        served.close()
        for _ in range(200):  # the peer is gone: the next sends fail
            g.run(0.001)
            if drv.stats["bus_errors"]:
                break
        g.run(0.002)
        assert drv.stats["bus_errors"] >= 1 and drv.bus is None
        assert any(text.startswith("bus error") for text in diag.texts), diag.texts
        served = _Served(port=served.port)
        g.run(0.2)  # reconnect_period_s = 0.05 in lockstep time
        assert drv.stats["reconnects"] >= 1 and drv.bus is not None
        before = drv.stats["frames_tx"]
        g.run(0.01)
        assert drv.stats["frames_tx"] > before  # setpoints flow again
    finally:
        g.shutdown()
        served.close()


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
    """The emulated rig serving its bus, the container (driver, servo, balancer), recorder.
    On any machine: the graph comes up in the right order, every cycle the emulator ran
    (its ticks and those it skipped after a stall make up the run) sent its frames, each
    arrived and became a sample, none is rejected. Where the recorder kept up: every sample
    in the bag. Balance depends on the machine's timing: not judged here."""
    out = tmp_path / "rig"
    cmd = [str(BIN / "hydro"), "launch", "rig", "--emulate", "--duration", "2", "--json"]
    proc = subprocess.run(
        [*cmd, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    # exit 0, or 1 when the run came out too late on this machine (the problems say so)
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["exit_message"] == "finished"
    assert proc.returncode == 0 or summary["problems"]
    drv = json.loads((out / "stats" / "can_driver.json").read_text())
    emu = json.loads((out / "stats" / "rig_emulator.json").read_text())
    assert emu["ticks"] + emu["skipped_ticks"] == 2001  # 2 s at 1 kHz and the first sample
    assert drv["frames_rx"] == emu["emulator_frames_tx"] == 3 * emu["emulator_ticks"]
    assert drv["samples"] == emu["emulator_ticks"] and drv["rejected_frames"] == {}
    # the line that watches the bus, with the port it needs, works as printed (test_docs)
    printed = " ".join(proc.stderr.split())
    assert "cantools monitor config/rig.dbc -i socketcand -c vcan0 --bus-kwargs " in printed
    assert (out / "time_response.png").is_file()  # a launched run writes its figures too
    for log in (out / "logs").glob("*.log"):  # the emulator stops first: no traceback anywhere
        assert "Traceback" not in log.read_text(), log.name
    driver_log = (out / "logs" / "control.log").read_text()  # the container's
    assert "valve disabled" in driver_log or ("setpoint watchdog holds it safe" in driver_log)
    require_recorded(summary, "every sample in the bag")
    assert summary["message_counts"]["/rig/joint_states"] == drv["samples"]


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
    assert time.monotonic() - t0 < 1.0
