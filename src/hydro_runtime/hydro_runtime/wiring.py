"""The graph's wiring checked before it runs: every topic of the control loop has one writer,
and every input a node reads has a writer in the graph (or comes from outside it: the
operator's topics). A graph that breaks either rule is refused with the nodes named, instead
of running with two servos fighting over the valve, or a controller waiting forever.

A node class may declare topics it writes beside the graph's own writer (``INJECTS``: a
fault injector, a test driver) and may read what nobody writes (``OBSERVER``: the recorder,
the viewer).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from .topics import CONTROL_TOPICS, OPERATOR_TOPICS

__all__ = ["SINGLE_WRITER", "Endpoint", "WiringError", "check_wiring"]

#: the control loop's topics: one writer each (two servos must never both drive the valve)
SINGLE_WRITER = frozenset(t.name for t in CONTROL_TOPICS)
#: inputs that come from outside the graph (operators, tools): no writer needed in it
_EXTERNAL = frozenset(t.name for t in OPERATOR_TOPICS)


@dataclass(frozen=True)
class Endpoint:
    """One node's writer (``writes``) or reader of one topic."""

    node: str
    topic: str
    writes: bool
    injects: bool = False  # a writer beside the graph's own (INJECTS)
    observer: bool = False  # a reader that may find no writer (OBSERVER)


class WiringError(ValueError):
    """A graph whose wiring breaks a rule; the message names the nodes and topics."""


def check_wiring(endpoints: Iterable[Endpoint], open_inputs: Iterable[str] = ()) -> None:
    """Raise :class:`WiringError` for a control topic with two writers or an input with
    none (but the topics of ``open_inputs``, left unconnected on purpose: a valve side run
    without a servo must hold its safe state), naming every such topic and its nodes."""
    eps = list(endpoints)
    allowed = _EXTERNAL | set(open_inputs)
    writers: dict[str, list[str]] = {}
    for e in eps:
        if e.writes:
            writers.setdefault(e.topic, [])
            if not e.injects and e.node not in writers[e.topic]:
                writers[e.topic].append(e.node)
    problems = [
        f"{topic} has {len(nodes)} writers: {', '.join(nodes)} (one only)"
        for topic, nodes in sorted(writers.items())
        if topic in SINGLE_WRITER and len(nodes) > 1
    ]
    unread: dict[str, list[str]] = {}
    for e in eps:
        if not e.writes and not e.observer and e.topic not in writers and e.topic not in allowed:
            unread.setdefault(e.topic, [])
            if e.node not in unread[e.topic]:
                unread[e.topic].append(e.node)
    problems += [
        f"{', '.join(nodes)} read{'s' if len(nodes) == 1 else ''} {topic}, which no node of "
        "the graph writes"
        for topic, nodes in sorted(unread.items())
    ]
    if problems:
        raise WiringError("the graph is miswired: " + "; ".join(problems))
