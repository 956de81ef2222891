"""rosbag2 bags: a directory with ``metadata.yaml`` and one MCAP file (profile ``ros2``).

The writer uses the ``mcap`` library with small chunks and splits the bag into one finished
MCAP file per ``split_period_s``, listing only finished files in ``metadata.yaml``: a killed
recorder leaves a readable bag holding everything but its last split period. Reading goes
through ``rosbags`` (an independent reader).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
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
from rosbags.rosbag2.metadata import dump_qos_v9

from .messages import deserialize, msgdef, typestore
from .topics import Qos, Topic
from .version import HYDRO_VERSION, VERSION_KEY

__all__ = [
    "BackgroundBagWriter",
    "BagMessage",
    "BagWriter",
    "DamagedBagError",
    "DamagedFile",
    "ThreadedBagWriter",
    "bag_files",
    "read_bag",
    "read_custom_data",
]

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


@dataclass(eq=False, slots=True)
class _File:
    """One MCAP file of a bag and what it holds (small: a long run lists thousands)."""

    name: str
    count: int = 0
    t_min: int = 2**63 - 1
    t_max: int = 0
    rendered: tuple[str, str] | None = None  # its metadata.yaml entries, once finished


def _indent(text: str) -> str:
    return "".join(f"  {line}\n" for line in text.splitlines())


class BagWriter:
    """Write CDR messages of known topics into ``directory`` (created, must not exist).

    The bag is split into MCAP files of ``split_period_s``, as ``ros2 bag record
    --max-bag-duration`` does: on the messages' time (a lockstep run at 15x real time still
    gets one file per simulated second), with a wall-clock guard checked on every message and
    by :meth:`poll` (a stalled or slow topic does not keep a file open). Each file is
    finished (summary, footer) before the next one starts and only finished files are listed
    in ``metadata.yaml`` (written atomically), so a killed recorder leaves a valid bag holding
    all but the last split period.
    """

    def __init__(
        self,
        directory: str | Path,
        topics: Sequence[Topic],
        chunk_size: int = 64 * 1024,
        split_period_s: float = 1.0,
        compression: bool = True,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        self.directory = Path(directory)
        if self.directory.exists():
            raise FileExistsError(f"{self.directory} exists already; not overwriting a bag")
        self.directory.mkdir(parents=True)
        self._chunk_size = chunk_size
        self._compression = CompressionType.ZSTD if compression else CompressionType.NONE
        self._split_s = split_period_s
        self._split_ns = round(split_period_s * 1e9)
        self._topics: dict[str, Topic] = {t.name: t for t in topics}
        self._counts: dict[str, int] = dict.fromkeys(self._topics, 0)
        self._topic_meta = {
            t.name: {
                "name": t.name,
                "type": t.msgtype,
                "serialization_format": "cdr",
                "offered_qos_profiles": _qos_profile(t.qos),
                "type_description_hash": typestore().hash_rihs01(t.msgtype),
            }
            for t in topics
        }
        self._done: list[_File] = []
        self.custom_data: dict[str, str] = {VERSION_KEY: HYDRO_VERSION, **(custom_data or {})}
        self.closed = False
        self.failed = ""  # why writing stopped (a disk full, an I/O error); "" while it works
        self.lost = 0  # messages given to write() after that
        self._open_file()
        self._write_metadata()

    def _open_file(self) -> None:
        path = self.directory / f"{self.directory.name}_{len(self._done)}.mcap"
        self._cur = _File(path.name)
        self._fh = path.open("wb")
        self._writer = Writer(self._fh, chunk_size=self._chunk_size, compression=self._compression)
        self._writer.start(profile="ros2", library="hydro_runtime")
        self._channels: dict[str, int] = {}
        schemas: dict[str, int] = {}
        for topic in self._topics.values():
            sid = schemas.get(topic.msgtype)
            if sid is None:
                sid = self._writer.register_schema(
                    topic.msgtype, "ros2msg", msgdef(topic.msgtype).encode()
                )
                schemas[topic.msgtype] = sid
            qos_text = _dump(_qos_profile(topic.qos))
            self._channels[topic.name] = self._writer.register_channel(
                topic.name, "cdr", sid, {"offered_qos_profiles": qos_text}
            )
        self._opened = time.monotonic()
        self._t_first: int | None = None  # message time of the file's first message

    def _finish_file(self) -> None:
        # flushed to the OS: a killed process loses nothing of it (no fsync, which would
        # stall the recorder for milliseconds; only a machine crash could lose it)
        self._writer.finish()
        self._fh.close()
        self._cur.rendered = self._file_yaml(self._cur)
        self._done.append(self._cur)

    def _fail(self, exc: OSError) -> None:
        """Writing failed: the files finished before stand (``metadata.yaml`` lists them),
        the current one is abandoned; its messages and every later one count as lost."""
        self.failed = f"{exc.strerror or exc} writing {self._cur.name}"
        self.lost += self._cur.count  # the abandoned file's messages are not in the bag
        with contextlib.suppress(OSError):
            self._fh.close()

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        """Append one serialized message received at ``t_ns`` (a message a split period
        after the file's first one, or the wall-clock guard, starts the next file). After a
        write error (:attr:`failed`) messages are counted in :attr:`lost`, never raised."""
        if self.failed:
            self.lost += 1
            return
        try:
            self._write(topic, t_ns, data)
        except OSError as exc:
            self._fail(exc)
            self.lost += 1

    def _write(self, topic: str, t_ns: int, data: bytes) -> None:
        if self._t_first is not None and (
            t_ns - self._t_first >= self._split_ns or self._wall_due()
        ):
            self.split()
        self._writer.add_message(self._channels[topic], t_ns, data, t_ns)
        self._counts[topic] += 1
        cur = self._cur
        cur.count += 1
        if t_ns < cur.t_min:
            cur.t_min = t_ns
        if t_ns > cur.t_max:
            cur.t_max = t_ns
        if self._t_first is None:
            self._t_first = t_ns

    def _wall_due(self) -> bool:
        return time.monotonic() - self._opened >= self._split_s

    def poll(self) -> None:
        """Split now if the current file holds messages and has been open ``split_period_s``
        of wall-clock time (call it periodically when messages may stop)."""
        if self._cur.count and self._wall_due() and not self.failed:
            try:
                self.split()
            except OSError as exc:
                self._fail(exc)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._counts)

    def split(self) -> None:
        """Finish the current file, list it in ``metadata.yaml`` and start the next one."""
        self._finish_file()
        self._write_metadata()
        self._open_file()

    def close(self) -> None:
        """Finish the last file and write the final ``metadata.yaml``."""
        if self.closed:
            return
        self.closed = True
        if self.failed:  # metadata.yaml lists the files finished before the failure
            return
        self._finish_file()
        if self._done[-1].count == 0 and len(self._done) > 1:
            (self.directory / self._done.pop().name).unlink()
        self._write_metadata()

    def _write_metadata(self) -> None:
        """Write ``metadata.yaml`` atomically, listing every finished file.

        Each finished file's two list entries are rendered once (:meth:`_file_yaml`) and
        spliced in: a split costs one YAML dump of the fixed part and a join, not a dump of a
        list that grows by one file per split period (which grew the recorder's memory
        high-water mark and CPU with the run's length).
        """
        files = [f for f in self._done if f.count or len(self._done) == 1]
        start = min((f.t_min for f in files if f.count), default=0)
        end = max((f.t_max for f in files if f.count), default=0)
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f.count for f in files),
            "topics_with_message_count": [
                # metadata is written only when every message is in a listed file
                {"topic_metadata": meta, "message_count": self._counts[name]}
                for name, meta in self._topic_meta.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": "jazzy",
        }
        head = _dump({"rosbag2_bagfile_information": info})
        rendered = [f.rendered for f in files if f.rendered is not None]  # finished: all
        text = "".join(
            [
                head,
                "  relative_file_paths:\n" if files else "  relative_file_paths: []\n",
                *(r[0] for r in rendered),
                "  files:\n" if files else "  files: []\n",
                *(r[1] for r in rendered),
            ]
        )
        tmp = self.directory / "metadata.yaml.tmp"
        tmp.write_text(text)
        tmp.replace(self.directory / "metadata.yaml")

    @staticmethod
    def _file_yaml(f: _File) -> tuple[str, str]:
        """``f``'s entries of ``relative_file_paths`` and ``files``, indented for the splice
        (rendered once, when the file is finished: its figures no longer change)."""
        entry = {
            "path": f.name,
            "starting_time": {"nanoseconds_since_epoch": f.t_min if f.count else 0},
            "duration": {"nanoseconds": max(0, f.t_max - f.t_min) if f.count else 0},
            "message_count": f.count,
        }
        return (
            _indent(_dump([f.name])),
            _indent(_dump([entry])),
        )


#: libyaml's emitter where PyYAML has it (the same text, about 8x faster: the recorder
#: writes metadata.yaml on its loop at every split)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _dump(data: Any) -> str:
    """``data`` as YAML, keys in their order (``yaml.safe_dump(..., sort_keys=False)``)."""
    return yaml.dump(data, Dumper=_DUMPER, sort_keys=False)


def _writer_main(conn: Any, args: tuple[Any, ...]) -> None:
    """Child process of :class:`BackgroundBagWriter`: owns the :class:`BagWriter`.

    Ctrl-C reaches the whole process group: the child ignores SIGINT and finishes the bag
    when the parent closes it; SIGTERM (or the parent gone) finishes the bag with what has
    arrived, between two batches.
    """
    import signal

    stop = {"flag": False}
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    error = ""
    writer: BagWriter | None = None
    try:
        writer = BagWriter(*args)
        while not stop["flag"]:
            try:
                if not conn.poll(0.1):
                    writer.poll()
                    continue
                item = conn.recv()
            except (EOFError, OSError):  # the parent died: keep what was written
                break
            if isinstance(item, list):
                for topic, t_ns, data in item:
                    writer.write(topic, t_ns, data)
                if writer.failed:  # the parent hears it at its next poll
                    error = writer.failed
                    break
            elif item == "sync":  # the parent waits until everything sent is written
                conn.send("synced")
            else:
                writer.custom_data.update(item)
                break
    except Exception as exc:  # reported to the parent, which raises it
        error = f"{type(exc).__name__}: {exc}"
    finally:
        if writer is not None:
            writer.close()
        try:
            conn.send(error)
            conn.close()
        except OSError:
            pass


class BackgroundBagWriter:
    """A :class:`BagWriter` in its own process, fed with batches over a pipe.

    The caller only serializes; MCAP framing, compression and disk writes run on the other
    core. Same arguments and ``write``/``close`` as :class:`BagWriter`.
    """

    def __init__(
        self,
        directory: str | Path,
        topics: Sequence[Topic],
        chunk_size: int = 64 * 1024,
        split_period_s: float = 1.0,
        compression: bool = True,
        custom_data: dict[str, str] | None = None,
        batch: int = 500,
    ) -> None:
        directory = Path(directory)
        if directory.exists():
            raise FileExistsError(f"{directory} exists already; not overwriting a bag")
        # fork: the child needs no re-import of __main__; callers with threads (DDS) use
        # the in-process BagWriter instead (recorder parameter writer_process: false)
        ctx = mp.get_context("fork")
        self._conn, child = ctx.Pipe()
        args = (directory, list(topics), chunk_size, split_period_s, compression, custom_data)
        self._proc = ctx.Process(
            target=_writer_main, args=(child, args), daemon=True, name="bag-writer"
        )
        self._proc.start()
        child.close()
        self.directory = directory
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self._buf: list[tuple[str, int, bytes]] = []
        self._batch = batch
        self._counts: dict[str, int] = {t.name: 0 for t in topics}
        self.closed = False
        self.failed = ""  # why the child stopped taking messages
        self.lost = 0  # messages given to write() after that

    @property
    def pid(self) -> int | None:
        """The writer process."""
        return self._proc.pid

    def poll(self) -> None:
        """Hear a failure the child reported (it stops writing and says why)."""
        if self.failed or self.closed:
            return
        try:
            if self._conn.poll(0):
                error = self._conn.recv()
                self.failed = str(error) or "bag writer process stopped"
        except (EOFError, OSError) as exc:
            self.failed = f"bag writer process gone ({exc})"

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        """Queue one serialized message (dropped, and counted, once the child is gone)."""
        if self.failed:
            self.lost += 1
            return
        self._buf.append((topic, t_ns, data))
        self._counts[topic] += 1
        if len(self._buf) >= self._batch:
            try:
                self._conn.send(self._buf)
            except OSError as exc:  # the writer process died: the bag keeps its files
                self.failed = f"bag writer process gone ({exc})"
                self.lost += len(self._buf)
            self._buf = []

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._counts)

    def sync(self, timeout_s: float = 30.0) -> None:
        """Return once the child has written everything given so far (faster-than-real-time
        runs can otherwise hold a backlog in the pipe)."""
        if self.failed or self.closed:
            return
        if self._buf:
            self._conn.send(self._buf)
            self._buf = []
        self._conn.send("sync")
        if not self._conn.poll(timeout_s) or self._conn.recv() != "synced":
            raise RuntimeError(f"bag writer for {self.directory} did not catch up")

    def close(self) -> None:
        """Send what is left, finish the bag in the child and wait for it."""
        if self.closed:
            return
        self.closed = True
        self.poll()
        if self.failed:
            self._proc.join(timeout=5)
            return  # nothing to finish: the files written before the failure stand
        if self._buf:
            self._conn.send(self._buf)
            self._buf = []
        self._conn.send(dict(self.custom_data))
        error = self._conn.recv()
        self._proc.join(timeout=30)
        if error:
            raise RuntimeError(f"bag writer for {self.directory} failed: {error}")


class ThreadedBagWriter:
    """A :class:`BagWriter` fed through a queue and written by its own thread.

    For a recorder inside a middleware's executor (rclpy): the callback only queues the
    bytes; MCAP framing, compression and disk writes happen off the executor thread. Same
    arguments and ``write``/``close`` as :class:`BagWriter`.
    """

    def __init__(
        self,
        directory: str | Path,
        topics: Sequence[Topic],
        chunk_size: int = 64 * 1024,
        split_period_s: float = 1.0,
        compression: bool = True,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        import queue
        import threading

        self._writer = BagWriter(
            directory, topics, chunk_size, split_period_s, compression, custom_data
        )
        self.directory = self._writer.directory
        self.custom_data = self._writer.custom_data
        self._queue: queue.SimpleQueue[tuple[str, int, bytes] | None] = queue.SimpleQueue()
        self._counts: dict[str, int] = {t.name: 0 for t in topics}
        self._error: BaseException | None = None
        self._dropped = 0
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()
        self.closed = False

    def _run(self) -> None:
        import queue

        while True:
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                self._writer.poll()  # the wall-clock split guard while nothing arrives
                continue
            if item is None:
                return
            try:
                self._writer.write(*item)
            except BaseException as exc:  # reported by close()
                self._error = exc
                return

    @property
    def failed(self) -> str:
        """Why writing stopped ("" while it works)."""
        if self._error is not None:
            return f"{type(self._error).__name__}: {self._error}"
        return self._writer.failed

    @property
    def lost(self) -> int:
        """Messages not written after a failure."""
        return self._writer.lost + self._dropped

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        """Queue one serialized message (after a failure: counted as lost, not queued, so
        the queue does not grow for a writer that no longer writes)."""
        if self.failed:
            self._dropped += 1
            return
        if topic in self._counts:
            self._counts[topic] += 1
        self._queue.put((topic, t_ns, data))

    @property
    def counts(self) -> dict[str, int]:
        """Messages queued per topic."""
        return dict(self._counts)

    def poll(self) -> None:
        """Nothing to do: the writer thread checks the wall-clock split guard itself."""

    def close(self) -> None:
        """Write what is queued and finish the bag."""
        if self.closed:
            return
        self.closed = True
        self._queue.put(None)
        self._thread.join()
        self._writer.close()
        if self._error is not None:
            raise RuntimeError(f"bag writer for {self.directory} failed: {self._error}")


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
    msg: Any  # None when read with decode=False


@dataclass(frozen=True)
class DamagedFile:
    """A bag file that did not read to its end: what was read of it, and why it stopped."""

    path: str
    messages_read: int
    reason: str


class DamagedBagError(ValueError):
    """A file of a bag does not read to its end (truncated, garbled): raised by
    :func:`read_bag` without ``damaged``, naming the file and how many of its messages
    were read."""

    def __init__(self, path: str, messages_read: int, reason: str) -> None:
        super().__init__(f"{path}: damaged after {messages_read} messages ({reason})")
        self.path = path
        self.messages_read = messages_read
        self.reason = reason


def bag_files(directory: str | Path) -> list[Path]:
    """The MCAP files ``metadata.yaml`` lists, in order."""
    directory = Path(directory)
    meta = yaml.safe_load((directory / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    return [directory / name for name in info["relative_file_paths"]]


def _read_indexed(
    path: Path, topics: Sequence[str], damaged: list[DamagedFile] | None, decode: bool
) -> Iterator[BagMessage] | None:
    """The messages of ``topics`` through the file's chunk index: only the chunks that hold
    them are read, one after the other in file order (the recorded order). None if the file
    has no usable index (truncated: no summary)."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    f = path.open("rb")
    try:
        summary = make_reader(f).get_summary()
    except Exception:  # no footer or summary: the stream reader reads what is there
        summary = None
    if summary is None or not summary.chunk_indexes:
        f.close()
        return None
    wanted = {cid: ch for cid, ch in summary.channels.items() if ch.topic in topics}
    chunks = sorted(
        (
            c
            for c in summary.chunk_indexes
            # without message indexes a chunk cannot say which channels it holds
            if not c.message_index_offsets or wanted.keys() & c.message_index_offsets.keys()
        ),
        key=lambda c: c.chunk_start_offset,
    )

    def messages() -> Iterator[BagMessage]:
        n = 0
        try:
            with f:
                for c in chunks:
                    f.seek(c.chunk_start_offset + 1 + 8)  # past the opcode and the length
                    for rec in breakup_chunk(Chunk.read(ReadDataStream(f))):
                        if not isinstance(rec, Message) or rec.channel_id not in wanted:
                            continue
                        ch = wanted[rec.channel_id]
                        msgtype = summary.schemas[ch.schema_id].name if ch.schema_id else ""
                        raw = bytes(rec.data)
                        msg = deserialize(raw, msgtype) if decode else None
                        n += 1
                        yield BagMessage(ch.topic, msgtype, rec.log_time, raw, msg)
        except Exception as exc:  # a garbled chunk: keep what came before, name the file
            reason = f"{type(exc).__name__}: {exc}"
            if damaged is None:
                raise DamagedBagError(str(path), n, reason) from exc
            damaged.append(DamagedFile(str(path), n, reason))

    return messages()


def _read_file(
    path: Path, topics: Sequence[str] | None, damaged: list[DamagedFile] | None, decode: bool
) -> Iterator[BagMessage]:
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    if topics is not None:
        indexed = _read_indexed(path, topics, damaged, decode)
        if indexed is not None:
            yield from indexed
            return
    types: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    n = 0
    try:
        with path.open("rb") as f:
            for rec in StreamReader(f).records:
                if isinstance(rec, Schema):
                    types[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, types.get(rec.schema_id, ""))
                elif isinstance(rec, Message):
                    topic, msgtype = channels[rec.channel_id]
                    if topics is not None and topic not in topics:
                        continue
                    n += 1
                    raw = bytes(rec.data)
                    msg = deserialize(raw, msgtype) if decode else None
                    yield BagMessage(topic, msgtype, rec.log_time, raw, msg)
    except Exception as exc:  # truncated, garbled: keep what came before, name the file
        reason = f"{type(exc).__name__}: {exc}"
        if damaged is None:
            raise DamagedBagError(str(path), n, reason) from exc
        damaged.append(DamagedFile(str(path), n, reason))


def read_bag(
    directory: str | Path,
    topics: Sequence[str] | None = None,
    damaged: list[DamagedFile] | None = None,
    decode: bool = True,
) -> Iterator[BagMessage]:
    """Every message of a rosbag2 bag (file after file, each in recorded order).

    A file that does not read to its end (truncated, garbled) raises
    :class:`DamagedBagError`, or with ``damaged`` given is recorded there, its readable
    part kept and the other files read on.
    ``decode=False``: the raw CDR only (``msg`` is None), for a caller that forwards bytes.
    """
    for path in bag_files(directory):
        if not path.is_file():
            if damaged is None:
                raise FileNotFoundError(f"{path}: listed in metadata.yaml but missing")
            damaged.append(DamagedFile(str(path), 0, "missing"))
            continue
        yield from _read_file(path, topics, damaged, decode)
