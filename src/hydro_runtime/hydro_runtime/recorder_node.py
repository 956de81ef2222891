"""The bag recorder as a node: subscribes to every topic and writes a rosbag2 MCAP bag.

A failed write (a disk full, an I/O error, a file-size limit) is a rig event: within a tick
of the recorder (10 ms) an ERROR on ``/diagnostics`` and, with ``on_recorder_failure: stop``
(the default), the e-stop latched, so the rig does not run on unrecorded. The files finished
before the failure stand. The disk is watched before it fills: at start the bag's file
system must have ``min_free_mb`` free, and every split period the free space must hold at
least :data:`SPLITS_AHEAD` more of what the last period recorded (and ``min_free_mb``),
else that is reported as a failure while nothing is lost yet.
"""

from __future__ import annotations

import json
import shutil
import signal
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from hydro_model.paramspec import ParamError, ParamSpec

from . import messages as m
from .bag import BackgroundBagWriter, BagWriter, ThreadedBagWriter
from .cdr import encoder_for, stamp_of
from .common import COMMON_SPECS
from .messages import stamp_ns
from .node import Context, Node
from .topics import CONTROL_TOPICS, DIAGNOSTICS, ESTOP, TOPICS, Topic

#: the topics whose stamp is the sample's: a message's age at the recorder is how long it
#: waited (latched topics can be old when they reach a late reader, and do not count)
_AGED = frozenset(t.name for t in CONTROL_TOPICS)

__all__ = ["SPLITS_AHEAD", "RecorderNode", "free_bytes", "main"]

#: split periods' worth of data the free space must hold beyond ``min_free_mb``
SPLITS_AHEAD = 4


def free_bytes(path: str | Path) -> int:
    """Free bytes (for an unprivileged writer) on the file system that holds ``path`` (or
    its nearest existing parent)."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


class RecorderNode(Node):
    """Records ``topics`` (default: all of :data:`TOPICS`) into ``bag_path``."""

    NAME = "recorder"
    OBSERVER = True
    TICK_DIVIDER = 10  # reads its queues (2000 deep) every 10 ms over DDS
    LINGER_S = 1.0  # the last samples of the nodes stopping with it
    SPECS = (
        *COMMON_SPECS,
        ParamSpec("bag_path", "str", "", "bag directory to create (must not exist)", default=""),
        ParamSpec(
            "split_period_s",
            "float",
            "s",
            "start a new MCAP file this often: a kill loses at most this much",
            0.05,
            3600.0,
            default=1.0,
        ),
        ParamSpec("chunk_size_bytes", "int", "B", "MCAP chunk size", 1024, 2**26, default=65536),
        ParamSpec("writer_process", "bool", "", "write the MCAP in a child process", default=True),
        ParamSpec(
            "custom_data", "str", "", "JSON object stored in metadata.yaml custom_data", default=""
        ),
        ParamSpec(
            "on_recorder_failure",
            "str",
            "",
            "a failed bag write: 'stop' (ERROR on /diagnostics and the e-stop latched) or "
            "'warn' (the ERROR only)",
            choices=("stop", "warn"),
            default="stop",
        ),
        ParamSpec(
            "min_free_mb",
            "float",
            "MB",
            "free space the bag's file system keeps: refused at start below it, and a "
            "failure once a split period from it (0: not watched)",
            0.0,
            1e7,
            default=100.0,
        ),
    )

    def __init__(
        self,
        params: Mapping[str, Any],
        topics: Sequence[Topic] = TOPICS,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        super().__init__(params)
        extra = json.loads(self.params["custom_data"]) if self.params["custom_data"] else {}
        self.custom_data = {**{str(k): str(v) for k, v in extra.items()}, **(custom_data or {})}
        if not self.params["bag_path"]:
            raise ValueError("recorder: parameter 'bag_path' must name the bag directory")
        self.topics = list(topics)
        self.writer: BagWriter | BackgroundBagWriter | ThreadedBagWriter | None = None
        #: the oldest a control message was when it reached the writer [ns]: past the
        #: readers' queue (2000 samples, 2 s at 1 kHz) the bag has lost messages
        self.input_age_max_ns = 0
        self.failure = ""  # the write failure reported, if any
        self._min_free = round(float(self.params["min_free_mb"]) * 1e6)
        self.bytes_in = 0  # CDR bytes handed to the writer (more than MCAP keeps: a bound)
        self._checked_bytes = 0
        self._check_period_ns = round(float(self.params["split_period_s"]) * 1e9)
        self._next_check_ns: int | None = None
        if self._min_free:
            free = free_bytes(self.params["bag_path"])
            if free < self._min_free:
                raise ParamError(
                    f"recorder: {free / 1e6:.0f} MB free for {self.params['bag_path']}, "
                    f"less than min_free_mb = {self._min_free / 1e6:g} MB"
                )

    def setup(self, ctx: Context) -> None:
        if threading.current_thread() is threading.main_thread():
            # a file-size limit is a write error (EFBIG), not the end of the process
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        self._diagnostics = ctx.publisher(DIAGNOSTICS)
        self._estop = ctx.publisher(ESTOP)
        raw = getattr(ctx, "subscribe_raw", None)
        # a child process is forked only where no middleware threads exist (lockstep); a
        # transport whose callbacks run in an executor (rclpy) gets a writer thread
        use_child = self.params["writer_process"] and raw is None
        cls: type[BagWriter | BackgroundBagWriter | ThreadedBagWriter] = BagWriter
        if use_child:
            cls = BackgroundBagWriter
        elif getattr(ctx, "wants_writer_thread", False):
            cls = ThreadedBagWriter
        self.writer = cls(
            self.params["bag_path"],
            self.topics,
            chunk_size=int(self.params["chunk_size_bytes"]),
            split_period_s=float(self.params["split_period_s"]),
            custom_data=self.custom_data,
        )
        for topic in self.topics:
            if raw is not None:
                # not latency-critical: read everything at the (watchdog) tick
                raw(topic, self._raw_writer(topic.name), wake=False, depth=2000)
            else:
                ctx.subscribe(topic, self._writer_for(ctx, topic))

    def _raw_writer(self, name: str) -> Callable[[bytes, int], None]:
        writer = self.writer
        assert writer is not None
        aged = name in _AGED

        def on_raw(data: bytes, t_ns: int) -> None:
            if aged:
                age = t_ns - stamp_of(data)
                if age > self.input_age_max_ns:
                    self.input_age_max_ns = age
            self.bytes_in += len(data)
            writer.write(name, t_ns, bytes(data))

        return on_raw

    def _writer_for(self, ctx: Context, topic: Topic) -> Callable[[Any], None]:
        writer = self.writer
        assert writer is not None
        name, encode = topic.name, encoder_for(topic.msgtype)
        aged = name in _AGED

        def on_msg(msg: Any) -> None:
            t_ns = ctx.now_ns()
            if aged:
                self.input_age_max_ns = max(self.input_age_max_ns, t_ns - stamp_ns(msg))
            data = encode(msg)
            self.bytes_in += len(data)
            writer.write(name, t_ns, data)

        return on_msg

    def write_raw(self, topic: str, t_ns: int, data: bytes) -> None:
        """Record an already serialized message (used by the DDS transport)."""
        assert self.writer is not None
        self.writer.write(topic, t_ns, data)

    def tick(self) -> None:
        """The wall-clock split guard (files split on message time as messages arrive), and
        a write failure reported."""
        poll = getattr(self.writer, "poll", None)
        if poll is not None:
            poll()
        failed = getattr(self.writer, "failed", "")
        if failed and not self.failure:
            self._report_failure(failed)
        if self._min_free and not self.failure:
            self._watch_space()

    def _watch_space(self) -> None:
        """Every split period: the free space against what the next periods will take."""
        assert self.ctx is not None
        now = self.ctx.monotonic_ns()
        if self._next_check_ns is None:
            self._next_check_ns = now + self._check_period_ns
            return
        if now < self._next_check_ns:
            return
        self._next_check_ns = now + self._check_period_ns
        split = self.bytes_in - self._checked_bytes
        self._checked_bytes = self.bytes_in
        free = free_bytes(self.params["bag_path"])
        need = self._min_free + SPLITS_AHEAD * split
        if free < need:
            self._report_failure(
                f"disk nearly full: {free / 1e6:.1f} MB free, {split / 1e6:.2f} MB recorded "
                f"a split period, min_free_mb {self._min_free / 1e6:g}"
            )

    def _report_failure(self, why: str) -> None:
        assert self.ctx is not None
        self.failure = why
        stop = self.params["on_recorder_failure"] == "stop"
        then = "e-stop latched: the rig does not run unrecorded" if stop else "running unrecorded"
        text = f"bag write failed ({why}): {then}"
        self.ctx.log("error", text)
        self._diagnostics.publish(
            m.diagnostic_array(self.ctx.now_ns(), [(m.ERROR, self.NAME, text, {"bag": why})])
        )
        if stop:
            self._estop.publish(m.bool_msg(True))

    def shutdown(self) -> None:
        if self.writer is not None:
            self.writer.close()

    def summary(self) -> dict[str, Any]:
        return {
            "bag_message_counts": self.writer.counts if self.writer else {},
            "recorder_input_age_max_us": self.input_age_max_ns / 1e3,
            "bag_failed": self.failure or getattr(self.writer, "failed", ""),
            "bag_messages_lost": getattr(self.writer, "lost", 0),
            "bag_bytes_in": self.bytes_in,
        }


def main(argv: Sequence[str] | None = None) -> int:
    """``ros2 run hydro_runtime recorder`` / ``recorder`` console script."""
    from .entry import run_node

    return run_node(RecorderNode, argv)
