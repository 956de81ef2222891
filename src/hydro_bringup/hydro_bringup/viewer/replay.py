"""``hydro replay BAG --view``: play a recorded bag into the Foxglove viewer at its recorded
rate (scaled by ``rate``), with Foxglove's play/pause, speed and seek controls (the SDK's
playback-control capability). No DDS: the bag's CDR bytes go to the WebSocket as they are.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hydro_runtime.bag import DamagedFile, read_bag
from hydro_runtime.topics import TOPICS, Qos, Topic

from ..analysis import node_parameters, recorded_nominal
from .core import FoxgloveView

__all__ = ["BagPlayback", "replay_into_view"]


class BagPlayback:
    """Play/pause/speed/seek state shared by the player loop and the server's listener."""

    def __init__(self, t0_ns: int, t1_ns: int, rate: float) -> None:
        self.time_range = (t0_ns, t1_ns)
        self.rate = rate
        self.paused = False
        self.seek_ns: int | None = None
        self.current_ns = t0_ns
        self.changed = threading.Event()
        self.listener = self._make_listener()

    def _make_listener(self) -> Any:
        from foxglove.websocket import (
            PlaybackCommand,
            PlaybackControlRequest,
            PlaybackState,
            PlaybackStatus,
        )

        playback = self

        class Listener:
            def on_playback_control_request(
                self, req: PlaybackControlRequest
            ) -> PlaybackState | None:
                playback.paused = req.playback_command == PlaybackCommand.Pause
                if req.playback_speed:
                    playback.rate = float(req.playback_speed)
                if req.seek_time is not None:
                    playback.seek_ns = int(req.seek_time)
                playback.changed.set()
                return PlaybackState(
                    status=PlaybackStatus.Paused if playback.paused else PlaybackStatus.Playing,
                    playback_speed=playback.rate,
                    did_seek=req.seek_time is not None,
                    current_time=playback.seek_ns or playback.current_ns,
                    request_id=req.request_id,
                )

        return Listener()


def _bag_info(bag: Path) -> dict[str, Any]:
    import yaml

    return dict(yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"])


def replay_into_view(
    bag: str | Path,
    rate: float = 1.0,
    host: str = "127.0.0.1",
    port: int = 8765,
    max_rate_hz: float = 0.0,
    progress: Callable[[float], None] | None = None,
    damaged: list[DamagedFile] | None = None,
    on_ready: Callable[[FoxgloveView], None] | None = None,
) -> dict[str, Any]:
    """Serve ``bag`` at ``ws://host:port`` in (scaled) recorded time; returns what was sent
    and the wall time it took. Messages go out with their recorded log time."""
    bag = Path(bag)
    if rate <= 0:
        raise ValueError(f"rate must be positive, got {rate}")
    nominal = recorded_nominal(node_parameters(bag))
    info = _bag_info(bag)
    t0 = int(info["starting_time"]["nanoseconds_since_epoch"])
    t1 = t0 + int(info["duration"]["nanoseconds"])
    playback = BagPlayback(t0, t1, rate)
    known = {t.name: t for t in TOPICS}
    topics = [
        known.get(e["topic_metadata"]["name"])
        or Topic(e["topic_metadata"]["name"], e["topic_metadata"]["type"], Qos())
        for e in info["topics_with_message_count"]
    ]
    view = FoxgloveView(topics, nominal, host, port, max_rate_hz, playback=playback)
    if on_ready is not None:
        on_ready(view)
    sent = 0
    wall0 = time.monotonic()
    try:
        while True:
            start = playback.seek_ns if playback.seek_ns is not None else t0
            playback.seek_ns = None
            sent += _play_from(bag, view, playback, start, progress, damaged)
            if playback.seek_ns is None:
                break  # played to the end without a seek
    finally:
        wall = time.monotonic() - wall0
        view.stop()
    return {"messages": sent, "wall_s": wall, "bag_s": (t1 - t0) / 1e9, "rate": rate}


def _play_from(
    bag: Path,
    view: FoxgloveView,
    pb: BagPlayback,
    start_ns: int,
    progress: Callable[[float], None] | None,
    damaged: list[DamagedFile] | None,
) -> int:
    """Play from ``start_ns``; returns early (after setting ``pb.seek_ns``) on a seek."""
    t0, t1 = pb.time_range
    sent = 0
    anchor_bag, anchor_wall = start_ns, time.monotonic_ns()
    for rec in read_bag(bag, None, damaged, decode=False):  # the bytes go out as they are
        if rec.t_ns < start_ns:
            continue
        while True:
            if pb.seek_ns is not None:
                return sent
            if pb.changed.is_set():  # speed or pause changed: re-anchor the clock
                pb.changed.clear()
                anchor_bag, anchor_wall = pb.current_ns, time.monotonic_ns()
            if pb.paused:
                pb.changed.wait(0.05)
                continue
            due = anchor_wall + (rec.t_ns - anchor_bag) / pb.rate
            wait = due - time.monotonic_ns()
            if wait <= 0:
                break
            pb.changed.wait(min(wait / 1e9, 0.05))
        view.log(rec.topic, rec.data, rec.t_ns)
        pb.current_ns = rec.t_ns
        sent += 1
        if sent % 1000 == 0:
            view.server.broadcast_time(rec.t_ns)
            if progress is not None:
                progress((rec.t_ns - t0) / max(1, t1 - t0))
    return sent
