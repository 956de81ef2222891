"""``hydro tune-live``: change tunable parameters of a running node, as ``ros2 param set``
does, through the node's ``set_parameters_atomically`` service over DDS (no ROS 2 needed)."""

from __future__ import annotations

import argparse
from typing import Any

from ..ui import console

__all__ = ["register"]


def _changes(pairs: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` pairs, each value read as a params file's (``20``, ``2e-7``, ``[1, 2]``)."""
    from hydro_runtime.params_file import parse_value

    out: dict[str, Any] = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or not name or not text:
            raise ValueError(f"{pair!r}: expected NAME=VALUE, e.g. kp_1_s=20.0")
        out[name] = parse_value(text)
    return out


def cmd_tune_live(args: argparse.Namespace) -> int:
    """Set the parameters all at once or none (the node's own check); print its answer."""
    from hydro_runtime.dds.config import domain_id
    from hydro_runtime.dds.oneshot import call_services
    from hydro_runtime.messages import parameter_value, typestore
    from hydro_runtime.services import PARAMETER_SERVICES

    try:
        changes = _changes(args.changes)
    except ValueError as exc:
        console.print(f"[red]{exc}[/red]")
        return 2
    service = next(s for s in PARAMETER_SERVICES if s.name == "set_parameters_atomically")
    types = typestore().types
    param_t = types["rcl_interfaces/msg/Parameter"]
    request = types[service.request_type](
        parameters=[param_t(name=k, value=parameter_value(v)) for k, v in changes.items()]
    )
    node = args.node.lstrip("/")
    answers = call_services([node], service, request, args.wait, args.wait, domain_id())
    said = ", ".join(f"{k} = {v}" for k, v in changes.items())
    if node not in answers:
        console.print(f"[red]no node /{node} offers its parameters within {args.wait:g} s: is "
                      "the graph running (ROS_DOMAIN_ID, CYCLONEDDS_URI)?[/red]")  # fmt: skip
        return 1
    response, took_s = answers[node]
    if response is None:
        console.print(f"[red]/{node}: no answer within {args.wait:g} s[/red]")
        return 1
    if not response.result.successful:
        console.print(f"[red]/{node}: refused, nothing changed: {response.result.reason}[/red]")
        return 1
    console.print(f"/{node}: {said} taken ({1e3 * took_s:.0f} ms)")
    return 0


def register(sub: Any) -> None:
    """Add ``hydro tune-live`` to the CLI's subparsers."""
    p = sub.add_parser(
        "tune-live",
        help="change tunable parameters of a running node (gains, LQR weights, envelope)",
        description="Sets NAME=VALUE on a running node through its parameter services, all "
        "of them or none, as `ros2 param set` does (docs/ros2.md): the servo's Kp, Tr, Td, "
        "Ki; the balancer's gains, LQR weights and force limit; the CAN driver's envelope. "
        "Each is checked against its range; a read-only or out-of-range value is refused "
        "with the reason (exit 1). The node logs the change and the bag records it.",
    )
    p.add_argument("node", help="the node's name, e.g. force_servo, balancer, can_driver")
    p.add_argument("changes", nargs="+", metavar="NAME=VALUE", help="e.g. kp_1_s=20.0")
    p.add_argument("--wait", type=float, default=3.0, help="wait this long for the node [s]")
    p.set_defaults(func=cmd_tune_live)
