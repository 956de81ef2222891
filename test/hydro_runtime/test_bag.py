"""rosbag2 MCAP bags: layout, independent read-back, and what a killed recorder leaves."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.bag import BackgroundBagWriter, BagWriter, DamagedBagError, read_bag
from hydro_runtime.version import HYDRO_VERSION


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
    assert meta["custom_data"] == {"hydro_version": HYDRO_VERSION, "experiment": "x"}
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


@pytest.mark.realtime
def test_killed_recorder_loses_at_most_one_split_period(tmp_path):
    """kill -9 of a writer at 1 kHz in real time: what survives is in order, ungarbled, and
    short of what was written by at most rate x (split_period_s + 0.1 s)."""
    bag, sent = tmp_path / "killed", tmp_path / "sent"
    split_s, rate = 0.2, 1000.0
    script = textwrap.dedent(f"""
        import os, time
        from hydro_runtime import messages as m, topics as T
        from hydro_runtime.bag import BagWriter
        w = BagWriter({str(bag)!r}, T.TOPICS, split_period_s={split_s})
        fd = os.open({str(sent)!r}, os.O_WRONLY | os.O_CREAT)
        t0 = time.monotonic_ns()
        k = 0
        while True:
            due = t0 + k * 1_000_000
            while time.monotonic_ns() < due:
                pass
            w.write(T.CAP_PRESSURE.name, due,
                    m.serialize(m.fluid_pressure(due, "cap", float(k)), T.CAP_PRESSURE.msgtype))
            k += 1
            os.pwrite(fd, str(k).ljust(12).encode(), 0)  # written so far
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    try:
        time.sleep(3.0)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    written = int(sent.read_text().split()[0])
    values = [x.msg.fluid_pressure for x in read_bag(bag)]
    assert values == [float(k) for k in range(len(values))]  # in order, nothing garbled
    assert written > 1500  # the writer really ran (not a count of nothing)
    assert written - len(values) <= rate * (split_s + 0.1), (written, len(values))


def test_files_split_on_message_time_whatever_the_rate(tmp_path, monkeypatch):
    """Lockstep writes 10 s of messages in well under a second of wall time: still one
    file per split period of message time. The wall-clock guard (its own test below) is
    held off: on a loaded machine the fill can take longer than a split period."""
    monkeypatch.setattr(BagWriter, "_wall_due", lambda self: False)
    bag = tmp_path / "fast"
    w = BagWriter(bag, T.TOPICS, split_period_s=1.0)
    _fill(w, 10_000)  # 10 s at 1 kHz, written as fast as it goes
    w.close()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(meta["files"]) == 10
    assert all(f["duration"]["nanoseconds"] < 1_000_000_000 for f in meta["files"])


@pytest.mark.realtime
def test_wall_clock_guard_splits_a_slow_topic(tmp_path):
    bag = tmp_path / "slow"
    w = BagWriter(bag, T.TOPICS, split_period_s=0.1)
    _fill(w, 3)
    time.sleep(0.15)
    w.poll()  # no message since: the guard finishes the file anyway
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 6 and len(meta["relative_file_paths"]) == 1
    w.close()


def test_truncated_file_is_named_and_the_rest_is_read(tmp_path):
    bag = tmp_path / "cut"
    w = BagWriter(bag, T.TOPICS, split_period_s=1.0)
    _fill(w, 3000)  # 3 files of 1000 samples (2 topics each)
    w.close()
    files = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    assert len(files) == 3
    data = files[1].read_bytes()
    files[1].write_bytes(data[: len(data) // 2])  # the middle file cut in half
    with pytest.raises(DamagedBagError, match=files[1].name) as err:  # without `damaged`
        list(read_bag(bag))
    assert err.value.path == str(files[1]) and 0 < err.value.messages_read < 2000
    damaged = []
    got = [x.msg.fluid_pressure for x in read_bag(bag, [T.CAP_PRESSURE.name], damaged)]
    assert [Path(d.path).name for d in damaged] == [files[1].name]
    assert got[:1000] == [1e6 + k for k in range(1000)]
    assert got[-1000:] == [1e6 + k for k in range(2000, 3000)]
    assert 1000 + damaged[0].messages_read == len(got) - 1000  # the readable part of file 1


def test_topic_reads_through_the_index_agree_with_the_stream(tmp_path):
    """A read of some topics seeks through each file's chunk index; it yields what the whole
    stream holds of those topics, in recorded order."""
    bag = tmp_path / "b"
    w = BagWriter(bag, T.TOPICS, split_period_s=1.0)
    _fill(w, 2500)
    w.close()
    topic = T.FORCE_REF.name
    stream = [(x.topic, x.t_ns, x.data) for x in read_bag(bag) if x.topic == topic]
    indexed = [(x.topic, x.t_ns, x.data) for x in read_bag(bag, [topic])]
    assert len(indexed) == 2500 and indexed == stream


def test_a_garbled_chunk_is_named_and_what_came_before_is_kept(tmp_path):
    bag = tmp_path / "g"
    w = BagWriter(bag, T.TOPICS, split_period_s=1.0)
    _fill(w, 3000)
    w.close()
    files = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    with files[1].open("rb") as f:
        chunks = sorted(
            make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )
    assert len(chunks) > 2
    c = chunks[len(chunks) // 2]
    data = bytearray(files[1].read_bytes())
    mid = c.chunk_start_offset + c.chunk_length // 2
    data[mid : mid + 64] = b"\xff" * 64  # a chunk of the middle file garbled, its index intact
    files[1].write_bytes(bytes(data))
    damaged = []
    got = [x.msg.fluid_pressure for x in read_bag(bag, [T.CAP_PRESSURE.name], damaged)]
    assert [Path(d.path).name for d in damaged] == [files[1].name]
    assert got[:1000] == [1e6 + k for k in range(1000)]
    assert got[-1000:] == [1e6 + k for k in range(2000, 3000)]
    assert 0 < damaged[0].messages_read < 1000 and len(got) == 2000 + damaged[0].messages_read
