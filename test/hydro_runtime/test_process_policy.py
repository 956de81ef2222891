"""The process policy: settings of the nodes one process hosts, and the CPU wake-up latency
request held for the process's lifetime (Linux PM QoS)."""

from __future__ import annotations

import os
import struct
import subprocess
import sys

import pytest

from hydro_runtime import process_policy
from hydro_runtime.process_policy import apply_process_policy, process_settings

_QOS = "/dev/cpu_dma_latency"


def test_a_process_takes_the_highest_priority_and_the_smallest_latency_asked():
    assert process_settings([{}, {"rt_priority": 0}]) == (0, -1)
    nodes = [
        {"rt_priority": 30, "cpu_wakeup_latency_us": 50},
        {"rt_priority": 10, "cpu_wakeup_latency_us": -1},
        {"rt_priority": 20, "cpu_wakeup_latency_us": 0},
    ]
    assert process_settings(nodes) == (30, 0)
    assert process_settings(nodes[:2]) == (30, 50)


def test_an_unavailable_request_is_a_warning_not_an_error(monkeypatch, capsys):
    monkeypatch.setattr(process_policy, "_PM_QOS", "/nonexistent/cpu_dma_latency")
    warnings = apply_process_policy("servo", 0, 0)
    assert len(warnings) == 1 and "CPU wake-up latency 0 us not requested" in warnings[0]
    assert "[warn] [servo] CPU wake-up latency" in capsys.readouterr().out


def _current_us() -> int:
    with open(_QOS, "rb") as f:
        return struct.unpack("i", f.read(4))[0]


@pytest.mark.skipif(
    not os.access(_QOS, os.R_OK | os.W_OK), reason=f"{_QOS} not accessible (not root?)"
)
def test_the_request_holds_while_the_process_lives_and_ends_with_it():
    """The request is system-wide: it asks for 1 us less than what is in force (with no other
    request: 2000 s), the largest value whose effect can be seen, and the process exits as
    soon as it has been seen."""
    before = _current_us()
    if before <= 1:
        pytest.skip(f"another process holds a CPU wake-up latency request of {before} us")
    ask = before - 1
    code = (
        "import struct, sys\n"
        "from hydro_runtime.process_policy import apply_process_policy\n"
        f"assert apply_process_policy('t', 0, {ask}) == []\n"
        f"print(struct.unpack('i', open('{_QOS}', 'rb').read(4))[0], flush=True)\n"
        "sys.stdin.readline()\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert p.stdout is not None and p.stdin is not None
        seen = int(p.stdout.readline())
        now = _current_us()  # for every process: the request is system-wide
        p.stdin.close()
        assert p.wait(timeout=10) == 0
    finally:
        p.kill()
    # in force while the process ran (or a smaller one another process took meanwhile)
    assert seen <= ask and now <= ask
    assert _current_us() >= before or _current_us() < ask  # released with the process
