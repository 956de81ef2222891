"""A failed bag write is a rig event: an ERROR on /diagnostics, the e-stop latched (or only
the ERROR, ``on_recorder_failure: warn``), and the files finished before it stand.

The failure is real: the process's file-size limit (RLIMIT_FSIZE) makes the kernel refuse
the write with EFBIG, as a full disk refuses it with ENOSPC."""

from __future__ import annotations

import resource
import signal
from contextlib import contextmanager

import pytest
import yaml
from rosbags.rosbag2 import Reader

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.bag import BagWriter
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node
from hydro_runtime.recorder_node import RecorderNode

from ..conftest import PARAMS

LIMIT_B = 2 * 1024 * 1024  # a file of at most 2 MB


@contextmanager
def file_size_limit(limit_b: int):
    """Writes past ``limit_b`` bytes fail with EFBIG in this process (SIGXFSZ ignored)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    before = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_b, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, before)


def _pressure(k: int) -> bytes:
    t = k * 1_000_000
    return m.serialize(m.fluid_pressure(t, "cap", 1e6 + k), T.CAP_PRESSURE.msgtype)


def test_a_refused_write_stops_the_writer_and_keeps_the_finished_files(tmp_path):
    bag = tmp_path / "bag"
    w = BagWriter(bag, T.TOPICS, split_period_s=1.0, compression=False)
    given = 0
    with file_size_limit(LIMIT_B):
        while not w.failed and given < 10_000:  # 1 ms apart: a file a second
            junk = bytes(4096 if given >= 2000 else 0)  # the third file reaches the limit
            w.write(T.CAP_PRESSURE.name, given * 1_000_000, _pressure(given) + junk)
            given += 1
        w.write(T.CAP_PRESSURE.name, given * 1_000_000, _pressure(given))  # after it: lost
        given += 1
        w.close()  # no exception: the failure was reported as it happened
    assert "File too large" in w.failed and "bag_2.mcap" in w.failed
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == ["bag_0.mcap", "bag_1.mcap"]
    with Reader(bag) as r:  # the finished files, read by rosbags
        kept = r.message_count
    assert kept == 2000  # the first two seconds, whole
    # every message is in the bag or counted lost (the abandoned file's, the refused one,
    # the one after it)
    assert kept + w.lost == given and w.lost >= 2


class _Listener(Node):
    NAME = "listener"

    def __init__(self) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.errors: list[str] = []

    def setup(self, ctx):
        ctx.subscribe(T.DIAGNOSTICS, self._on_diag)

    def _on_diag(self, msg):
        ours = [x for x in msg.status if x.name == "recorder"]
        self.errors += [x.message for x in ours if x.level == m.ERROR]

    def tick(self):
        pass


@pytest.mark.parametrize("policy", ["stop", "warn"])
def test_the_recorder_reports_a_failed_write_and_by_default_latches_the_e_stop(tmp_path, policy):
    s = load_setup(
        PARAMS,
        {
            "recorder": {
                "bag_path": str(tmp_path / "bag"),
                "writer_process": False,  # the writer in this process, under the limit
                "split_period_s": 0.5,  # files of ~140 kB
                "on_recorder_failure": policy,
            }
        },
    )
    plant = NODE_CLASSES["plant_sim"](s.values["plant_sim"])
    rec = RecorderNode(s.values["recorder"])
    listener = _Listener()
    g = LockstepGraph([plant, rec, listener], open_inputs=[T.VALVE_COMMAND.name])  # no servo
    g.run(0.6)  # a file finished
    assert not plant.guard.latched and not rec.failure
    before = signal.getsignal(signal.SIGXFSZ)
    with file_size_limit(48 * 1024):
        t_fail = None
        for _ in range(200):  # the recorder's file grows to the limit
            g.run(0.01)
            if rec.failure:
                t_fail = g.t_ns
                break
        g.run(0.02)
    signal.signal(signal.SIGXFSZ, before)
    assert t_fail is not None and "File too large" in rec.failure
    assert listener.errors and "bag write failed" in listener.errors[0]
    if policy == "stop":
        assert plant.guard.latched and "e-stop" in plant.guard.latched
    else:
        assert not plant.guard.latched
    assert rec.summary()["bag_messages_lost"] > 0
    g.shutdown()
    with Reader(tmp_path / "bag") as r:
        assert r.message_count > 0  # what was finished before the failure


def test_a_disk_without_room_for_min_free_mb_is_refused_at_start(tmp_path):
    s = load_setup(PARAMS, {"recorder": {"bag_path": str(tmp_path / "bag"), "min_free_mb": 1e7}})
    with pytest.raises(ValueError, match=r"MB free for .*less than min_free_mb = 1e\+07 MB"):
        RecorderNode(s.values["recorder"])
    assert not (tmp_path / "bag").exists()  # nothing created


def test_a_filling_disk_is_a_failure_a_split_period_before_it_is_full(tmp_path, monkeypatch):
    """The free space (here what statvfs would say, patched) against min_free_mb and the
    next split periods' data: reported, and the e-stop latched, while nothing is lost."""
    import hydro_runtime.recorder_node as rn

    free = {"bytes": 10**12}
    monkeypatch.setattr(rn, "free_bytes", lambda path: free["bytes"])
    s = load_setup(
        PARAMS,
        {"recorder": {"bag_path": str(tmp_path / "bag"), "split_period_s": 0.5}},
    )
    plant = NODE_CLASSES["plant_sim"](s.values["plant_sim"])
    rec = RecorderNode(s.values["recorder"])
    listener = _Listener()
    g = LockstepGraph([plant, rec, listener], open_inputs=[T.VALVE_COMMAND.name])  # no servo
    g.run(1.2)  # two checks with room to spare
    assert not rec.failure and not plant.guard.latched
    per_split = rec.bytes_in / 1.2 * 0.5
    free["bytes"] = 100 * 10**6 + round(2 * per_split)  # room for two more periods, not four
    t_low = g.t_ns
    while not rec.failure and g.t_ns - t_low < 2 * 10**9:
        g.run(0.01)
    assert rec.failure.startswith("disk nearly full: 100.") and "min_free_mb 100" in rec.failure
    assert g.t_ns - t_low <= 0.5e9 + 0.02e9  # within one split period
    assert listener.errors and "disk nearly full" in listener.errors[0]
    g.run(0.05)
    assert plant.guard.latched and "e-stop" in plant.guard.latched
    g.shutdown()
    assert rec.summary()["bag_messages_lost"] == 0
    with Reader(tmp_path / "bag") as r:
        assert r.message_count == sum(rec.writer.counts.values())  # every message kept
