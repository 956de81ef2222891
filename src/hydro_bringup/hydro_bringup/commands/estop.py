"""``hydro estop`` and ``hydro arm``: one message to a running graph over DDS."""

from __future__ import annotations

import argparse
import os
from typing import Any

from ..ui import console

__all__ = ["register"]


def cmd_estop(args: argparse.Namespace) -> int:
    """Press (or release, or reset) the e-stop of a running graph over DDS; ``hydro arm``."""
    from hydro_runtime import messages as m
    from hydro_runtime import topics as T
    from hydro_runtime.dds.oneshot import publish_once

    if args.command == "arm":
        items = [(T.ARM, m.empty_msg())]
        what = "arm requested: the driver enables the valve once its checks pass (/diagnostics)"
    elif args.reset:
        items = [(T.ESTOP, m.bool_msg(False)), (T.ESTOP_RESET, m.empty_msg())]
        what = "e-stop released and reset"
    elif args.release:
        items = [(T.ESTOP, m.bool_msg(False))]
        what = "e-stop released (the valve stays safe until `hydro estop --reset`)"
    else:
        items = [(T.ESTOP, m.bool_msg(True))]
        what = "e-stop pressed: every node that drives the valve latches its safe state"
    matched = publish_once(items, args.wait, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    if not all(matched.values()):
        console.print(
            f"[red]no node listens on {', '.join(k for k, v in matched.items() if not v)} "
            f"within {args.wait:g} s: is the graph running (ROS_DOMAIN_ID, CYCLONEDDS_URI)?[/red]"
        )
        return 1
    console.print(f"{what} ({', '.join(f'{k}: {v} readers' for k, v in matched.items())})")
    return 0


def register(sub: Any) -> None:
    """Add ``hydro estop`` and ``hydro arm`` to the CLI's subparsers."""
    p = sub.add_parser(
        "estop",
        help="press, release or reset the e-stop of a running graph",
        description="Publishes /rig/estop (true: the valve side latches its safe state). "
        "--release publishes false; --reset publishes false, then /rig/estop_reset, which "
        "releases the latch and restarts the servo bumplessly.",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--release", action="store_true", help="release the e-stop (stays latched)")
    g.add_argument("--reset", action="store_true", help="release and reset: control resumes")
    p.add_argument("--wait", type=float, default=3.0, help="wait this long for the nodes [s]")
    p.set_defaults(func=cmd_estop)

    p = sub.add_parser(
        "arm",
        help="arm the rig: the CAN driver enables the valve once every device is alive and "
        "the pressures are in their window",
    )
    p.add_argument("--wait", type=float, default=3.0, help="wait this long for the driver [s]")
    p.set_defaults(func=cmd_estop, reset=False, release=False)
