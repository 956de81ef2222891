"""``hydro estop`` and ``hydro arm`` against a running graph over DDS: the e-stop topic (the
input a hardware button drives) and each valve side's e-stop and reset services, whose
answers are printed; ``hydro arm`` is the CAN driver's lifecycle ``activate``."""

from __future__ import annotations

import argparse
import json
from typing import Any

from hydro_runtime.services import ESTOP_RESET_SERVICE, ESTOP_SERVICE, Service

from ..ui import console

__all__ = ["register"]


def cmd_estop(args: argparse.Namespace) -> int:
    """Press (or release, or reset) the e-stop of a running graph over DDS; ``hydro arm``."""
    from hydro_runtime.dds.config import domain_id
    from hydro_runtime.dds.oneshot import publish_once
    from hydro_runtime.dds.operator import operator_messages

    if args.command == "arm":
        return _arm(args)
    if args.reset:
        items = operator_messages("release")
        what = "e-stop released"
    elif args.release:
        items = operator_messages("release")
        what = "e-stop released (the valve stays safe until `hydro estop --reset`)"
    else:
        items = operator_messages("estop")
        what = "e-stop pressed: every node that drives the valve latches its safe state"
    written: dict[str, int] = {}
    matched = publish_once(items, args.wait, domain_id=domain_id(),
                           written_ns=written)  # fmt: skip
    if args.json:
        print(json.dumps({"matched_readers": matched, "written_ns": written}), flush=True)
    if not all(matched.values()):
        console.print(
            f"[red]no node listens on {', '.join(k for k, v in matched.items() if not v)} "
            f"within {args.wait:g} s: is the graph running (ROS_DOMAIN_ID, CYCLONEDDS_URI)?[/red]"
        )
        return 1
    console.print(f"{what} ({', '.join(f'{k}: {v} readers' for k, v in matched.items())})")
    if args.reset:
        return _valve_sides(args, ESTOP_RESET_SERVICE, "reset")
    if args.release:
        return 0
    return _valve_sides(args, ESTOP_SERVICE, "e-stop")


def _valve_sides(args: argparse.Namespace, service: Service, what: str) -> int:
    """Call ``service`` (e-stop or reset) of each valve side and print its answer and
    latency; exit 1 when one refused, none answered or none offers it."""
    from hydro_runtime.dds.config import domain_id
    from hydro_runtime.dds.oneshot import call_services
    from hydro_runtime.messages import typestore
    from hydro_runtime.valve_side import UNDER_WAY, VALVE_SIDE_NODES

    request = typestore().types[service.request_type]()
    # a valve resetting its own fault first answers "under way": asked again until done
    answers = call_services(
        list(VALVE_SIDE_NODES),
        service,
        request,
        args.wait,
        args.wait,
        domain_id(),
        again=lambda r: r.message.startswith(UNDER_WAY),
    )
    if not answers:
        console.print(f"[red]no valve side offers its {service.name} service within "
                      f"{args.wait:g} s[/red]")  # fmt: skip
        return 1
    code = 0
    for node, (response, took_s) in answers.items():
        if response is None:
            console.print(f"[red]{node}: no answer within {args.wait:g} s[/red]")
            code = 1
        elif response.success:
            console.print(f"{node}: {response.message} ({1e3 * took_s:.0f} ms)")
        else:
            console.print(f"[red]{node}: {what} {response.message} ({1e3 * took_s:.0f} ms)[/red]")
            code = 1
    return code


def _arm(args: argparse.Namespace) -> int:
    """``hydro arm``: the CAN driver's lifecycle ``activate`` (one arm request); exit 0 once
    the valve follows the servo, 1 when the driver refused (its reason, from its answer on
    /diagnostics), did not answer or did not get to ACTIVE."""
    from hydro_runtime import topics as T
    from hydro_runtime.dds.config import domain_id, participant
    from hydro_runtime.dds.oneshot import call_answered
    from hydro_runtime.lifecycle import ACTIVATE, ACTIVE, STATES
    from hydro_runtime.messages import typestore
    from hydro_runtime.services import CHANGE_STATE
    from hydro_runtime.valve_side import ARMING_NODE

    def answer(sample: Any) -> str | None:
        for status in sample.status:
            if status.name == T.ARM_ANSWER:
                return str(status.message)
        return None

    types = typestore().types
    request = types[CHANGE_STATE.request_type](
        transition=types["lifecycle_msgs/msg/Transition"](id=ACTIVATE, label="activate")
    )
    node = f"/{ARMING_NODE}"
    dp = participant(domain_id())  # one for both calls: get_state below needs no new discovery
    ready, response, answers, latency_s = call_answered(
        f"{node}/{CHANGE_STATE.name}",
        CHANGE_STATE,
        request,
        T.DIAGNOSTICS,
        answer,
        lambda text: text != T.ARM_GRANTED,  # granted: the walk to ACTIVE follows
        args.wait,
        args.answer_s,
        dp=dp,
    )
    if not ready:
        console.print(
            f"[red]no CAN driver offers {node}/{CHANGE_STATE.name} within {args.wait:g} s: "
            "is the rig graph running (ROS_DOMAIN_ID, CYCLONEDDS_URI)?[/red]"
        )
        return 1
    took = f"({1e3 * latency_s:.0f} ms)"
    last = answers[-1] if answers else ""
    if response is None and not answers:
        console.print(f"[red]no answer from the CAN driver within {args.answer_s:g} s[/red]")
        return 1
    if last == T.ARMED:
        console.print(f"{last} {took}")
        return 0
    if last == T.ARM_GRANTED:
        console.print(
            f"[red]{last}, but the valve did not report ACTIVE within {args.answer_s:g} s "
            f"{took}[/red]"
        )
        return 1
    if response is not None and not response.success and not last:
        # activate is offered from inactive only (as rclcpp): an armed driver refuses it
        state = _lifecycle_state(args, ARMING_NODE, dp)
        if state == ACTIVE:
            console.print(f"{T.ARMED} (already: lifecycle state active)")
            return 0
        last = f"refused: activate is not offered in lifecycle state {STATES.get(state, '?')}"
    console.print(f"[red]arm {last or 'unanswered'} {took}[/red]")
    return 1


def _lifecycle_state(args: argparse.Namespace, node: str, dp: Any) -> int | None:
    """``node``'s lifecycle state id (None: no answer), asked on the participant ``dp``."""
    from hydro_runtime.dds.oneshot import call_services
    from hydro_runtime.messages import typestore
    from hydro_runtime.services import GET_STATE

    request = typestore().types[GET_STATE.request_type]()
    answers = call_services([node], GET_STATE, request, args.wait, args.answer_s, dp=dp)
    response = answers.get(node, (None, 0.0))[0]
    return None if response is None else int(response.current_state.id)


def register(sub: Any) -> None:
    """Add ``hydro estop`` and ``hydro arm`` to the CLI's subparsers."""
    p = sub.add_parser(
        "estop",
        help="press, release or reset the e-stop of a running graph",
        description="Publishes /rig/estop (true: the valve side latches its safe state), then "
        "calls each valve side's estop service and prints the state it reached and the "
        "latency (exit 1 when none answers). --release publishes false; --reset publishes "
        "false, then calls each valve side's estop_reset service and prints its answer: the "
        "latch released (the servo restarts bumplessly; the CAN driver stays disarmed) or "
        "why not (exit 1).",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--release", action="store_true", help="release the e-stop (stays latched)")
    g.add_argument("--reset", action="store_true", help="release and reset: control resumes")
    p.add_argument("--wait", type=float, default=3.0, help="wait this long for the nodes [s]")
    p.add_argument("--json", action="store_true",
                   help="print the readers matched and each message's write time [ns, wall "
                   "clock] as JSON on stdout")  # fmt: skip
    p.set_defaults(func=cmd_estop)

    p = sub.add_parser(
        "arm",
        help="arm the rig: the CAN driver enables the valve if every device is alive and "
        "the pressures are in their window, else refuses (one request, never kept pending)",
        description="Calls the CAN driver's lifecycle change_state (activate, as `ros2 "
        "lifecycle set /can_driver activate`) once and waits for its answer on /diagnostics: "
        "exit 0 once the valve follows the servo (ACTIVE), 1 when refused (the reason is "
        "printed), unanswered or not ACTIVE in time.",
    )
    p.add_argument("--wait", type=float, default=3.0, help="wait this long for the driver [s]")
    p.add_argument("--answer-s", type=float, default=3.0, help="wait this long for its answer [s]")
    p.set_defaults(func=cmd_estop, reset=False, release=False, json=False)
