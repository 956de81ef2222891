"""Lockstep transport: every node in one process, simulated time, a fixed order each tick.

Each tick of ``tick_ns``: the clock is set to ``k * tick_ns``, then every node ticks in
the order given (plant first: it integrates ``[k-1, k)`` with the command it holds and
publishes sample ``k``; then the controllers; the servo's command for sample ``k`` is
delivered before the plant integrates ``[k, k+1)``). Delivery is synchronous, so a run is
deterministic and as fast as the code; ``run(..., paced=True)`` holds each tick to its
place on the wall clock instead (one process against real hardware: ``hydro calibrate``).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from typing import Any

from .node import Node
from .services import Service
from .topics import Topic
from .wiring import Endpoint, check_wiring

__all__ = ["LockstepGraph"]


class _Pub:
    def __init__(self, graph: LockstepGraph, topic: Topic) -> None:
        self.topic = topic
        self._subs = graph._subs[topic.name]

    def publish(self, msg: Any) -> None:
        for cb in self._subs:
            cb(msg)


class _Ctx:
    def __init__(self, graph: LockstepGraph, node: Node) -> None:
        self._g = graph
        self._node = node

    def now_ns(self) -> int:
        return self._g.t_ns

    def monotonic_ns(self) -> int:
        return self._g.t_ns

    def publisher(self, topic: Topic) -> _Pub:
        node = self._node
        self._g.endpoints.append(
            Endpoint(node.NAME, topic.name, True, injects=topic.name in node.INJECTS)
        )
        self._g._types.setdefault(topic.name, topic.msgtype)
        if self._g._types[topic.name] != topic.msgtype:
            raise TypeError(f"{topic.name}: {topic.msgtype} vs {self._g._types[topic.name]}")
        return _Pub(self._g, topic)

    def subscribe(
        self,
        topic: Topic,
        callback: Callable[[Any], None],
        wake: bool = True,
        on_malformed: Callable[[Exception], None] | None = None,
        max_age_s: float | None = None,
    ) -> None:
        del wake, on_malformed, max_age_s  # delivery is synchronous here, of message objects
        node = self._node
        self._g.endpoints.append(Endpoint(node.NAME, topic.name, False, observer=node.OBSERVER))
        self._g._subs[topic.name].append(callback)

    def service(self, service: Service, handler: Callable[[Any], Any]) -> None:
        self._g.services[f"/{self._node.NAME}/{service.name}"] = handler

    def log(self, level: str, text: str) -> None:
        self._g.logs.append((self._g.t_ns, self._node.NAME, level, text))


class LockstepGraph:
    """Run nodes in lockstep; all must share one rate (the base tick). The wiring is checked
    once every node is set up (:func:`~.wiring.check_wiring`; ``open_inputs``: topics left
    without a writer on purpose)."""

    def __init__(self, nodes: Sequence[Node], open_inputs: Sequence[str] = ()) -> None:
        if not nodes:
            raise ValueError("a graph needs at least one node")
        periods = {n.period_ns for n in nodes}
        if len(periods) != 1:
            raise ValueError(f"lockstep nodes must share one rate, got periods {periods} ns")
        self.nodes = list(nodes)
        self.tick_ns = periods.pop()
        self.t_ns = 0
        self.ticks = 0
        self.logs: list[tuple[int, str, str, str]] = []
        self._subs: dict[str, list[Callable[[Any], None]]] = defaultdict(list)
        self._types: dict[str, str] = {}
        #: every node's writers and readers, checked once all are attached (:mod:`.wiring`)
        self.endpoints: list[Endpoint] = []
        #: the nodes' services by full name (``/can_driver/get_state``): :meth:`call`
        self.services: dict[str, Callable[[Any], Any]] = {}
        attached: list[Node] = []
        try:
            for node in self.nodes:
                node.attach(_Ctx(self, node))
                attached.append(node)
            check_wiring(self.endpoints, open_inputs)
        except BaseException:
            for node in attached:  # what was set up is released (buses, threads)
                node.shutdown()
            raise
        for node in self.nodes:
            node.announce()
        self.wall_s = 0.0

    def call(self, name: str, request: Any) -> Any:
        """Call the service ``name`` (``/NODE/SERVICE``) between two ticks: its response."""
        if name not in self.services:
            raise KeyError(f"no service {name}; offered: {sorted(self.services)}")
        return self.services[name](request)

    def tap(self, topic: Topic, callback: Callable[[Any], None]) -> None:
        """Observe ``topic``'s messages from outside the graph (analysis of a run kept in
        memory); called synchronously, after the subscribers registered before it."""
        self._subs[topic.name].append(callback)

    def run(
        self,
        duration_s: float,
        progress: Callable[[float], None] | None = None,
        stop: Callable[[], bool] | None = None,
        paced: bool = False,
    ) -> float:
        """Advance ``duration_s`` of simulated time (``paced``: no tick before its time on
        the monotonic clock); returns the real-time factor."""
        n = round(duration_s * 1e9 / self.tick_ns)
        ticks = [node.tick for node in self.nodes]
        every = max(1, n // 200)
        t0 = time.perf_counter()
        start_ns = time.monotonic_ns() - self.ticks * self.tick_ns
        for k in range(n):
            if paced:
                wait_ns = start_ns + self.ticks * self.tick_ns - time.monotonic_ns()
                if wait_ns > 0:
                    time.sleep(wait_ns * 1e-9)
            self.t_ns = self.ticks * self.tick_ns
            for tick in ticks:
                tick()
            self.ticks += 1
            if progress is not None and k % every == 0:
                progress(k / n)
            if stop is not None and stop():
                break
        self.wall_s += time.perf_counter() - t0
        return self.realtime_factor

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second so far."""
        sim_s = self.ticks * self.tick_ns / 1e9
        return sim_s / self.wall_s if self.wall_s > 0 else float("inf")

    def shutdown(self) -> None:
        """Every node publishes its statistics, then shuts down (the recorder, last, closes
        its bag with them)."""
        for node in self.nodes:
            node.publish_stats()
        for node in self.nodes:
            node.shutdown()
