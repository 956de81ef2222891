"""rosbag2 MCAP bags: layout, independent read-back, and what a killed recorder leaves."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.bag import BackgroundBagWriter, BagWriter, read_bag


def _fill(writer, n):
    for k in range(n):
        t = k * 1_000_000
        writer.write(
            T.CAP_PRESSURE.name,
            t,
            m.serialize(m.fluid_pressure(t, "cap", 1e6 + k), T.CAP_PRESSURE.msgtype),
        )
        writer.write(T.FORCE_REF.name, t, m.serialize(m.wrench_x(t, float(k)), T.FORCE_REF.msgtype))


def test_layout_and_independent_readers(tmp_path):
    bag = tmp_path / "bag"
    w = BagWriter(bag, T.TOPICS, custom_data={"experiment": "x"})
    _fill(w, 500)
    w.close()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["message_count"] == 1000
    assert meta["custom_data"] == {"experiment": "x"}
    with (bag / meta["relative_file_paths"][0]).open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        for c in summary.channels.values():
            qos = yaml.safe_load(c.metadata["offered_qos_profiles"])
            assert qos[0]["reliability"] == "reliable" and qos[0]["history"] == "keep_last"
    with Reader(bag) as r:
        assert r.message_count == 1000
        topics = {c.topic: c.msgtype for c in r.connections}
        assert topics[T.CAP_PRESSURE.name] == "sensor_msgs/msg/FluidPressure"
    got = [x.msg.fluid_pressure for x in read_bag(bag, [T.CAP_PRESSURE.name])]
    assert got == [1e6 + k for k in range(500)]


def test_background_writer_writes_the_same_messages(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    wa, wb = BagWriter(a, T.TOPICS), BackgroundBagWriter(b, T.TOPICS, batch=37)
    _fill(wa, 300)
    _fill(wb, 300)
    wa.close()
    wb.close()
    ra = [(x.topic, x.t_ns, x.data) for x in read_bag(a)]
    rb = [(x.topic, x.t_ns, x.data) for x in read_bag(b)]
    assert ra == rb and len(ra) == 600


def test_killed_recorder_keeps_all_but_the_last_split(tmp_path):
    bag = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import time
        from hydro_runtime import messages as m, topics as T
        from hydro_runtime.bag import BagWriter
        w = BagWriter({str(bag)!r}, T.TOPICS, split_period_s=0.2)
        k = 0
        while True:
            t = k * 1_000_000
            w.write(T.CAP_PRESSURE.name, t,
                    m.serialize(m.fluid_pressure(t, "cap", float(k)), T.CAP_PRESSURE.msgtype))
            k += 1
            if k % 100 == 0:
                time.sleep(0.01)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    try:
        time.sleep(2.5)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    values = [x.msg.fluid_pressure for x in read_bag(bag)]
    assert len(values) > 1000  # more than a second's worth survived the kill
    assert values == [float(k) for k in range(len(values))]  # in order, nothing garbled
