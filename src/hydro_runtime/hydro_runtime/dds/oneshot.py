"""Publish one message to a running graph over DDS (``hydro estop``): wait for its readers,
write, and stay long enough for reliable delivery."""

from __future__ import annotations

import time
from typing import Any

from cyclonedds._clayer import ddspy_write
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic as DdsTopic

from ..cdr import encoder_for
from ..topics import Topic
from .config import apply_default_config
from .idl import dds_topic_name, idl_type
from .transport import dds_qos

__all__ = ["publish_once"]


def publish_once(
    items: list[tuple[Topic, Any]],
    wait_s: float = 3.0,
    linger_s: float = 0.5,
    domain_id: int = 0,
) -> dict[str, int]:
    """Write each ``(topic, message)`` in order once its writer has matched readers (up to
    ``wait_s``); returns the readers matched per topic (0: nobody listened)."""
    apply_default_config()
    dp = DomainParticipant(domain_id)
    writers = []
    for topic, _ in items:
        dt = DdsTopic(dp, dds_topic_name(topic.name), idl_type(topic.msgtype))
        writers.append(DataWriter(dp, dt, dds_qos(topic.qos, topic.msgtype)))
    end = time.monotonic() + wait_s
    count = [0] * len(items)
    while time.monotonic() < end:
        count = [int(w.get_publication_matched_status().current_count) for w in writers]
        if all(count):
            time.sleep(0.1)  # let the last readers' discovery settle
            break
        time.sleep(0.02)
    for (topic, msg), w in zip(items, writers, strict=True):
        data = encoder_for(topic.msgtype)(msg)
        pad = -len(data) % 4
        ddspy_write(w._ref, data + b"\0" * pad if pad else data)
        time.sleep(0.02)  # in order: the e-stop's new state before the reset
    time.sleep(linger_s)
    return {t.name: n for (t, _), n in zip(items, count, strict=True)}
