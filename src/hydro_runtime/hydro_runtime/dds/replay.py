"""Republish a bag's topics over DDS with their recorded timing (like ``ros2 bag play``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

from cyclonedds._clayer import ddspy_write
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic as DdsTopic
from rosbags.rosbag2 import Reader

from ..topics import TOPICS, Qos, Topic
from .config import apply_default_config
from .idl import dds_topic_name, idl_type
from .transport import dds_qos

__all__ = ["replay"]


def replay(
    bag: str | Path,
    rate: float = 1.0,
    topics: Sequence[str] | None = None,
    wait_for_readers_s: float = 0.0,
    progress: Callable[[float], None] | None = None,
    domain_id: int = 0,
) -> int:
    """Publish every message of ``bag`` (or of ``topics``); returns how many were sent.

    ``rate`` scales time (2.0 plays twice as fast). With ``wait_for_readers_s``, each
    writer first waits up to that long for a matching reader.
    """
    if rate <= 0:
        raise ValueError(f"rate must be positive, got {rate}")
    apply_default_config()
    known = {t.name: t for t in TOPICS}
    dp = DomainParticipant(domain_id)
    sent = 0
    with Reader(Path(bag)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        if not conns:
            raise ValueError(f"{bag}: none of the topics {topics} is in the bag")
        writers = {}
        for c in conns:
            topic = known.get(c.topic, Topic(c.topic, c.msgtype, Qos()))
            dt = DdsTopic(dp, dds_topic_name(c.topic), idl_type(c.msgtype))
            writers[c.id] = DataWriter(dp, dt, dds_qos(topic.qos, c.msgtype))
        end = time.monotonic() + wait_for_readers_s
        while (
            wait_for_readers_s
            and time.monotonic() < end
            and not all(w.get_publication_matched_status().current_count for w in writers.values())
        ):
            time.sleep(0.01)
        total = sum(c.msgcount for c in conns) or 1
        t_bag0: int | None = None
        t_wall0 = time.monotonic_ns()
        for conn, t_ns, data in reader.messages(connections=conns):
            if t_bag0 is None:
                t_bag0 = t_ns
            due = t_wall0 + (t_ns - t_bag0) / rate
            wait = due - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait / 1e9)
            raw = bytes(data)
            pad = -len(raw) % 4
            ddspy_write(writers[conn.id]._ref, raw + b"\0" * pad if pad else raw)
            sent += 1
            if progress is not None and sent % 500 == 0:
                progress(sent / total)
    return sent
