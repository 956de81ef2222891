"""The Foxglove side of the viewer: a WebSocket server (``foxglove-sdk``, behind a front
that admits both names of the protocol, :mod:`.front`) with one channel
per topic, ``ros2msg`` schemas and CDR payloads, so Foxglove decodes the standard messages
with no custom schema; optional decimation per topic; the derived signals (driving force,
``C_f`` of eq. 5, force error) computed from the samples that pass through.

Used by the viewer node (a live graph over DDS) and by ``hydro replay BAG --view``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

from hydro_model import NominalParams, casimir, driving_force
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.cdr import decoder_for, encoder_for, opens_with_stamp, stamp_of
from hydro_runtime.sensor_topics import SampleAssembler
from hydro_runtime.topics import Topic

from .front import SubprotocolFront

__all__ = ["FoxgloveView"]

_WRENCH = "geometry_msgs/msg/WrenchStamped"


class FoxgloveView:
    """Serve ``topics`` (and the derived ones) at ``ws://host:port``.

    :meth:`log` takes a topic's CDR bytes and its time [ns]; it never blocks on a client
    (the SDK queues per client and drops for a slow one). Decimation to ``max_rate_hz``
    goes by each message's own stamp (its receive time for the unstamped ones), so a topic
    reaches the clients at that rate however its messages arrived (in batches, late)."""

    def __init__(
        self,
        topics: Sequence[Topic],
        nominal: NominalParams | None,
        host: str = "127.0.0.1",
        port: int = 8765,
        max_rate_hz: float = 0.0,
        name: str = "hydro rig",
        playback: Any = None,
    ) -> None:
        import foxglove
        from foxglove import Capability, Channel, Schema

        caps = [Capability.Time]
        kwargs: dict[str, Any] = {}
        if playback is not None:
            caps.append(Capability.PlaybackControl)
            kwargs["server_listener"] = playback.listener
            kwargs["playback_time_range"] = playback.time_range
        # the SDK on a loopback port of its own, the clients' port served by the front
        self.server = foxglove.start_server(
            name=name, host="127.0.0.1", port=0, capabilities=caps, **kwargs
        )
        try:
            self.front = SubprotocolFront(host, port, int(self.server.port))
        except BaseException:
            self.server.stop()
            raise
        self.port = self.front.port
        self.min_gap_ns = round(1e9 / max_rate_hz) if max_rate_hz > 0 else 0
        self.nominal = nominal
        wanted = list(topics) + (list(T.VIEW_TOPICS) if nominal is not None else [])
        self.channels = {
            t.name: Channel(
                t.name,
                message_encoding="cdr",
                schema=Schema(
                    name=t.msgtype, encoding="ros2msg", data=m.msgdef(t.msgtype).encode()
                ),
            )
            for t in wanted
        }
        self._last: dict[str, int] = {}
        self._stamped = {t.name for t in wanted if opens_with_stamp(t.msgtype)}
        self.logged: dict[str, int] = dict.fromkeys(self.channels, 0)
        self._decode = {t.name: decoder_for(t.msgtype) for t in (*T.SENSOR_TOPICS, T.FORCE_REF)}
        self._encode = encoder_for(_WRENCH)
        self._samples = SampleAssembler()
        self._refs: OrderedDict[int, float] = OrderedDict()  # F^d by sample stamp, recent

    def log(self, topic: str, data: bytes, t_ns: int) -> None:
        """Serve one message (decimated to ``max_rate_hz``), then the derived signals."""
        self._emit(topic, data, t_ns)
        if self.nominal is not None and topic in self._decode:
            self._derive(topic, data)

    def _emit(self, topic: str, data: bytes, t_ns: int) -> None:
        ch = self.channels.get(topic)
        if ch is None:
            return
        if self.min_gap_ns:
            when = stamp_of(data) if topic in self._stamped else t_ns
            last = self._last.get(topic)
            if last is not None and 0 <= when - last < self.min_gap_ns:
                return
            self._last[topic] = when
        ch.log(data, log_time=t_ns)
        self.logged[topic] += 1

    def _derive(self, topic: str, data: bytes) -> None:
        assert self.nominal is not None
        try:
            msg = self._decode[topic](data)
        except Exception:
            return
        stamp = m.stamp_ns(msg)
        if topic == T.FORCE_REF.name:
            self._refs[stamp] = float(msg.wrench.force.x)
            while len(self._refs) > 200:
                self._refs.popitem(last=False)
            return
        if topic == T.JOINT_STATES.name:
            index, value = 2, msg.position[0] if len(msg.position) else math.nan
        else:
            index, value = (0 if topic == T.CAP_PRESSURE.name else 1), msg.fluid_pressure
        parts = self._samples.add(stamp, index, float(value))
        if parts is None:
            return
        self._samples.done_stamp = stamp
        p_cap, p_rod, s_m = parts
        if not math.isfinite(p_cap + p_rod + s_m):
            return
        force = driving_force(self.nominal, p_cap, p_rod)
        self._emit(T.VIEW_DRIVING_FORCE.name, self._encode(m.wrench_x(stamp, force)), stamp)
        c_f = casimir(self.nominal, s_m, p_cap, p_rod)
        self._emit(T.VIEW_CASIMIR.name, self._encode(m.wrench_x(stamp, c_f)), stamp)
        ref = self._refs.get(stamp)
        if ref is None and self._refs:
            ref = next(reversed(self._refs.values()))  # F^d comes after its sample
        if ref is not None:
            err = self._encode(m.wrench_x(stamp, ref - force))
            self._emit(T.VIEW_FORCE_ERROR.name, err, stamp)

    def stop(self) -> None:
        """Close the server and its front (clients see the connection end)."""
        self.front.stop()
        self.server.stop()
