"""Republish a bag's topics over DDS with their recorded timing (like ``ros2 bag play``).

Never onto a live rig: a replay first looks for a valve-side node on the domain (a reader
of ``/valve/command``) and refuses to play if it finds one; and it keeps back the topics a
live graph would act on or record as its own (:func:`~hydro_runtime.topics.replay_held`)
unless they are named."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml
from cyclonedds.domain import DomainParticipant

from ..bag import DamagedFile, read_bag
from ..topics import TOPICS, VALVE_COMMAND, Qos, Topic, replay_held
from .config import participant
from .transport import dds_writer, write_cdr

__all__ = ["LiveRigError", "Replayed", "replay", "valve_side_on_domain"]


@dataclass(frozen=True)
class Replayed:
    """What a replay sent, and how closely it kept the recorded timing."""

    sent: int
    late_max_s: float  # the latest write behind its recorded time (scaled by the rate)
    wall_s: float
    held: tuple[str, ...] = ()  # the bag's topics kept back (not named)


class LiveRigError(RuntimeError):
    """A valve-side node is on the domain: the replay is refused."""


def valve_side_on_domain(dp: DomainParticipant, wait_s: float) -> bool:
    """Whether a reader of ``/valve/command`` (a valve-side node) shows up on ``dp``'s
    domain within ``wait_s``; the writer that looks for it never writes."""
    probe = dds_writer(dp, VALVE_COMMAND)
    end = time.monotonic() + wait_s
    while not probe.get_publication_matched_status().current_count:
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)
    return True


def replay(
    bag: str | Path,
    rate: float = 1.0,
    topics: Sequence[str] | None = None,
    wait_for_readers_s: float = 0.0,
    progress: Callable[[float], None] | None = None,
    domain_id: int = 0,
    damaged: list[DamagedFile] | None = None,
    live_check_s: float = 1.0,
) -> Replayed:
    """Publish every message of ``bag`` (or of ``topics``); returns how many were sent and
    how late the latest write was.

    ``rate`` scales time (2.0 plays twice as fast). With ``wait_for_readers_s``, each
    writer first waits up to that long for a matching reader. With ``damaged``, a file of
    the bag that does not read to its end is recorded there and the others are played.
    Without ``topics``, the held topics (:func:`~hydro_runtime.topics.replay_held`) are
    kept back (:attr:`Replayed.held`). Raises :class:`LiveRigError` when a valve-side node
    answers on the domain within ``live_check_s``.
    """
    if rate <= 0:
        raise ValueError(f"rate must be positive, got {rate}")
    known = {t.name: t for t in TOPICS}
    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())
    listed = meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    in_bag = {
        e["topic_metadata"]["name"]: (e["topic_metadata"]["type"], int(e["message_count"]))
        for e in listed
    }
    wanted = set(in_bag) if topics is None else set(topics)
    held = tuple(sorted(n for n in in_bag if topics is None and replay_held(n)))
    conns = {n: v for n, v in in_bag.items() if n in wanted and n not in held}
    if not conns:
        what = f"the topics {list(topics)}" if topics is not None else "an unheld topic"
        raise ValueError(
            f"{bag}: none of {what} is in the bag"
            + (f" (held back unless named with --topics: {', '.join(held)})" if held else "")
        )
    dp = participant(domain_id)
    if valve_side_on_domain(dp, live_check_s):
        raise LiveRigError(
            f"a valve-side node is on domain {domain_id} (a reader of {VALVE_COMMAND.name}): "
            "a replay onto a live rig is refused; replay on another ROS_DOMAIN_ID, or into "
            "Foxglove with --view"
        )
    writers = {}
    for name, (msgtype, _) in conns.items():
        writers[name] = dds_writer(dp, known.get(name, Topic(name, msgtype, Qos())))
    end = time.monotonic() + wait_for_readers_s
    while (
        wait_for_readers_s
        and time.monotonic() < end
        and not all(w.get_publication_matched_status().current_count for w in writers.values())
    ):
        time.sleep(0.01)
    total = sum(n for _, n in conns.values()) or 1
    sent = 0
    late_max = 0.0
    t_bag0: int | None = None
    t_start = t_wall0 = time.monotonic_ns()
    for rec in read_bag(bag, list(conns), damaged):
        if t_bag0 is None:  # the clock starts with the first message in hand
            t_bag0, t_wall0 = rec.t_ns, time.monotonic_ns()
        due = t_wall0 + (rec.t_ns - t_bag0) / rate
        wait = due - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait / 1e9)
        else:
            late_max = max(late_max, -wait)
        write_cdr(writers[rec.topic], rec.data)
        sent += 1
        if progress is not None and sent % 500 == 0:
            progress(sent / total)
    return Replayed(sent, late_max / 1e9, (time.monotonic_ns() - t_start) / 1e9, held)
