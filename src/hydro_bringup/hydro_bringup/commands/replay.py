"""``hydro replay BAG``: republish a bag over DDS with its recorded timing, or (``--view``)
into the Foxglove viewer."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.markup import escape

from ..ui import console, progress
from . import launch
from .common import (
    _positive,
    find_bag,
    say_damaged,
)

__all__ = ["register"]


def cmd_replay(args: argparse.Namespace) -> int:
    from hydro_runtime.dds.config import domain_id
    from hydro_runtime.dds.replay import LiveRigError, replay

    bag, why = find_bag(Path(args.bag))
    if bag is None:
        console.print(f"[red]{escape(why)}[/red]", soft_wrap=True)
        return 2
    damaged: list[Any] = []
    if args.view:
        return _replay_view(args, bag, damaged)
    try:
        with progress() as prog:
            task = prog.add_task(f"replaying {bag} at x{args.rate:g}", total=1.0)
            res = replay(
                bag,
                args.rate,
                args.topics or None,
                args.wait,
                lambda x: prog.update(task, completed=x),
                domain_id(),
                damaged,
            )
    except (LiveRigError, ValueError) as exc:
        console.print(f"[red]{exc}[/red]")
        return 2
    if res.held:
        console.print(f"kept back (name them with --topics to replay them): {', '.join(res.held)}")
    console.print(
        f"published {res.sent} messages in {res.wall_s:.2f} s, at most "
        f"{1e3 * res.late_max_s:.1f} ms behind the recorded timing"
    )
    say_damaged(damaged)
    return 1 if damaged else 0


def _replay_view(args: argparse.Namespace, bag: Path, damaged: list[Any]) -> int:
    """``hydro replay BAG --view``: the bag into the Foxglove viewer, no DDS."""
    from ..viewer import how_to_open
    from ..viewer.replay import replay_into_view

    url = f"ws://{args.view_host}:{args.view_port}"
    console.print(how_to_open(url) + "; play/pause and seek from Foxglove's playback bar")
    try:
        with progress() as prog:
            task = prog.add_task(f"{bag} -> {url} at x{args.rate:g}", total=1.0)
            res = replay_into_view(
                bag,
                args.rate,
                args.view_host,
                args.view_port,
                args.max_rate_hz,
                lambda x: prog.update(task, completed=x),
                damaged,
            )
    except KeyboardInterrupt:
        console.print("[yellow]stopped[/yellow]")
        return 130
    if args.json:
        print(json.dumps(res))
    else:
        console.print(
            f"served {res['messages']} messages of {res['bag_s']:.2f} s of bag in "
            f"{res['wall_s']:.2f} s"
        )
    say_damaged(damaged)
    return 1 if damaged else 0


def register(sub: Any) -> None:
    """``hydro replay`` on the subcommand parser ``sub``."""
    p = sub.add_parser(
        "replay", help="republish a bag over DDS with its recorded timing (--view: to Foxglove)"
    )
    p.add_argument("bag", help="rosbag2 directory")
    p.add_argument("--rate", type=_positive, default=1.0, help="time scale (2 = twice as fast)")
    p.add_argument(
        "--topics",
        nargs="*",
        default=None,
        help="only these topics; without it every topic but the rig's samples and operator "
        "topics (/rig/*), /valve/command, /servo/force_ref and /diagnostics, which a live "
        "graph would act on. A replay is refused while a valve-side node is on the domain",
    )
    p.add_argument(
        "--wait",
        type=float,
        default=2.0,
        help="wait up to this long [s] for subscribers before playing",
    )
    launch.add_view_args(p)
    p.add_argument("--json", action="store_true", help="--view: print what was served as JSON")
    p.set_defaults(func=cmd_replay)
