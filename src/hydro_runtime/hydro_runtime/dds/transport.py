"""Run one node in its own process over Cyclone DDS, in real time.

Writers send the node's messages as plain CDR (the same bytes the recorder and rosbags
produce) through ``ddspy_write``; readers take raw samples and decode them with rosbags,
so the Python IDL machinery is only used to register types. The loop waits on a WaitSet
until data arrives or the next tick is due; ticks follow absolute deadlines on the
monotonic clock (drift-free); a late tick still runs (ticks catch up), and only a node
more than 100 periods behind skips ahead and counts the ticks it lost.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from typing import Any

from cyclonedds._clayer import ddspy_take, ddspy_write
from cyclonedds.core import (
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic as DdsTopic
from cyclonedds.util import duration

from ..cdr import decoder_for, encoder_for
from ..loop_stats import LoopStats
from ..node import Node
from ..process_policy import apply_process_policy
from ..topics import Qos as RosQos
from ..topics import Topic
from .config import apply_default_config
from .idl import dds_topic_name, idl_type, type_hash

__all__ = ["DdsTransport", "LoopStats", "dds_qos"]

_MASK = SampleState.Any | ViewState.Any | InstanceState.Any
_MAX_CATCH_UP = 100  # periods


def dds_qos(q: RosQos, msgtype: str | None = None) -> Qos:
    """ROS QoS mapped one to one (plus XCDR1 data representation, as rmw_cyclonedds);
    with ``msgtype``, USER_DATA carries ``typehash=RIHS01_...;`` as rmw_cyclonedds puts it
    on every reader and writer since Iron (ros2cli reads it: ``ros2 topic info -v``)."""
    policies = [
        Policy.Reliability.Reliable(duration(milliseconds=100))
        if q.reliable
        else Policy.Reliability.BestEffort,
        Policy.History.KeepLast(q.depth),
        Policy.Durability.TransientLocal if q.transient_local else Policy.Durability.Volatile,
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ]
    if msgtype is not None:
        policies.append(Policy.Userdata(f"typehash={type_hash(msgtype)};".encode()))
    return Qos(*policies)


class _Pub:
    def __init__(self, writer: DataWriter, topic: Topic) -> None:
        self.topic = topic
        self._ref = writer._ref
        self._encode = encoder_for(topic.msgtype)
        self.writer = writer

    def publish(self, msg: Any) -> None:
        data = self._encode(msg)
        pad = -len(data) % 4
        ret = ddspy_write(self._ref, data + b"\0" * pad if pad else data)
        if ret < 0:
            raise RuntimeError(f"DDS write on {self.topic.name} failed ({ret})")


class DdsTransport:
    """One participant, the node's readers and writers, and its real-time loop."""

    def __init__(
        self,
        node: Node,
        domain_id: int = 0,
        remaps: dict[str, str] | None = None,
        node_name: str | None = None,
        namespace: str = "",
    ) -> None:
        apply_default_config()
        # before the participant exists, so that Cyclone's receive threads inherit it
        apply_process_policy(node_name or node.NAME, int(node.params.get("rt_priority", 0)))
        self.node = node
        self.remaps = dict(remaps or {})
        self.dp = DomainParticipant(domain_id)
        self.waitset = WaitSet(self.dp)
        self._topics: dict[str, DdsTopic] = {}
        self._readers: list[tuple[DataReader, Topic, list[Callable[[Any], None]], bool]] = []
        self.writers: list[DataWriter] = []
        self._writer_topics: list[str] = []
        self._conditions: list[ReadCondition] = []
        self._decoders: dict[str, Callable[[bytes], Any]] = {}
        self.stats = LoopStats()
        self.node_name = node_name or node.NAME
        self.namespace = "/" + namespace.strip("/")
        self._stop = False
        self._in_tick = False
        self._tick_time_ns = 0
        node.attach(self)
        node.announce(f"{self.namespace.rstrip('/')}/{self.node_name}")
        self._announce()

    def _announce(self) -> None:
        """Publish ``ros_discovery_info`` (rmw_dds_common), so ``ros2 node list`` and the
        graph tools see this node with its readers and writers."""
        info_t = idl_type("rmw_dds_common/msg/ParticipantEntitiesInfo")
        node_t = idl_type("rmw_dds_common/msg/NodeEntitiesInfo")
        gid_t = idl_type("rmw_dds_common/msg/Gid")

        def gid(entity: Any) -> Any:
            return gid_t(data=list(entity.guid.bytes))

        topic = DdsTopic(self.dp, "ros_discovery_info", info_t)
        qos = dds_qos(RosQos(True, 1, True), "rmw_dds_common/msg/ParticipantEntitiesInfo")
        self._discovery = DataWriter(self.dp, topic, qos)
        self._discovery.write(
            info_t(
                gid=gid(self.dp),
                node_entities_info_seq=[
                    node_t(
                        node_namespace=self.namespace,
                        node_name=self.node_name,
                        reader_gid_seq=[gid(r) for r, *_ in self._readers],
                        writer_gid_seq=[gid(w) for w in self.writers],
                    )
                ],
            )
        )

    # --- Context ------------------------------------------------------------------------
    def now_ns(self) -> int:
        """System time; during a tick, the tick's scheduled time (evenly spaced stamps)."""
        return self._tick_time_ns if self._in_tick else time.time_ns()

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()

    def log(self, level: str, text: str) -> None:
        print(f"[{level}] [{self.node.NAME}] {text}", flush=True)

    def _name(self, topic: Topic) -> str:
        return dds_topic_name(self.remaps.get(topic.name, topic.name))

    def _topic(self, topic: Topic) -> DdsTopic:
        name = self._name(topic)
        if name not in self._topics:
            self._topics[name] = DdsTopic(self.dp, name, idl_type(topic.msgtype))
        return self._topics[name]

    def publisher(self, topic: Topic) -> _Pub:
        w = DataWriter(self.dp, self._topic(topic), dds_qos(topic.qos, topic.msgtype))
        self.writers.append(w)
        self._writer_topics.append(topic.name)
        return _Pub(w, topic)

    def subscribe(self, topic: Topic, callback: Callable[[Any], None], wake: bool = True) -> None:
        self._add_reader(topic, callback, raw=False, wake=wake)

    def subscribe_raw(
        self,
        topic: Topic,
        callback: Callable[[bytes, int], None],
        wake: bool = True,
        depth: int | None = None,
        best_effort: bool = False,
    ) -> None:
        """Deliver ``(cdr_bytes, receive_time_ns)`` without decoding (recorder, viewer).

        ``depth`` overrides the reader's history depth (not an RxO policy): a recorder
        that may stall on disk keeps a deeper queue. ``best_effort``: a best-effort reader
        (an observer: the writers never resend to it); latched topics stay reliable.
        """
        self._add_reader(topic, callback, raw=True, wake=wake, depth=depth,
                         best_effort=best_effort)  # fmt: skip

    def _add_reader(
        self,
        topic: Topic,
        callback: Callable[..., None],
        raw: bool,
        wake: bool,
        depth: int | None = None,
        best_effort: bool = False,
    ) -> None:
        qos = topic.qos.for_reader(depth, best_effort)
        r = DataReader(self.dp, self._topic(topic), dds_qos(qos, topic.msgtype))
        self._decoders[topic.msgtype] = decoder_for(topic.msgtype)
        if wake:
            self._conditions.append(ReadCondition(r, _MASK))
            self.waitset.attach(self._conditions[-1])
        self._readers.append((r, topic, [callback], raw))

    # --- running ------------------------------------------------------------------------
    def matched(self) -> dict[str, int]:
        """Matched peers per endpoint: ``w:/topic`` (readers seen), ``r:/topic`` (writers)."""
        # the matched-status counts, not get_matched_*(): those size a buffer, then fill it
        # in a second call, and raise IndexError when a peer matches in between
        out = {
            f"w:{t}": int(w.get_publication_matched_status().current_count)
            for t, w in zip(self._writer_topics, self.writers, strict=True)
        }
        out.update(
            {
                f"r:{t.name}": int(r.get_subscription_matched_status().current_count)
                for r, t, *_ in self._readers
            }
        )
        return out

    def wait_for_peers(self, wanted: dict[str, int], timeout_s: float) -> bool:
        """Block until each endpoint in ``wanted`` (``w:/topic`` or ``r:/topic``) has as
        many matched peers as asked."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            have = self.matched()
            if all(have.get(k, 0) >= n for k, n in wanted.items()):
                return True
            time.sleep(0.005)
        return False

    def _drain(self) -> int:
        n = 0
        decoders = self._decoders
        for reader, topic, callbacks, raw in self._readers:
            samples = ddspy_take(reader._ref, _MASK, 64)
            if isinstance(samples, int):
                continue
            for data, info in samples:
                if not info.valid_data:
                    continue
                n += 1
                if raw:
                    now = time.time_ns()
                    for cb in callbacks:
                        cb(data, now)
                else:
                    msg = decoders[topic.msgtype](data)
                    for cb in callbacks:
                        cb(msg)
        return n

    def stop(self, *_: Any) -> None:
        """Ask the loop to finish (signal handler)."""
        self._stop = True

    def spin(self, duration_s: float | None = None) -> None:
        """Tick at ``rate_hz`` until stopped (SIGINT/SIGTERM) or ``duration_s`` elapsed."""
        signal.signal(signal.SIGTERM, self.stop)
        signal.signal(signal.SIGINT, self.stop)
        period = self.node.period_ns * self.node.TICK_DIVIDER
        start = time.monotonic_ns()
        epoch = time.time_ns() - start  # system time of a monotonic instant
        end = start + round(duration_s * 1e9) if duration_s else None
        deadline = start
        tick = self.node.tick
        stats = self.stats
        try:
            while not self._stop:
                now = time.monotonic_ns()
                if now >= deadline:
                    late = now - deadline
                    if late > _MAX_CATCH_UP * period:
                        # hopelessly behind (suspended?): skip ahead, count what was lost
                        skipped = late // period
                        stats.skipped += int(skipped)
                        deadline += skipped * period
                    # a tick less than _MAX_CATCH_UP periods late still runs: time-driven
                    # nodes (the plant) keep exactly rate x duration samples
                    stats.jitter.add(now - deadline)
                    self._tick_time_ns = epoch + deadline
                    self._in_tick = True
                    try:
                        tick()
                    finally:
                        self._in_tick = False
                    stats.ticks += 1
                    deadline += period
                    if end is not None and now >= end:
                        break
                    self._drain()
                    continue
                wait = deadline - now
                if wait > 50_000:
                    if self._conditions:
                        self.waitset.wait(duration(microseconds=(wait - 30_000) // 1000))
                    else:  # nothing wakes this node: sleep to the tick
                        time.sleep((wait - 30_000) / 1e9)
                self._drain()
        finally:
            try:
                self.node.publish_stats(self.stats.summary())
                self._drain()
                time.sleep(0.05)  # reliable delivery to the recorder before the writer goes
            finally:
                self.node.shutdown()
