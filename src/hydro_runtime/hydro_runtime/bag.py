"""rosbag2 bags: a directory with ``metadata.yaml`` and one MCAP file (profile ``ros2``).

The writer uses the ``mcap`` library with small chunks and an explicit flush, and rewrites
``metadata.yaml`` at every flush, so a killed recorder leaves a readable bag holding
everything up to its last flush. Reading goes through ``rosbags`` (an independent reader).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import (
    Qos as RbQos,
)
from rosbags.interfaces import (
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import dump_qos_v9

from .messages import deserialize, msgdef, typestore
from .topics import Qos, Topic

__all__ = ["BagMessage", "BagWriter", "read_bag", "read_custom_data"]

_INF = QosTime(sec=2147483647, nsec=4294967295)


def _qos_profile(q: Qos) -> list[dict[str, Any]]:
    profile = RbQos(
        history=QosHistory.KEEP_LAST,
        depth=q.depth,
        reliability=QosReliability.RELIABLE if q.reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if q.transient_local else QosDurability.VOLATILE,
        deadline=_INF,
        lifespan=_INF,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INF,
        avoid_ros_namespace_conventions=False,
    )
    return dump_qos_v9([profile])


class BagWriter:
    """Write CDR messages of known topics into ``directory`` (created, must not exist)."""

    def __init__(
        self,
        directory: str | Path,
        topics: Sequence[Topic],
        chunk_size: int = 64 * 1024,
        flush_period_s: float = 1.0,
        compression: bool = True,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        self.directory = Path(directory)
        if self.directory.exists():
            raise FileExistsError(f"{self.directory} exists already; not overwriting a bag")
        self.directory.mkdir(parents=True)
        self.mcap_path = self.directory / f"{self.directory.name}_0.mcap"
        self._file = self.mcap_path.open("wb")
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD if compression else CompressionType.NONE,
        )
        self._writer.start(profile="ros2", library="hydro_runtime")
        self._topics: dict[str, Topic] = {}
        self._channels: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._t_min = 2**63 - 1
        self._t_max = 0
        self._flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self.closed = False
        self.custom_data: dict[str, str] = dict(custom_data or {})
        for topic in topics:
            self.add_topic(topic)
        self._write_metadata()

    def add_topic(self, topic: Topic) -> None:
        """Register a channel (schema ``ros2msg``, encoding ``cdr``, per-channel QoS)."""
        if topic.name in self._channels:
            return
        sid = self._schemas.get(topic.msgtype)
        if sid is None:
            sid = self._writer.register_schema(
                topic.msgtype, "ros2msg", msgdef(topic.msgtype).encode()
            )
            self._schemas[topic.msgtype] = sid
        qos_text = yaml.safe_dump(_qos_profile(topic.qos), sort_keys=False)
        self._channels[topic.name] = self._writer.register_channel(
            topic.name, "cdr", sid, {"offered_qos_profiles": qos_text}
        )
        self._topics[topic.name] = topic
        self._counts[topic.name] = 0

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        """Append one serialized message received at ``t_ns``."""
        self._writer.add_message(self._channels[topic], t_ns, data, t_ns)
        self._counts[topic] += 1
        if t_ns < self._t_min:
            self._t_min = t_ns
        if t_ns > self._t_max:
            self._t_max = t_ns
        now = time.monotonic()
        if now - self._last_flush >= self._flush_period_s:
            self.flush(now)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._counts)

    def flush(self, now: float | None = None) -> None:
        """Close the open chunk, write it out and rewrite ``metadata.yaml``."""
        self._writer.flush()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._write_metadata()
        self._last_flush = time.monotonic() if now is None else now

    def close(self) -> None:
        """Finish the MCAP (summary, index) and write the final ``metadata.yaml``."""
        if self.closed:
            return
        self._writer.finish()
        self._file.close()
        self._write_metadata()
        self.closed = True

    def _write_metadata(self) -> None:
        total = sum(self._counts.values())
        start = self._t_min if total else 0
        duration = max(0, self._t_max - start) if total else 0
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.mcap_path.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": _qos_profile(t.qos),
                        "type_description_hash": typestore().hash_rihs01(t.msgtype),
                    },
                    "message_count": self._counts[t.name],
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self.mcap_path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": "jazzy",
        }
        tmp = self.directory / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self.directory / "metadata.yaml")


def read_custom_data(directory: str | Path) -> dict[str, str]:
    """The ``custom_data`` map of a bag's ``metadata.yaml`` (run settings live there)."""
    meta = yaml.safe_load((Path(directory) / "metadata.yaml").read_text())
    return dict(meta["rosbag2_bagfile_information"].get("custom_data") or {})


@dataclass(frozen=True)
class BagMessage:
    """One message read back: topic, type, receive time [ns], raw CDR and decoded object."""

    topic: str
    msgtype: str
    t_ns: int
    data: bytes
    msg: Any


def read_bag(directory: str | Path, topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
    """Every message of a rosbag2 bag in time order, via the ``rosbags`` reader."""
    with Reader(Path(directory)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, t_ns, data in reader.messages(connections=conns):
            raw = bytes(data)
            yield BagMessage(conn.topic, conn.msgtype, t_ns, raw, deserialize(raw, conn.msgtype))
