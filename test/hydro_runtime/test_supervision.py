"""A node whose supervisor is gone stops (as on SIGTERM) instead of running on at 1 kHz,
re-parented to init."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil

from hydro_runtime.supervision import ParentWatch

from ..conftest import PARAMS, REPO

BIN = Path(sys.executable).parent


def test_the_watch_sees_its_own_parent_and_looks_no_more_often_than_asked():
    w = ParentWatch(every_ns=100)
    assert w.parent == os.getppid()
    assert not w.gone(0)  # the parent is there
    w.parent = -1  # as if it had gone: the process now has another parent
    assert not w.gone(50)  # not looked at again before 100 ns
    assert w.gone(100)


def test_a_node_stops_when_the_process_that_started_it_is_killed(tmp_path):
    """On hydro's DDS transport (rclpy's loop: test_ros2, SIGTERM to ``ros2 launch``)."""
    log = tmp_path / "node.log"
    log.write_text("")  # there before the shell's redirection opens it (a race otherwise)
    env = dict(
        os.environ,
        HYDRO_TRANSPORT="dds",
        ROS_DOMAIN_ID="87",
        CYCLONEDDS_URI=(REPO / "config" / "cyclonedds.xml").as_uri(),
    )
    # a shell starts the node and waits for it: the shell is the node's supervisor
    shell = subprocess.Popen(
        [
            "sh",
            "-c",
            f'"{BIN / "balancer"}" --ros-args --params-file "{PARAMS}" >"{log}" 2>&1 & '
            "echo $!; wait",
        ],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert shell.stdout is not None
    node = psutil.Process(int(shell.stdout.readline()))
    try:
        end = time.monotonic() + 60
        while "ready" not in log.read_text() and time.monotonic() < end:
            assert node.is_running(), log.read_text()
            time.sleep(0.1)
        assert "ready" in log.read_text(), log.read_text()
        shell.send_signal(signal.SIGKILL)
        shell.wait()
        t0 = time.monotonic()
        node.wait(timeout=30)  # it stops by itself
        took = time.monotonic() - t0
    finally:
        if node.is_running():
            node.kill()
    assert f"its supervisor (pid {shell.pid}) is gone: stopping" in log.read_text()
    assert took < 30
