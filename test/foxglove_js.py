"""Runs ``test/js/foxglove_client.js``: @foxglove/ws-protocol's ``FoxgloveClient`` (the
protocol's own TypeScript client, installed by ``make js`` from test/js/package-lock.json)
against a Foxglove WebSocket server. Skips, saying why, where node or the package is not
there."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

__all__ = ["JS_CLIENT", "finish_js_client", "start_js_client"]

JS_DIR = Path(__file__).resolve().parent / "js"
JS_CLIENT = JS_DIR / "foxglove_client.js"


def _require_js() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node not found: Foxglove's JS client cannot run here")
    if not (JS_DIR / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        pytest.skip("test/js/node_modules missing: `make js` installs Foxglove's JS client")
    return node


def start_js_client(url: str, subprotocol: str, topic: str, seconds: float) -> subprocess.Popen:
    """Start the client: it offers only ``subprotocol``, subscribes to ``topic`` (a
    sensor_msgs/FluidPressure topic) and prints its JSON line after ``seconds``."""
    node = _require_js()
    return subprocess.Popen(
        [node, str(JS_CLIENT), url, subprotocol, topic, str(seconds)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def finish_js_client(proc: subprocess.Popen, timeout_s: float = 120.0) -> dict[str, Any]:
    """The client's JSON line (stamps as ints) and its exit status as ``returncode``."""
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
    lines = stdout.strip().splitlines()
    assert lines, f"the JS client printed nothing (exit {proc.returncode}): {stderr[-2000:]}"
    res = json.loads(lines[-1])
    res["stamps_ns"] = [int(s) for s in res["stamps_ns"]]
    res["returncode"] = proc.returncode
    return res
