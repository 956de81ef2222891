"""``hydro view``: join a running graph as one more process and serve it to Foxglove
(:mod:`hydro_bringup.viewer.node`), until Ctrl-C."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from typing import Any

from ..ui import console

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    from hydro_runtime.entry import run_node

    from ..setups import params_paths
    from ..viewer import how_to_open
    from ..viewer.node import ViewerNode
    from .common import _overrides

    argv = ["--ros-args"]
    for path in params_paths(args.params):
        argv += ["--params-file", str(path)]
    argv += ["-p", f"host:={args.host}", "-p", f"port:={args.port}"]
    argv += ["-p", f"max_rate_hz:={args.max_rate_hz}"]
    for key, value in _overrides(args.set).get("viewer", {}).items():
        argv += ["-p", f"{key}:={value}"]
    os.environ["HYDRO_TRANSPORT"] = args.transport
    url = f"ws://{args.host}:{args.port}"
    console.print(how_to_open(url) + "; Ctrl-C stops the viewer, not the graph")
    return run_node(ViewerNode, argv)


def register(sub: Any, add_setup_args: Callable[[argparse.ArgumentParser], None]) -> None:
    """``hydro view`` on the subcommand parser ``sub``."""
    p = sub.add_parser("view", help="serve a running graph to Foxglove (WebSocket)")
    p.add_argument("--host", default="127.0.0.1", help="address the server listens on")
    p.add_argument("--port", type=int, default=8765, help="its TCP port")
    p.add_argument(
        "--max-rate-hz", type=float, default=0.0, help="decimate each topic (0: every message)"
    )
    p.add_argument(
        "--transport",
        choices=("dds", "rclpy"),
        default="dds",
        help="join over hydro's DDS transport or as a ROS 2 node (ROS 2 sourced)",
    )
    add_setup_args(p)
    p.set_defaults(func=run)
