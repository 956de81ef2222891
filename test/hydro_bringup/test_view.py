"""The Foxglove viewer against a client written from the published protocol spec
(foxglove.websocket.v1: JSON "advertise"/"subscribe", binary opcode 0x01 message data; the
SDK >= 0.30 negotiates it under the subprotocol name foxglove.sdk.v1), not the SDK's own
classes; payloads decoded with the schema the server advertised (rosbags
parses the ros2msg text)."""

from __future__ import annotations

import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets.sync.client")

from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402
from websockets.exceptions import ConnectionClosedError  # noqa: E402

from hydro_bringup.launcher import free_port  # noqa: E402
from hydro_bringup.timing import timing_figures  # noqa: E402
from hydro_runtime.bag import read_bag  # noqa: E402
from hydro_runtime.messages import stamp_ns  # noqa: E402

from ..realtime import FINISHED_CODES, judged_on_time, judged_recorded  # noqa: E402

#: real-time graphs: run one at a time, after the rest (Makefile)
pytestmark = pytest.mark.realtime

BIN = Path(sys.executable).parent
#: the protocol's name, and the name foxglove-sdk >= 0.30 serves the same protocol under
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


class SpecClient:
    """A minimal foxglove.websocket.v1 client: advertise -> subscribe -> message data."""

    def __init__(self, url: str, topics: list[str], timeout_s: float = 60.0) -> None:
        end = time.monotonic() + timeout_s
        while True:
            try:
                conn = websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=2)
                self.ws = conn.__enter__()  # the connection; closed by the server at the end
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.2)
        assert self.ws.subprotocol in SUBPROTOCOLS
        self.channels: dict[str, dict] = {}
        while not set(topics) <= set(self.channels):
            msg = json.loads(self.ws.recv(timeout=timeout_s))
            if msg.get("op") == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
        self.subs = {i + 1: self.channels[t] for i, t in enumerate(topics)}
        self.ws.send(json.dumps({
            "op": "subscribe",
            "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in self.subs.items()],
        }))  # fmt: skip
        self.received: dict[str, list[bytes]] = {t: [] for t in topics}
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        """Collect message data until the server closes the connection (cleanly: the
        iteration ends; abruptly: ConnectionClosedError); anything else is kept and raised
        by :meth:`decoded`."""
        try:
            for frame in self.ws:
                if isinstance(frame, bytes) and frame[0] == 0x01:
                    sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                    self.received[self.subs[sub_id]["topic"]].append(frame[13:])
        except ConnectionClosedError:
            return
        except BaseException as exc:  # raised in the test's thread by decoded()
            self.error = exc

    def wait_for_data(self, topic: str, timeout_s: float) -> None:
        """Until the first message of ``topic`` arrives."""
        end = time.monotonic() + timeout_s
        while not self.received[topic]:
            assert time.monotonic() < end, f"no {topic} within {timeout_s:g} s"
            assert self.error is None, self.error
            time.sleep(0.05)

    def decoded(self, topic: str) -> list:
        """Every payload of ``topic`` decoded with the advertised schema."""
        if self.error is not None:
            raise self.error
        ch = self.channels[topic]
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg"
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(ch["schema"], ch["schemaName"]))
        return [store.deserialize_cdr(p, ch["schemaName"]) for p in self.received[topic]]


def _stop(*procs: subprocess.Popen) -> None:
    """Each process still running: SIGINT (the launcher stops its whole graph on it), then
    SIGKILL to its process group after 30 s."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def test_launch_sim_view_serves_95_percent_of_the_full_rate_topics(tmp_path):
    """On any machine: the run finishes and the viewer serves the rig's messages, decoded
    with the schemas it advertised. Where the recorder and the viewer kept up: 95 % of what
    the bag holds of a 5 s window reached the client."""
    port = free_port()
    out = tmp_path / "run"
    topics = ["/rig/pressure/cap", "/rig/joint_states"]
    proc = subprocess.Popen(
        [str(BIN / "hydro"), "launch", "sim", "--view", "--view-port", str(port),
         "--duration", "9", "--json", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        client = SpecClient(f"ws://127.0.0.1:{port}", topics)
        stdout, _ = proc.communicate(timeout=180)
        time.sleep(0.5)
    finally:
        _stop(proc)
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert proc.returncode in FINISHED_CODES and summary["exit_message"] == "finished", summary
    # the decoded payloads are the rig's messages, not just bytes
    cap = client.decoded("/rig/pressure/cap")
    assert cap and 1e5 < cap[len(cap) // 2].fluid_pressure < 7e6
    js = client.decoded("/rig/joint_states")
    assert js and len(js[len(js) // 2].position) == 4  # piston, joint, pendulum, spool
    recorded: dict[str, list[int]] = {t: [] for t in topics}
    for rec in read_bag(out / "bag", topics):
        recorded[rec.topic].append(stamp_ns(rec.msg))
    t0 = min(recorded["/rig/pressure/cap"]) + 2_000_000_000  # a 5 s window inside the run
    window = (t0, t0 + 5_000_000_000)
    what = "the full-rate share of the bag"
    with (
        judged_on_time(summary, what),
        judged_recorded(summary, what),
        judged_recorded(summary, what, "viewer"),
    ):
        for topic in topics:
            got = {stamp_ns(m) for m in client.decoded(topic)}
            want = [s for s in recorded[topic] if window[0] <= s < window[1]]
            assert len(want) > 4500  # full rate: 1 kHz
            seen = sum(s in got for s in want)
            assert seen >= 0.95 * len(want), f"{topic}: {seen} of {len(want)}"


def test_replay_view_streams_a_bag_at_its_recorded_rate(tmp_path):
    from hydro_bringup.cli import main
    from hydro_bringup.viewer.replay import replay_into_view

    run = tmp_path / "p"
    assert main(["sim", "pendulum", "--duration", "3", "--out", str(run)]) == 0
    port = free_port()
    got: dict[str, SpecClient] = {}

    def connect(view) -> None:
        got["c"] = SpecClient(f"ws://127.0.0.1:{view.port}", ["/rig/pressure/cap",
                                                               "/view/driving_force"])  # fmt: skip

    res = replay_into_view(run / "bag", 1.0, "127.0.0.1", port, on_ready=connect)
    assert res["wall_s"] == pytest.approx(res["bag_s"], rel=0.05)
    time.sleep(0.3)
    client = got["c"]
    caps = client.decoded("/rig/pressure/cap")
    assert len(caps) > 0.9 * 3000
    force = client.decoded("/view/driving_force")  # derived in the viewer, not in the graph
    assert len(force) > 0.9 * 3000 and all(abs(f.wrench.force.x) < 1e4 for f in force)


def test_the_shipped_layout_plots_only_topics_the_viewer_serves():
    """config/foxglove/rig.json: every panel of the layout tree has a config, and every
    plotted path names a topic the viewer serves and a field its message type has."""
    from hydro_runtime.messages import msgdef
    from hydro_runtime.topics import TOPICS, VIEW_TOPICS

    doc = json.loads((Path(__file__).parents[2] / "config" / "foxglove" / "rig.json").read_text())
    served = {t.name: t.msgtype for t in (*TOPICS, *VIEW_TOPICS)}

    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    panels = leaves(doc["layout"])
    assert set(panels) == set(doc["configById"])
    assert any(p.startswith("DiagnosticSummary!") for p in panels)
    paths = [p["value"] for c in doc["configById"].values() for p in c.get("paths", [])]
    assert len(paths) >= 10
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in served, path
        first = field.split(".")[0].split("[")[0]
        assert f" {first}" in msgdef(served[topic]), path  # a field of the message


def test_hydro_view_joins_a_running_graph_and_stops_on_ctrl_c(tmp_path):
    """On any machine: the viewer joins, serves both topics decimated to at most the asked
    rate (by the samples' stamps), stops on Ctrl-C and the graph runs on. Where the graph
    and the viewer kept time: the full asked rate."""
    port = free_port()
    graph = subprocess.Popen(
        [str(BIN / "hydro"), "launch", "sim", "--duration", "15", "--json",
         "--out", str(tmp_path / "g")],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
    )  # fmt: skip
    viewer = subprocess.Popen(
        [str(BIN / "hydro"), "view", "--port", str(port), "--max-rate-hz", "100"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        env=dict(os.environ, HYDRO_STATS_FILE=str(tmp_path / "viewer.json")),
    )  # fmt: skip
    try:
        client = SpecClient(f"ws://127.0.0.1:{port}", ["/rig/pressure/cap", "/view/casimir"])
        client.wait_for_data("/rig/pressure/cap", 120.0)  # the graph is up and running
        time.sleep(6.0)
        caps = client.decoded("/rig/pressure/cap")
        casimir = client.decoded("/view/casimir")
        viewer.send_signal(signal.SIGINT)
        assert viewer.wait(timeout=30) in (0, 130)
        assert graph.poll() is None  # the graph runs on without its viewer
        summary = json.loads(graph.communicate(timeout=120)[0].strip().splitlines()[-1])
    finally:
        _stop(viewer, graph)
    for served in (caps, casimir):
        stamps = sorted(stamp_ns(m) for m in served)
        assert stamps, "nothing served"
        gaps = [b - a for a, b in itertools.pairwise(stamps)]
        assert min(gaps, default=10_000_000) >= 10_000_000  # at most 100 Hz, by the stamps
    viewer_stats = json.loads((tmp_path / "viewer.json").read_text())
    viewer_timing = {"timing": timing_figures({"viewer": viewer_stats})}
    with (
        judged_on_time(summary, "the viewer's full rate"),
        judged_recorded(viewer_timing, "the viewer's rate", "viewer"),
    ):
        for served in (caps, casimir):
            stamps = sorted(stamp_ns(m) for m in served)
            span_s = (stamps[-1] - stamps[0]) / 1e9
            # 100 Hz over the span the client saw (a sample a 10 ms step of the 1 kHz stamps)
            assert span_s > 3.0 and len(stamps) >= 0.95 * 100 * span_s, (len(stamps), span_s)


def test_foxglove_js_clients_of_both_names_get_the_decimated_rate(tmp_path):
    """@foxglove/ws-protocol's client, once offering the spec's subprotocol and once the
    SDK's, on `hydro launch sim --view --max-rate-hz 100`: on any machine both connect,
    decode /rig/pressure/cap and never get more than 100 Hz by the stamps; where the run
    kept time, both get the full 100 Hz."""
    from hydro_bringup.viewer.front import SDK_SUBPROTOCOL, SPEC_SUBPROTOCOL

    from ..foxglove_js import finish_js_client, start_js_client

    port = free_port()
    proc = subprocess.Popen(
        [str(BIN / "hydro"), "launch", "sim", "--view", "--view-port", str(port),
         "--max-rate-hz", "100", "--duration", "9", "--json", "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        SpecClient(f"ws://127.0.0.1:{port}", ["/rig/pressure/cap"]).wait_for_data(
            "/rig/pressure/cap", 120.0
        )  # the graph is up and serving
        clients = {
            name: start_js_client(f"ws://127.0.0.1:{port}", name, "/rig/pressure/cap", 5.0)
            for name in (SPEC_SUBPROTOCOL, SDK_SUBPROTOCOL)
        }
        got = {name: finish_js_client(c) for name, c in clients.items()}
        stdout, _ = proc.communicate(timeout=180)
    finally:
        _stop(proc)
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["exit_message"] == "finished", summary
    for name, res in got.items():
        assert res["returncode"] == 0 and res["subprotocol"] == name, res
        assert res["schemaName"] == "sensor_msgs/msg/FluidPressure"
        assert res["stamps_ns"] and all(1e5 < p < 7e6 for p in res["pressures_pa"])
        gaps = [b - a for a, b in itertools.pairwise(res["stamps_ns"])]
        assert min(gaps, default=10_000_000) >= 10_000_000, name  # at most 100 Hz
    what = "the JS clients' full 100 Hz"
    with judged_on_time(summary, what), judged_recorded(summary, what, "viewer"):
        for name, res in got.items():
            stamps = res["stamps_ns"]
            span_s = (stamps[-1] - stamps[0]) / 1e9
            assert span_s > 3.0 and len(stamps) >= 0.95 * 100 * span_s, (name, len(stamps), span_s)
