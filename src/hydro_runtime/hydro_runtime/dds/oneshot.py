"""Publish one message to a running graph over DDS (``hydro estop``): wait for its readers,
write, and stay long enough for reliable delivery; or call a service of each node that
offers it (``hydro estop``, ``hydro estop --reset``); or (``hydro arm``) call one and wait for
the node's answers on a topic as well."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from ..cdr import encoder_for
from ..services import Service
from ..topics import Topic
from .config import participant
from .operator import ORDER_GAP_S
from .services import ServiceClient
from .transport import dds_reader, dds_writer, write_cdr

__all__ = ["REFUSED_GRACE_S", "SETTLE_S", "call_answered", "call_services", "publish_once"]

#: discovery has settled once the number of matched readers held this long [s]
SETTLE_S = 0.5
#: after a refusing response, its answer on the topic is awaited this long [s]
REFUSED_GRACE_S = 0.3


def publish_once(
    items: list[tuple[Topic, Any]],
    wait_s: float = 3.0,
    linger_s: float = 0.5,
    domain_id: int = 0,
    written_ns: dict[str, int] | None = None,
) -> dict[str, int]:
    """Write each ``(topic, message)`` in order once its writer has matched readers (up to
    ``wait_s``); returns the readers matched per topic (0: nobody listened). ``written_ns``
    gets each topic's write instant (wall clock [ns])."""
    dp = participant(domain_id)
    writers = [dds_writer(dp, topic) for topic, _ in items]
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
        if written_ns is not None:
            written_ns[topic.name] = time.time_ns()
        write_cdr(w, data)
        time.sleep(ORDER_GAP_S)  # in order: the e-stop's new state before the reset
    time.sleep(linger_s)
    return {t.name: n for (t, _), n in zip(items, count, strict=True)}


def call_answered(
    full_name: str,
    service: Service,
    request: Any,
    answers: Topic,
    answer: Callable[[Any], str | None],
    final: Callable[[str], bool] = lambda text: True,
    wait_s: float = 3.0,
    answer_s: float = 3.0,
    domain_id: int = 0,
    dp: Any = None,
) -> tuple[bool, Any | None, list[str], float]:
    """Call the service ``full_name`` once it is ready (up to ``wait_s``), then read
    ``answers`` (its reader matched before the call) for up to ``answer_s``:
    ``answer(sample)`` gives each answer's text (None: not one), and it stops at the first
    for which ``final(text)`` holds. Returns whether the service was ready, its response
    (None: none within ``answer_s``), the answers in order and the seconds from the call to
    the last answer (to the response when no answer came). ``dp``: a participant of the
    caller's to use (its other calls then need no new participant discovery)."""
    dp = dp if dp is not None else participant(domain_id)
    client = ServiceClient(dp, full_name, service)
    r = dds_reader(dp, answers)
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        if client.ready() and r.get_subscription_matched_status().current_count:
            break
        time.sleep(0.02)
    if not client.ready():
        return False, None, [], 0.0
    r.take(N=1000)  # what came before the call is no answer to it
    t0 = time.monotonic()
    header = client.send(request)
    response, latency = None, 0.0
    got: list[str] = []
    end = t0 + answer_s
    while True:  # the response and the answers, read as they come (the reader keeps few)
        if response is None:
            response = client.response(header)
            if response is not None and not got:
                latency = time.monotonic() - t0
        for sample in r.take(N=64):
            text = answer(sample)
            if text is not None:
                got.append(text)
                latency = time.monotonic() - t0
        done = got and final(got[-1])
        if (done and response is not None) or time.monotonic() >= end:
            break
        if response is not None and not response.success and not got:
            end = min(end, time.monotonic() + REFUSED_GRACE_S)  # an answer may still come
        time.sleep(0.002)
    return True, response, got, latency


def call_services(
    nodes: list[str],
    service: Service,
    request: Any,
    wait_s: float = 3.0,
    answer_s: float = 3.0,
    domain_id: int = 0,
    again: Callable[[Any], bool] = lambda response: False,
    tries: int = 20,
    dp: Any = None,
) -> dict[str, tuple[Any | None, float]]:
    """Call ``service`` of each of ``nodes`` that offers it: once one is ready (within
    ``wait_s``), the others have :data:`SETTLE_S` more; a node whose response ``again``
    holds for is called again (50 ms apart, at most ``tries`` calls). Returns, per node that
    offered it, its last response (None: none within ``answer_s``) and the seconds its last
    call took. ``dp``: a participant of the caller's to use (default: a new one)."""
    dp = dp if dp is not None else participant(domain_id)
    clients = {n: ServiceClient(dp, f"/{n}/{service.name}", service) for n in nodes}
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        if all(c.ready() for c in clients.values()):
            break
        if any(c.ready() for c in clients.values()):
            end = min(end, time.monotonic() + SETTLE_S)
        time.sleep(0.02)
    out: dict[str, tuple[Any | None, float]] = {}
    for name, client in clients.items():
        for k in range(tries if client.ready() else 0):
            if k:
                time.sleep(0.05)
            t0 = time.monotonic()
            response = client.call(request, answer_s)
            out[name] = (response, time.monotonic() - t0)
            if response is None or not again(response):
                break
    return out
