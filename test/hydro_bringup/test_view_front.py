"""The viewer's server admits every client of the Foxglove WebSocket protocol: those that
offer the spec's subprotocol name (foxglove.websocket.v1) and those that offer the SDK's
(foxglove.sdk.v1), run with @foxglove/ws-protocol's own client from npm; the handshake
answers each client with the name it asked for; anything else is refused."""

from __future__ import annotations

import contextlib
import itertools
import threading
import time

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets.sync.client")


from websockets.exceptions import InvalidStatus  # noqa: E402

from hydro_bringup.viewer.core import FoxgloveView  # noqa: E402
from hydro_bringup.viewer.front import (  # noqa: E402
    SDK_SUBPROTOCOL,
    SPEC_SUBPROTOCOL,
    rewrite_protocol,
)
from hydro_runtime import messages as m  # noqa: E402
from hydro_runtime import topics as T  # noqa: E402
from hydro_runtime.cdr import encoder_for  # noqa: E402

from ..foxglove_js import finish_js_client, start_js_client  # noqa: E402

RATE_HZ = 500.0


@pytest.fixture
def view():
    """A viewer serving /rig/pressure/cap at 500 Hz from a thread (the pressure is the
    sample's index in kPa, so a client's decoding can be checked)."""
    v = FoxgloveView([T.CAP_PRESSURE], None, port=0, name="front test")
    enc = encoder_for(T.CAP_PRESSURE.msgtype)
    stop = threading.Event()

    def feed() -> None:
        i = 0
        while not stop.is_set():
            t = time.time_ns()
            v.log(T.CAP_PRESSURE.name, enc(m.fluid_pressure(t, "cap", 1e3 * i)), t)
            i += 1
            time.sleep(1 / RATE_HZ)

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    yield v
    stop.set()
    th.join()
    v.stop()


@pytest.mark.parametrize("subprotocol", [SPEC_SUBPROTOCOL, SDK_SUBPROTOCOL])
def test_foxglove_js_client_of_either_name_subscribes_and_decodes(view, subprotocol):
    url = f"ws://127.0.0.1:{view.port}"
    res = finish_js_client(start_js_client(url, subprotocol, T.CAP_PRESSURE.name, 3.0))
    assert res["returncode"] == 0 and res["error"] is None, res
    assert res["subprotocol"] == subprotocol  # answered with the name it asked for
    assert res["server"] == "front test"
    assert res["schemaName"] == T.CAP_PRESSURE.msgtype
    stamps, kpa = res["stamps_ns"], [p / 1e3 for p in res["pressures_pa"]]
    assert len(stamps) > 100  # a stream: seconds of a 500 Hz feed after the subscription
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    # samples of the feed (the SDK may drop for a client that falls behind), in order
    assert all(k.is_integer() for k in kpa)
    assert all(b - a >= 1.0 for a, b in itertools.pairwise(kpa))
    assert view.front.admitted[subprotocol] >= 1


def test_a_client_offering_neither_name_is_refused_and_the_others_stay(view):
    url = f"ws://127.0.0.1:{view.port}"
    good = start_js_client(url, SPEC_SUBPROTOCOL, T.CAP_PRESSURE.name, 3.0)
    with pytest.raises(InvalidStatus) as err:
        websockets.connect(url, subprotocols=["foxglove.websocket.v2"], open_timeout=5)
    assert err.value.response.status_code == 400
    res = finish_js_client(good)
    assert res["returncode"] == 0 and len(res["stamps_ns"]) > 100, res


def test_an_independent_client_offering_both_gets_one_it_offered(view):
    """python-websockets checks the server's answer against what it offered."""
    for offered in ([SPEC_SUBPROTOCOL], [SDK_SUBPROTOCOL], [SPEC_SUBPROTOCOL, SDK_SUBPROTOCOL]):
        with websockets.connect(
            f"ws://127.0.0.1:{view.port}", subprotocols=offered, open_timeout=5
        ) as ws:
            assert ws.subprotocol in offered
            assert '"serverInfo"' in ws.recv(timeout=5)


def test_rewrite_protocol_replaces_every_protocol_header_and_keeps_the_rest():
    head = (b"GET / HTTP/1.1\r\nHost: x\r\nsec-websocket-protocol: a, b\r\n"
            b"Sec-WebSocket-Protocol: c\r\nUpgrade: websocket\r\n\r\n")  # fmt: skip
    out = rewrite_protocol(head, SDK_SUBPROTOCOL)
    assert out == (b"GET / HTTP/1.1\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n"
                   b"Host: x\r\nUpgrade: websocket\r\n\r\n")  # fmt: skip


def test_the_front_reports_a_port_in_use():
    first = FoxgloveView([T.CAP_PRESSURE], None, port=0)
    try:
        with pytest.raises(OSError):
            FoxgloveView([T.CAP_PRESSURE], None, port=first.port)
    finally:
        first.stop()


def test_stopping_with_clients_connected_ends_them_cleanly(caplog):
    """The viewer's stop (Ctrl-C of a launch) with clients still connected: each sees the
    connection end, and asyncio reports no exception (a cancelled connection task)."""
    import logging

    from websockets.exceptions import ConnectionClosed

    caplog.set_level(logging.DEBUG, logger="asyncio")
    v = FoxgloveView([T.CAP_PRESSURE], None, port=0)
    with contextlib.ExitStack() as stack:
        clients = [
            stack.enter_context(websockets.connect(f"ws://127.0.0.1:{v.port}",
                                                   subprotocols=[name], open_timeout=5))
            for name in (SPEC_SUBPROTOCOL, SDK_SUBPROTOCOL)
        ]  # fmt: skip
        for ws in clients:
            assert '"serverInfo"' in ws.recv(timeout=5)
        v.stop()
        for ws in clients:
            with pytest.raises(ConnectionClosed):
                while True:
                    ws.recv(timeout=5)
    assert not [r for r in caplog.records if r.name == "asyncio" and r.levelno >= logging.ERROR]
