"""``hydro operator``: a resident operator console on a running graph. Its DDS writers stay
matched, so e-stop, reset and arm are each one write: from the key to Enable = 0 on the bus
in milliseconds, however busy the machine (``hydro estop`` must start a process first). It
also beats the dead-man heartbeat (``operator_heartbeat_timeout_s``) while it runs."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

__all__ = ["register"]

#: what a line on stdin asks for
COMMANDS = {"e": "estop", "estop": "estop", "": "estop", "r": "reset", "reset": "reset",
            "a": "arm", "arm": "arm", "q": "quit", "quit": "quit"}  # fmt: skip


def _say(args: argparse.Namespace, event: str, **fields: Any) -> None:
    if args.json:
        print(json.dumps({"event": event, **fields}), flush=True)
    else:
        extra = " ".join(f"{k}={v}" for k, v in fields.items() if k != "t_ns")
        print(f"{time.strftime('%H:%M:%S')} {event} {extra}".rstrip(), flush=True)


def cmd_operator(args: argparse.Namespace) -> int:
    """Read commands from stdin until ``q`` or end of input; beat the heartbeat meanwhile."""
    from hydro_runtime.dds.config import domain_id
    from hydro_runtime.dds.operator import OperatorLink

    link = OperatorLink(domain_id())
    end = time.monotonic() + args.wait
    while time.monotonic() < end and not link.matched()["/rig/estop"]:
        time.sleep(0.02)
    matched = link.matched()
    if not matched["/rig/estop"]:
        _say(args, "no graph", why=f"no reader of /rig/estop within {args.wait:g} s")
        return 1
    stop = threading.Event()
    if args.heartbeat_hz > 0:

        def beat() -> None:
            while not stop.wait(1.0 / args.heartbeat_hz):
                link.send("beat")

        threading.Thread(target=beat, daemon=True).start()
    if not args.json:
        print("keys: Enter or e = e-stop, r = release and reset, a = arm, q = quit", flush=True)
    _say(args, "ready", readers=matched["/rig/estop"])
    try:
        for line in sys.stdin:
            what = COMMANDS.get(line.strip().lower())
            if what is None:
                _say(args, "unknown", line=line.strip())
                continue
            if what == "quit":
                break
            t_ns = link.send(what)
            _say(args, what, t_ns=t_ns)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
    return 0


def register(sub: Any) -> None:
    """Add ``hydro operator`` to the CLI's subparsers."""
    p = sub.add_parser(
        "operator",
        help="a resident operator console: e-stop, reset and arm at a key, no start-up delay",
        description="Joins the graph on ROS_DOMAIN_ID once, keeps its writers matched and "
        "reads a command per line from stdin: Enter or e presses the e-stop, r releases and "
        "resets it, a arms, q quits. While it runs it beats /rig/operator_heartbeat (the "
        "dead-man, when the valve side has operator_heartbeat_timeout_s set): quitting it "
        "or losing it then latches the e-stop.",
    )
    p.add_argument("--wait", type=float, default=10.0, help="wait this long for the graph [s]")
    p.add_argument("--heartbeat-hz", type=float, default=10.0,
                   help="dead-man heartbeat rate (0: none)")  # fmt: skip
    p.add_argument(
        "--json",
        action="store_true",
        help="one JSON line per event, with each command's write instant [ns]",
    )
    p.set_defaults(func=cmd_operator)
