"""The node contract: what a node declares and what a transport gives it.

A node is a class with a ``NAME``, the ``SPECS`` of its parameters, a ``setup`` that
declares publishers and subscriptions on the :class:`Context` it is handed, and a
periodic ``tick`` at ``rate_hz``. It never imports a transport: lockstep, DDS and rclpy
all run the same class.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Protocol

from hydro_model.paramspec import ParamSpec

from .services import Service
from .topics import Topic

__all__ = ["LINGER_QUIET_S", "Context", "Node", "Publisher", "linger"]


class Publisher(Protocol):
    """Publishes messages of one topic."""

    topic: Topic

    def publish(self, msg: Any) -> None:
        """Send ``msg`` (a rosbags message object of the topic's type)."""


class Context(Protocol):
    """What a transport provides to a node."""

    def now_ns(self) -> int:
        """ROS time [ns]: simulated in lockstep, the system clock otherwise."""

    def monotonic_ns(self) -> int:
        """Monotonic time [ns] for watchdogs (never jumps; simulated only in lockstep)."""

    def publisher(self, topic: Topic) -> Publisher:
        """Declare a publisher."""

    def subscribe(
        self,
        topic: Topic,
        callback: Callable[[Any], None],
        wake: bool = True,
        on_malformed: Callable[[Exception], None] | None = None,
        max_age_s: float | None = None,
    ) -> None:
        """Declare a subscription; ``callback(msg)`` runs in the node's thread.

        ``wake=False``: an arrival on this topic alone need not wake the node; it is
        delivered with the next waking topic or tick (a hint for real-time transports).
        ``on_malformed(error)``: a sample off the wire that does not decode (the transport
        counts and logs it, and never delivers it); lockstep has no wire.
        ``max_age_s``: a sample written longer ago than this when the node takes it (a
        backlog after a stall of the node) is dropped undecoded and counted, so the node
        resumes on fresh samples at once; lockstep has no backlog.
        """

    def service(self, service: Service, handler: Callable[[Any], Any]) -> None:
        """Offer ``service`` (its name relative to the node's); ``handler(request)`` returns
        the response, message objects of the service's types, and runs in the node's
        thread."""

    def log(self, level: str, text: str) -> None:
        """Log a line (``info``, ``warn``, ``error``)."""


#: a lingering node's stop: this long without a message [s]
LINGER_QUIET_S = 0.1


def linger(take: Callable[[], int], linger_s: float) -> None:
    """After a stop: ``take()`` (the messages it handled; it waits a little when there are
    none) until none came for :data:`LINGER_QUIET_S`, for at most ``linger_s``."""
    if linger_s <= 0:
        return
    now = time.monotonic()
    end, quiet = now + linger_s, now + LINGER_QUIET_S
    while now < min(end, quiet):
        got = take()
        now = time.monotonic()
        if got:
            quiet = now + LINGER_QUIET_S


class Node(ABC):
    """Base class of every hydro node."""

    NAME: ClassVar[str]
    SPECS: ClassVar[tuple[ParamSpec, ...]]
    #: Event-driven nodes (they compute in their callbacks) tick only as a watchdog; a real-time
    #: transport may then call ``tick`` every this many periods instead of every period.
    TICK_DIVIDER: ClassVar[int] = 1
    #: after a stop, a real-time transport keeps taking this node's messages until none
    #: came for :data:`LINGER_QUIET_S`, for at most this long [s] (the recorder: what the
    #: others published as they stopped with it, under Ctrl-C to every process at once)
    LINGER_S: ClassVar[float] = 0.0
    #: Further params-file sections this node reads before its own (the rig emulator reads
    #: the SIL plant's ``plant_sim`` section: it is that plant behind a CAN bus).
    PARAM_SECTIONS: ClassVar[tuple[str, ...]] = ()
    #: topics this node writes beside the graph's own writer (a fault injector, a test
    #: driver): not counted against the one writer of a control topic (:mod:`.wiring`)
    INJECTS: ClassVar[tuple[str, ...]] = ()
    #: an observer (recorder, viewer) reads every topic, also those no node writes
    OBSERVER: ClassVar[bool] = False

    def __init__(self, params: Mapping[str, Any]) -> None:
        self.params = dict(params)
        self.rate_hz = float(self.params["rate_hz"])
        self.period_ns = round(1e9 / self.rate_hz)
        self.ctx: Context | None = None

    def attach(self, ctx: Context) -> None:
        """Called by the transport once, before the first tick. The parameters' writer comes
        first: creating it holds the interpreter for tens of ms on DDS, which would starve
        the threads a node's :meth:`setup` starts (the emulated rig's devices)."""
        from .topics import PARAMETERS

        self.ctx = ctx
        self._parameters_pub = ctx.publisher(PARAMETERS)
        self.setup(ctx)

    def announce(self, node_name: str | None = None) -> None:
        """Publish the parameters this node runs with on ``/hydro/parameters`` (latched), so
        that every bag records them. Transports call it once every node is attached."""
        from .messages import parameter_event

        assert self.ctx is not None, "announce() after attach()"
        name = node_name or self.NAME
        fqn = name if name.startswith("/") else "/" + name
        self._announced_as = fqn
        self._parameters_pub.publish(parameter_event(self.ctx.now_ns(), fqn, self.params))

    @abstractmethod
    def setup(self, ctx: Context) -> None:
        """Declare publishers and subscriptions."""

    @abstractmethod
    def tick(self) -> None:
        """The periodic update, every ``period_ns``."""

    def publish_stats(self, extra: Mapping[str, Any] | None = None) -> None:
        """Publish :meth:`summary` (and the transport's ``extra`` figures) once, as a
        ``/diagnostics`` status "NAME: statistics" with JSON values, so the bag holds what
        each node counted. Transports call it before :meth:`shutdown`."""
        import json

        from .messages import diagnostic_array
        from .topics import DIAGNOSTICS

        if self.ctx is None:
            return
        values = {k: json.dumps(v) for k, v in self.summary().items()}
        if extra:
            values["loop"] = json.dumps(dict(extra))  # the transport's tick-loop figures
        msg = diagnostic_array(self.ctx.now_ns(), [(0, f"{self.NAME}: statistics", "", values)])
        self.ctx.publisher(DIAGNOSTICS).publish(msg)

    def retune(self, changes: Mapping[str, Any]) -> str:
        """Live tuning (``ros2 param set``): take the new values of tunable parameters, all
        or none. Each is checked against its spec, then :meth:`apply_tuning` takes them; the
        node publishes its parameters again (the bag keeps both sets, stamped) and logs the
        change or the refusal. Returns "" when applied, else why not."""
        why = self._retune(changes)
        if self.ctx is not None:
            said = ", ".join(f"{k} = {v}" for k, v in changes.items())
            self.ctx.log(
                "warn" if why else "info", f"retune refused: {why}" if why else f"retuned: {said}"
            )
        return why

    def _retune(self, changes: Mapping[str, Any]) -> str:
        from hydro_model.paramspec import ParamError

        specs = {s.name: s for s in self.SPECS}
        new = dict(self.params)
        try:
            for name, value in changes.items():
                spec = specs.get(name)
                if spec is None:
                    return f"{self.NAME} has no parameter {name!r}"
                if not spec.tunable:
                    return f"{name!r} is read-only while {self.NAME} runs (restart it)"
                new[name] = spec.check(value, self.NAME)
        except ParamError as exc:
            return str(exc)
        why = self.apply_tuning(new)
        if not why:
            self.params = new
            if self.ctx is not None:
                self.announce(getattr(self, "_announced_as", None))
        return why

    def apply_tuning(self, params: Mapping[str, Any]) -> str:
        """Run on ``params`` from now on (only tunable values differ from :attr:`params`):
        "" when taken, else why not. The base class has no tunable parameter."""
        del params
        return f"{self.NAME} has no live tuning"

    def clock_started(self) -> bool:
        """A node that is the clock of a timed run may hold the run's duration until its
        input has started (the emulated rig: until the driver's first setpoint); the DDS
        transport counts ``duration_s`` and the loop's timing figures from then."""
        return True

    def shutdown(self) -> None:  # noqa: B027 - an optional hook
        """Release resources (files, buses); called once when the transport stops."""

    def summary(self) -> dict[str, Any]:
        """Counters and figures the node wants reported at the end of a run."""
        return {}
