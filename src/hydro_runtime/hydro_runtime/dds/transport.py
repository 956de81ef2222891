"""Run nodes in one process over Cyclone DDS, in real time: one node, or a container of several.

Writers send the nodes' messages as plain CDR (the same bytes the recorder and rosbags
produce) through ``ddspy_write``; readers take raw samples and decode them with rosbags,
so the Python IDL machinery is only used to register types. The loop waits on a WaitSet
until data arrives or the next tick is due; ticks follow absolute deadlines on the
monotonic clock (drift-free); a late tick still runs (ticks catch up), and only a node
more than 100 periods behind skips ahead and counts the ticks it lost.

A container (several nodes, one participant, one loop, as ROS 2 composition) delivers a
message between its own nodes in the process (intra-process: the message object, no CDR, no
DDS), queued and handed over right after the publishing tick or callback returns; every
message still goes out on DDS for the recorder, the viewer and ros2cli. The readers ignore
the participant's own writers, so an external writer of the same topic (``hydro estop``)
still reaches a node and nothing arrives twice.
"""

from __future__ import annotations

import gc
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from cyclonedds._clayer import ddspy_take, ddspy_write
from cyclonedds.core import (
    GuardCondition,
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

from ..cdr import delivering, encoder_for
from ..loop_stats import LoopStats
from ..messages import parameter_event
from ..node import Node, linger
from ..parameter_services import serve_parameters
from ..process_policy import apply_process_policy, process_settings
from ..services import Service
from ..supervision import ParentWatch
from ..topics import PARAMETER_EVENTS, Topic
from ..topics import Qos as RosQos
from .config import apply_default_config, participant
from .idl import dds_topic_name, idl_type, type_hash
from .services import ServiceServer

__all__ = [
    "DdsTransport",
    "LoopStats",
    "Member",
    "dds_qos",
    "dds_reader",
    "dds_writer",
    "write_cdr",
]

_MASK = SampleState.Any | ViewState.Any | InstanceState.Any
_MAX_CATCH_UP = 100  # periods
#: the nodes' services are polled this often [ns] (rclpy's transport: the same)
SERVICE_POLL_NS = 20_000_000
_IGNORE_LOCAL = Policy.IgnoreLocal.Participant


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


def dds_writer(dp: DomainParticipant, topic: Topic) -> DataWriter:
    """A writer of ``topic`` on ``dp`` with its ROS QoS (one-shot tools, replay)."""
    t = DdsTopic(dp, dds_topic_name(topic.name), idl_type(topic.msgtype))
    return DataWriter(dp, t, dds_qos(topic.qos, topic.msgtype))


def dds_reader(dp: DomainParticipant, topic: Topic) -> DataReader:
    """A reader of ``topic`` on ``dp`` with its ROS QoS, taking IDL samples."""
    t = DdsTopic(dp, dds_topic_name(topic.name), idl_type(topic.msgtype))
    return DataReader(dp, t, dds_qos(topic.qos, topic.msgtype))


def write_cdr(writer: DataWriter, data: bytes) -> int:
    """Write one serialized sample, padded to DDS's 4-byte alignment; the DDS return code."""
    pad = -len(data) % 4
    return int(ddspy_write(writer._ref, data + b"\0" * pad if pad else data))


#: the in-process subscribers of one topic name: each is called with the message object
_LocalSubs = list[Callable[[Any], None]]


class _Pub:
    def __init__(self, transport: DdsTransport, writer: DataWriter, topic: Topic,
                 local: _LocalSubs) -> None:  # fmt: skip
        self.topic = topic
        self._ref = writer._ref
        self._encode = encoder_for(topic.msgtype)
        self._local = local
        self._transport = transport
        self.writer = writer

    def publish(self, msg: Any) -> None:
        """Queue ``msg`` for the process's own subscribers and for DDS: both go out once the
        publishing tick or callback has returned, the process's own first. Off the loop's
        thread (the CAN driver's receive thread) a message nobody in the process reads is
        written to DDS at once; one with local subscribers wakes the loop, which hands it
        to them first and writes it after."""
        t = self._transport
        on_loop = threading.get_ident() == t._loop_thread
        if not (on_loop or self._local):
            self.write(msg)
            return
        if self._local:
            t._pending.append((self._local, msg))
        t._outbox.append((self, msg))
        if not on_loop:
            t._wake()

    def write(self, msg: Any) -> None:
        """Encode and write ``msg`` on DDS now."""
        data = self._encode(msg)  # as write_cdr, with the writer's handle kept: the hot path
        pad = -len(data) % 4
        ret = ddspy_write(self._ref, data + b"\0" * pad if pad else data)
        if ret < 0:
            raise RuntimeError(f"DDS write on {self.topic.name} failed ({ret})")


class Member:
    """One node of the process: the :class:`~hydro_runtime.node.Context` it is handed (its
    clock, publishers and subscriptions, all on the shared participant) and its tick schedule."""

    #: the node's topics are on a network (:func:`~hydro_runtime.dds.config.network_exposure`
    #: says whether it reaches beyond this machine)
    on_network = True

    def __init__(self, transport: DdsTransport, node: Node, name: str) -> None:
        self.transport = transport
        self.node = node
        self.name = name
        self.stats = LoopStats()
        self.period_ns = node.period_ns * node.TICK_DIVIDER
        self.deadline_ns = 0
        self.tick_time_ns = 0
        self.in_tick = False
        self.readers: list[DataReader] = []
        self.writers: list[DataWriter] = []

    # --- Context ------------------------------------------------------------------------
    def now_ns(self) -> int:
        """System time; during this node's tick, the tick's scheduled time (evenly spaced
        stamps)."""
        return self.tick_time_ns if self.in_tick else time.time_ns()

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()

    def log(self, level: str, text: str) -> None:
        print(f"[{level}] [{self.node.NAME}] {text}", flush=True)

    def publisher(self, topic: Topic) -> _Pub:
        pub = self.transport._publisher(topic)
        self.writers.append(pub.writer)
        return pub

    def subscribe(
        self,
        topic: Topic,
        callback: Callable[[Any], None],
        wake: bool = True,
        on_malformed: Callable[[Exception], None] | None = None,
        max_age_s: float | None = None,
    ) -> None:
        bad = self.stats.malformed_handler(topic.name, self.log, on_malformed)
        too_old = None
        if max_age_s is not None:
            counts = self.stats.too_old

            def too_old(n: int, name: str = topic.name) -> None:
                counts[name] = counts.get(name, 0) + n

        self.readers.append(
            self.transport._add_reader(
                topic, callback, raw=False, wake=wake, on_malformed=bad,
                max_age_ns=None if max_age_s is None else round(max_age_s * 1e9),
                on_too_old=too_old,
            )
        )  # fmt: skip

    def service(self, service: Service, handler: Callable[[Any], Any]) -> None:
        server = self.transport._add_service(self.name, service, handler, self.log)
        self.readers.append(server.reader)
        self.writers.append(server.writer)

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
        r = self.transport._add_reader(topic, callback, raw=True, wake=wake, depth=depth,
                                       best_effort=best_effort)  # fmt: skip
        self.readers.append(r)

    # --- loop ---------------------------------------------------------------------------
    def run_tick(self, now: int, epoch: int) -> None:
        """Run the tick due at :attr:`deadline_ns` (``now``: the monotonic time)."""
        late = now - self.deadline_ns
        self.stats.late(late)
        if late > _MAX_CATCH_UP * self.period_ns:
            # hopelessly behind (suspended?): skip ahead, count what was lost
            skipped = late // self.period_ns
            self.stats.skipped += int(skipped)
            self.deadline_ns += skipped * self.period_ns
        # a tick less than _MAX_CATCH_UP periods late still runs: time-driven nodes (the
        # plant) keep exactly rate x duration samples
        self.stats.jitter.add(now - self.deadline_ns)
        self.tick_time_ns = epoch + self.deadline_ns
        self.in_tick = True
        try:
            self.node.tick()
        finally:
            self.in_tick = False
        self.stats.ticks += 1
        self.deadline_ns += self.period_ns


class DdsTransport:
    """One participant, the nodes' readers and writers, and one real-time loop.

    ``nodes``: one node (then ``node_name`` may rename it) or several (a container; each
    keeps its ``NAME``). The first node with the earliest deadline ticks first: list the
    valve side (the clock) first.
    """

    def __init__(
        self,
        nodes: Node | Sequence[Node],
        domain_id: int = 0,
        remaps: dict[str, str] | None = None,
        node_name: str | None = None,
        namespace: str = "",
        process_name: str | None = None,
    ) -> None:
        nodes = [nodes] if isinstance(nodes, Node) else list(nodes)
        if not nodes:
            raise ValueError("a transport needs at least one node")
        if node_name is not None and len(nodes) > 1:
            raise ValueError("node_name renames a single node; a container keeps the NAMEs")
        names = [node_name] if node_name else [n.NAME for n in nodes]
        if len(set(names)) != len(names):
            raise ValueError(f"node names in one process must differ: {names}")
        apply_default_config()
        # before the participant exists, so that Cyclone's receive threads inherit it
        apply_process_policy(process_name or names[0], *process_settings(n.params for n in nodes))
        self.remaps = dict(remaps or {})
        self.dp = participant(domain_id)
        self.waitset = WaitSet(self.dp)
        self._wakeup = GuardCondition(self.dp)  # a message posted from another thread
        self.waitset.attach(self._wakeup)
        self._topics: dict[str, DdsTopic] = {}
        #: (reader, topic, deliver, raw, max_age_ns, on_too_old) of every subscription
        self._readers: list[tuple[Any, ...]] = []
        self.writers: list[DataWriter] = []
        self._writer_topics: list[str] = []
        self._conditions: list[ReadCondition] = []
        self._services: list[ServiceServer] = []  # the nodes' services
        self._services_due = 0
        self._local: dict[str, _LocalSubs] = {}
        self._pending: deque[tuple[_LocalSubs, Any]] = deque()  # to local subscribers
        self._outbox: deque[tuple[_Pub, Any]] = deque()  # to DDS
        self._loop_thread = threading.get_ident()
        self._woken = False
        self.namespace = "/" + namespace.strip("/")
        self._stop = False
        self.members = [Member(self, n, name) for n, name in zip(nodes, names, strict=True)]
        prefix = self.namespace.rstrip("/")
        for mb in self.members:
            mb.node.attach(mb)
            # ros2 param, and its changes on /parameter_events, as on rclpy
            serve_parameters(mb.service, mb.node, self._parameter_events(mb, f"{prefix}/{mb.name}"))
        for mb in self.members:
            mb.node.announce(f"{prefix}/{mb.name}")
        self._flush()
        self._announce()

    @staticmethod
    def _parameter_events(mb: Member, fqn: str) -> Callable[[dict[str, Any]], None]:
        """What publishes a member's parameter changes on ``/parameter_events``."""
        pub = mb.publisher(PARAMETER_EVENTS)
        return lambda values: pub.publish(parameter_event(mb.now_ns(), fqn, values, True))

    @property
    def node(self) -> Node:
        """The first (or only) node."""
        return self.members[0].node

    @property
    def stats(self) -> LoopStats:
        """The first (or only) node's loop figures."""
        return self.members[0].stats

    def _announce(self) -> None:
        """Publish ``ros_discovery_info`` (rmw_dds_common), so ``ros2 node list`` and the
        graph tools see the process's nodes with their readers and writers."""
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
                        node_name=mb.name,
                        reader_gid_seq=[gid(r) for r in mb.readers],
                        writer_gid_seq=[gid(w) for w in mb.writers],
                    )
                    for mb in self.members
                ],
            )
        )

    # --- endpoints ----------------------------------------------------------------------
    def _name(self, topic: Topic) -> str:
        return dds_topic_name(self.remaps.get(topic.name, topic.name))

    def _topic(self, topic: Topic) -> DdsTopic:
        name = self._name(topic)
        if name not in self._topics:
            self._topics[name] = DdsTopic(self.dp, name, idl_type(topic.msgtype))
        return self._topics[name]

    def _publisher(self, topic: Topic) -> _Pub:
        w = DataWriter(self.dp, self._topic(topic), dds_qos(topic.qos, topic.msgtype))
        self.writers.append(w)
        self._writer_topics.append(topic.name)
        return _Pub(self, w, topic, self._local.setdefault(self._name(topic), []))

    def _add_reader(
        self,
        topic: Topic,
        callback: Callable[..., None],
        raw: bool,
        wake: bool,
        depth: int | None = None,
        best_effort: bool = False,
        on_malformed: Callable[[Exception], None] | None = None,
        max_age_ns: int | None = None,
        on_too_old: Callable[[int], None] | None = None,
    ) -> DataReader:
        qos = dds_qos(topic.qos.for_reader(depth, best_effort), topic.msgtype)
        r = DataReader(self.dp, self._topic(topic), Qos(*qos, _IGNORE_LOCAL))
        if raw:  # a raw reader forwards the bytes: nothing to decode
            deliver = callback
        else:
            deliver = delivering(topic.msgtype, callback, on_malformed or (lambda exc: None))
        if wake:
            self._conditions.append(ReadCondition(r, _MASK))
            self.waitset.attach(self._conditions[-1])
        self._readers.append((r, topic, deliver, raw, max_age_ns, on_too_old))
        local = self._local.setdefault(self._name(topic), [])
        if raw:  # an in-process observer of the topic (the recorder's own parameters)
            encode = encoder_for(topic.msgtype)
            local.append(lambda msg: callback(encode(msg), time.time_ns()))
        else:
            local.append(callback)
        return r

    def _add_service(
        self,
        node_name: str,
        service: Service,
        handler: Callable[[Any], Any],
        log: Callable[[str, str], None],
    ) -> ServiceServer:
        full_name = f"{self.namespace.rstrip('/')}/{node_name}/{service.name}"
        server = ServiceServer(self.dp, full_name, service, handler, log)
        self._services.append(server)  # polled, not waited on (_serve)
        return server

    def _serve(self) -> None:
        """Every :data:`SERVICE_POLL_NS`: the services' requests (a poll of each reader costs
        microseconds; every wake of a 1 kHz loop would pay it for requests that come
        seldom)."""
        now = time.monotonic_ns()
        if now < self._services_due:
            return
        self._services_due = now + SERVICE_POLL_NS
        for server in self._services:
            if server.take(_MASK):
                self._flush()  # what a handler published

    def _wake(self) -> None:
        """A message was published off the loop's thread (the CAN driver's receive thread):
        wake the loop to hand it over."""
        self._woken = True
        self._wakeup.set(True)

    def _flush(self) -> None:
        """Hand the queued messages over: to the process's own subscribers first, in
        publication order, then to DDS. Local delivery first keeps DDS writes off the
        sensor-to-command path."""
        pending, outbox = self._pending, self._outbox
        while pending or outbox:
            while pending:
                self._deliver(*pending.popleft())
            if outbox:
                pub, msg = outbox.popleft()
                pub.write(msg)

    def _deliver(self, subs: _LocalSubs, msg: Any) -> None:
        """``msg`` to each local subscriber; what a callback publishes is handed over before
        the next subscriber's turn (the servo's command reaches the plant before the balancer
        computes from the same sample), never into a callback that is still running."""
        pending = self._pending
        for cb in subs:
            n = len(pending)
            cb(msg)
            if len(pending) > n:
                new = [pending.pop() for _ in range(len(pending) - n)]
                for item in reversed(new):
                    self._deliver(*item)

    # --- running ------------------------------------------------------------------------
    def matched(self) -> dict[str, int]:
        """Matched peers per endpoint: ``w:/topic`` (readers seen), ``r:/topic`` (writers);
        other processes only (the process's own nodes are served in the process)."""
        # the matched-status counts, not get_matched_*(): those size a buffer, then fill it
        # in a second call, and raise IndexError when a peer matches in between
        out = {
            f"w:{t}": int(w.get_publication_matched_status().current_count)
            for t, w in zip(self._writer_topics, self.writers, strict=True)
        }
        for r, t, *_ in self._readers:
            n = int(r.get_subscription_matched_status().current_count)
            out[f"r:{t.name}"] = max(n, out.get(f"r:{t.name}", 0))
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
        for reader, _topic, deliver, raw, max_age_ns, on_too_old in self._readers:
            samples = ddspy_take(reader._ref, _MASK, 64)
            if isinstance(samples, int):
                continue
            oldest = None if max_age_ns is None else time.time_ns() - max_age_ns
            dropped = 0
            for data, info in samples:
                if not info.valid_data:
                    continue
                n += 1
                if oldest is not None and info.source_timestamp < oldest:
                    dropped += 1  # a backlog: not worth decoding
                    continue
                if raw:
                    deliver(data, time.time_ns())
                else:
                    deliver(data)
                self._flush()
            if dropped and on_too_old is not None:
                on_too_old(dropped)
        self._serve()
        self._flush()  # what another thread published meanwhile
        return n

    def _take_or_wait(self) -> int:
        """What :meth:`_drain` took; with nothing there, a short wait first."""
        n = self._drain()
        if not n:
            time.sleep(0.005)
        return n

    def stop(self, *_: Any) -> None:
        """Ask the loop to finish (signal handler)."""
        self._stop = True

    def settle(self) -> None:
        """What exists now (modules, types, parameters) lives as long as the process: out
        of the collector's sight, a full collection no longer walks it (docs/realtime.md).
        Before the peers wait (the full collection takes tens of ms); :meth:`spin` freezes
        again what came since."""
        gc.collect()
        gc.freeze()

    def spin(self, duration_s: float | None = None) -> None:
        """Tick every node at its rate until stopped (SIGINT/SIGTERM) or ``duration_s``
        elapsed."""
        signal.signal(signal.SIGTERM, self.stop)
        signal.signal(signal.SIGINT, self.stop)
        self._loop_thread = threading.get_ident()
        members = self.members
        self.settle()
        start = time.monotonic_ns()
        epoch = time.time_ns() - start  # system time of a monotonic instant
        end = start + round(duration_s * 1e9) if duration_s else None
        held = end is not None and not all(mb.node.clock_started() for mb in members)
        for mb in members:
            mb.deadline_ns = start
        wakeup = self._wakeup
        parent = ParentWatch()
        try:
            while not self._stop:
                now = time.monotonic_ns()
                if parent.gone(now):
                    parent.orphaned(members[0].name)
                    break
                due = members[0]
                for mb in members:
                    if mb.deadline_ns < due.deadline_ns:
                        due = mb
                if now >= due.deadline_ns:
                    scheduled = due.deadline_ns
                    due.run_tick(now, epoch)
                    self._flush()
                    if held and all(mb.node.clock_started() for mb in members):
                        # the run starts with this tick: its duration on the schedule (as
                        # an unheld run's from its first deadline) and its figures from here
                        held = False
                        end = scheduled + round(duration_s * 1e9)  # type: ignore[operator]
                        for mb in members:
                            mb.stats.restart()
                    elif end is not None and not held and min(m.deadline_ns for m in members) > end:
                        break  # every member ran every tick due up to the end (a backlog too)
                    self._drain()
                    continue
                wait = due.deadline_ns - now
                if wait > 50_000:
                    self.waitset.wait(duration(microseconds=(wait - 30_000) // 1000))
                    if self._woken:
                        self._woken = False
                        wakeup.take()
                self._drain()
        finally:
            try:
                for mb in members:
                    mb.node.publish_stats(mb.stats.summary())
                self._drain()
                linger(self._take_or_wait, max(mb.node.LINGER_S for mb in members))
                time.sleep(0.05)  # reliable delivery to the recorder before the writer goes
            finally:
                gc.unfreeze()
                for mb in members:
                    mb.node.shutdown()
