"""``hydro launch sim|rig``: the graph's processes (a container or one per node), the run's
verdict and figures."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from hydro_pendulum.laws import BALANCER_LAWS
from hydro_runtime.config_paths import rig_latch_file
from hydro_servo.kinds import SERVO_KINDS

from ..ui import console
from .common import _add_setup_args, _fmt, _fresh_out, _overrides, _positive, print_summary

__all__ = ["register"]


def cmd_launch(args: argparse.Namespace) -> int:
    from ..analysis import summarize
    from ..experiments.runs import _merge, pendulum_overrides, run_metadata
    from ..launcher import SIM_GRAPH, launch
    from ..setups import load_setup

    refused = _layout(args)
    if refused:
        console.print(f"[red]{refused}[/red]")
        return 2
    if args.target != "sim":
        return cmd_launch_rig(args)
    if args.can_log:
        console.print("[red]--can-log: the sim graph has no CAN bus (hydro launch rig)[/red]")
        return 2
    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    ov = _merge(pendulum_overrides(args.servo, args.theta0, args.law), _overrides(args.set))
    ov = _merge(ov, _no_rt(args, SIM_GRAPH))
    graph, ov = _with_view(args, _processes(args, SIM_GRAPH), ov)
    refused = _keystore(args, graph)
    if refused:
        console.print(f"[red]{escape(refused)}[/red]")
        return 2
    setup = load_setup(args.params, ov)
    custom = run_metadata(
        setup, "pendulum", {"theta0_deg": repr(args.theta0), "transport": args.transport}
    )
    res = launch(
        out,
        graph,
        args.duration,
        ov,
        custom,
        args.params,
        say=lambda text: console.print(escape(text)),
        transport=_transports(args.transport),
        expendable=("viewer",),
        secure=Path(args.secure) if args.secure else None,
    )
    return _report_launch(res, summarize, args, expected_nodes=_names(graph))


def _layout(args: argparse.Namespace) -> str:
    """Settle ``--transport`` and ``--container`` (``--secure``: every node on rclpy, one
    process each); the reason they cannot go together, else ''."""
    if args.secure:
        if args.transport not in (None, "rclpy"):
            return ("--secure runs every node on rclpy (hydro's DDS transport has no DDS "
                    "Security plugins): drop --transport")  # fmt: skip
        if args.container:
            return "--secure: the container runs on hydro's DDS transport: drop --container"
        args.transport = "rclpy"
    args.transport = args.transport or "dds"
    if args.container and args.transport != "dds":
        return "--container runs on the DDS transport: drop --transport"
    if args.container is None:
        args.container = args.transport == "dds"
    return ""


def _keystore(args: argparse.Namespace, graph: Sequence[tuple[str, str, str]]) -> str:
    """``--secure``: why its keystore does not fit ``graph`` ('' if it does; the emulated
    rig, the hardware's stand-in, runs outside it)."""
    if not args.secure:
        return ""
    from hydro_runtime.dds.config import domain_id

    from ..graph import EMULATOR
    from ..security import KeystoreError, check_keystore

    try:
        check_keystore(Path(args.secure), [n for n, *_ in graph if n != EMULATOR[0]], domain_id())
    except KeystoreError as exc:
        return f"--secure: {exc}"
    return ""


def _processes(
    args: argparse.Namespace, graph: Sequence[tuple[str, str, str]]
) -> list[tuple[str, str, str]]:
    """``--container``: the valve side, servo and balancer in one process."""
    from ..graph import contained

    return contained(list(graph)) if args.container else list(graph)


def _names(graph: Sequence[tuple[str, str, str]]) -> list[str]:
    """Each process of ``graph`` and, after a container, the nodes it holds."""
    from ..graph import held_nodes

    out = []
    for entry in graph:
        held = held_nodes(entry)
        out += [entry[0]] if held == [entry[0]] else [entry[0], *held]
    return out


def _with_view(
    args: argparse.Namespace, graph: list[tuple[str, str, str]], ov: dict[str, Any]
) -> tuple[list[tuple[str, str, str]], dict[str, Any]]:
    """``--view``: the Foxglove viewer first in the graph, on --view-host/--view-port."""
    from ..experiments.runs import _merge
    from ..graph import VIEWER
    from ..viewer import how_to_open

    if not args.view:
        return graph, ov
    view = {"host": args.view_host, "port": args.view_port, "max_rate_hz": args.max_rate_hz}
    console.print(how_to_open(f"ws://{args.view_host}:{args.view_port}"))
    return [VIEWER, *graph], _merge(ov, {"viewer": view})


def _transports(choice: str) -> str | dict[str, str]:
    """``--transport``: one for every node, or ``mixed``."""
    if choice != "mixed":
        return choice
    return {"force_servo": "rclpy", "balancer": "rclpy"}


def _no_rt(args: argparse.Namespace, graph: Sequence[tuple[str, str, str]]) -> dict[str, Any]:
    """``--no-rt``: every node of the graph at rt_priority 0, without a CPU wake-up latency
    request."""
    off = {"rt_priority": 0, "cpu_wakeup_latency_us": -1}
    return {name: dict(off) for name, *_ in graph} if args.no_rt else {}


def _report_launch(
    res: Any,
    summarize: Any,
    args: argparse.Namespace,
    expected_nodes: list[str],
    timing_node: str = "plant_sim",
) -> int:
    from ..analysis import load_series
    from ..plots import run_figures
    from ..setups import load_setup
    from ..timing import off_time, timing_figures

    summary: dict[str, Any] = {}
    series = None
    if (res.bag / "metadata.yaml").is_file():
        try:
            series = load_series(res.bag)
            summary = summarize(res.bag, series=series)
        except ValueError as exc:
            console.print(f"[red]bag without samples: {escape(str(exc))}[/red]")
    plant = res.stats.get(timing_node, {})
    for key in ("latency_p50_us", "latency_p99_us", "latency_max_us", "late_fraction"):
        summary[key] = plant.get(key)
    summary["period_jitter_p99_us"] = {
        n: s.get("period_jitter_p99_us") for n, s in res.stats.items()
    }
    summary["cpu_percent"] = {n: round(v, 1) for n, v in res.cpu_percent.items()}
    summary["rss_mb"] = res.rss_mb
    summary["rss_trace_mb"] = res.rss_trace_mb
    summary["plant_ticks"] = plant.get("plant_ticks", plant.get("ticks"))
    summary["control_lost"] = control_lost(res.stats, timing_node, summary.get("message_counts"))
    summary["expected_samples"] = (
        round(args.duration * load_setup(args.params).rate_hz) if args.duration else None
    )
    summary["exit_message"] = res.message
    summary["realtime_factor"] = 1.0
    summary["timing"] = timing_figures(res.stats)
    if res.udp_receive_drops is not None:
        summary["timing"]["udp_receive_drops"] = res.udp_receive_drops
    summary["off_time"] = off_time(summary["timing"])
    summary["latches"], summary["latches_after_end"] = latch_lines(
        res.stats, series.t0_ns if series is not None else None, args.duration
    )
    if bag_incomplete(summary):
        summary["balanced"] = None  # no verdict from a bag that misses samples
    problems = _launch_problems(res, summary)
    summary["problems"] = problems
    summary["warnings"] = _launch_warnings(res, summary)
    (res.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figures = run_figures(series, res.out, summary) if series is not None else []
    if (res.bag / "metadata.yaml").is_file():  # the live run's figures, for `hydro analyze`
        from ..experiments.runs import set_custom

        live = {k: summary[k] for k in _LAUNCH_KEYS if k in summary}
        set_custom(res.bag, {"launch_summary": json.dumps(live)})
    if args.json:
        print(json.dumps(summary))
    else:
        how = "valve side, servo, balancer in one process"
        if not args.container:
            how = "one process per node"
        print_summary(summary, f"hydro launch {args.target} (DDS, {how})")
        table = Table(title="timing")
        for col in ("node", "period jitter p99 \\[us]", "cpu \\[%]"):
            table.add_column(col, justify="right")
        for n in expected_nodes:
            table.add_row(
                n, _fmt(summary["period_jitter_p99_us"].get(n)), _fmt(summary["cpu_percent"].get(n))
            )
        Console().print(table)
        console.print(
            f"latency p50/p99/max \\[us]: {_fmt(summary['latency_p50_us'])} / "
            f"{_fmt(summary['latency_p99_us'])} / {_fmt(summary['latency_max_us'])}"
            f", late_fraction {_fmt(summary['late_fraction'])}"
        )
        console.print(
            f"bag: {res.bag}\nlogs: {res.out / 'logs'}\nsummary: {res.out / 'summary.json'}",
            soft_wrap=True,  # paths stay whole: copied, grepped
        )
        for fig in figures:
            console.print(f"figure: {fig}", soft_wrap=True)
    for line in summary["warnings"]:
        console.print(f"[yellow]warning: {escape(line)}[/yellow]")
    for line in problems:
        console.print(f"[red]{escape(line)}[/red]")
    for line in summary["latches_after_end"]:
        console.print(f"after the run's end: {escape(line)}")
    if summary["off_time"]:
        console.print(
            "[yellow]this run did not keep real time ("
            + escape("; ".join(summary["off_time"]))
            + "): its control outcome says more about this machine than about the code"
            "[/yellow]"
        )
    if res.exit_code:
        return int(res.exit_code)
    if bag_incomplete(summary):
        return EXIT_BAG_INCOMPLETE
    return 1 if problems else 0


#: what only the live run knows (timing, CPU, memory, how it ended), kept in the bag's metadata
_LAUNCH_KEYS = (
    "latency_p50_us",
    "latency_p99_us",
    "latency_max_us",
    "late_fraction",
    "period_jitter_p99_us",
    "cpu_percent",
    "rss_mb",
    "plant_ticks",
    "control_lost",
    "expected_samples",
    "exit_message",
    "realtime_factor",
    "problems",
    "warnings",
    "rss_trace_mb",
    "timing",
    "off_time",
    "latches",
    "latches_after_end",
)

#: a real-time shortfall (late cycles, stale F^d) above this fraction of the run fails it
REALTIME_FAIL_FRACTION = 0.05
#: above this fraction (the real-time target, docs/rig-pc.md) it is reported as a warning
REALTIME_WARN_FRACTION = 0.001


def _realtime_lines(
    res: Any, summary: dict[str, Any], above: float, up_to: float = math.inf
) -> list[str]:
    """A line per real-time shortfall (cycles without a fresh command, samples with a stale
    F^d) whose fraction of the run lies in ``(above, up_to]``."""
    late = summary.get("late_fraction")
    late = late if isinstance(late, float) else 0.0
    stale = res.stats.get("force_servo", {}).get("servo_skipped_stale_ref", 0)
    stale_fraction = stale / max(1, summary.get("samples") or 0)
    out = []
    if above < late <= up_to:
        out.append(f"{100 * late:.2f} % of the valve side's cycles came without a fresh command")
    if above < stale_fraction <= up_to:
        out.append(
            f"the servo found F^d stale for {stale} samples ({100 * stale_fraction:.2f} %) "
            "and stopped commanding for those"
        )
    return out


def control_lost(
    stats: dict[str, dict[str, Any]], valve_side: str, counts: dict[str, int] | None
) -> dict[str, int]:
    """Control-topic messages the nodes published (their own counts) that the bag lacks,
    per topic (empty: every one recorded). A sample the servo skipped as too old is late,
    not lost: it was never published."""
    from hydro_runtime import topics as T

    published: dict[str, int] = {}
    ticks = stats.get(valve_side, {}).get("plant_ticks")
    if ticks is not None:
        for t in T.SENSOR_TOPICS:
            published[t.name] = int(ticks)
    servo = stats.get("force_servo", {})
    if "servo_commands" in servo:
        published[T.VALVE_COMMAND.name] = servo["servo_commands"] + servo.get("servo_stops", 0)
    if "balancer_published" in stats.get("balancer", {}):
        published[T.FORCE_REF.name] = stats["balancer"]["balancer_published"]
    counts = counts or {}
    return {t: n - counts.get(t, 0) for t, n in published.items() if n > counts.get(t, 0)}


def _launch_warnings(res: Any, summary: dict[str, Any]) -> list[str]:
    """Real-time shortfalls past the target but not past the failure limit; control
    messages the recorder lost."""
    out = _realtime_lines(res, summary, REALTIME_WARN_FRACTION, REALTIME_FAIL_FRACTION)
    lost = summary.get("control_lost") or {}
    if lost:
        out.append(
            "published but not in the bag: "
            + ", ".join(f"{n} of {t}" for t, n in sorted(lost.items()))
        )
    drops = (summary.get("timing") or {}).get("udp_receive_drops")
    if drops:
        out.append(
            f"the kernel dropped {drops} UDP datagrams at full socket receive buffers "
            "(a reader starved of CPU; net.core.rmem_max caps the buffer: docs/rig-pc.md)"
        )
    return out


#: the share of the valve side's samples a bag must hold for a control verdict
BAG_COMPLETE_FRACTION = 0.99
#: the exit code of a run whose bag is too incomplete to judge
EXIT_BAG_INCOMPLETE = 4


def bag_incomplete(summary: dict[str, Any]) -> str:
    """ "bag incomplete: N of M samples, cannot judge the control" when the bag holds less
    than :data:`BAG_COMPLETE_FRACTION` of the samples the valve side published ("": it is
    complete enough)."""
    published, recorded = summary.get("plant_ticks"), summary.get("samples") or 0
    if not published or recorded >= BAG_COMPLETE_FRACTION * published:
        return ""
    return (
        f"bag incomplete: {recorded} of {published} samples recorded, cannot judge the "
        "control (the recorder fell behind or failed)"
    )


def latch_lines(
    stats: dict[str, dict[str, Any]], t0_ns: int | None, end_s: float | None = None
) -> tuple[list[str], list[str]]:
    """Each latch of the valve side (an e-stop, a fault), when and why, in order: those of
    the run, and those after its end ``end_s`` (the run's clock stopped: on the emulated rig
    the devices stop before the driver, whose heartbeat consumer then latches)."""
    from ..timing import VALVE_SIDES

    during, after = [], []
    for node in VALVE_SIDES:
        for ev in stats.get(node, {}).get("latches", []):
            t_s = (ev["t_ns"] - t0_ns) / 1e9 if t0_ns else None
            when = f" at {t_s:.2f} s" if t_s is not None else ""
            line = f"{node} latched the safe state{when}: {ev['why']}"
            late = t_s is not None and end_s is not None and t_s > end_s
            (after if late else during).append(line)
    return during, after


def _launch_problems(res: Any, summary: dict[str, Any]) -> list[str]:
    """One plain line per way the run did not do what was asked (empty: it did): what
    stopped it first (an e-stop, a fault latch), and no control verdict from a bag that
    misses samples."""
    out = [res.message] if res.exit_code else []
    stats = res.stats
    out += summary.get("latches") or []
    incomplete = bag_incomplete(summary)
    if incomplete:
        out.append(incomplete)
    elif summary.get("experiment") == "pendulum" and summary.get("balanced") is False:
        relapsed = summary.get("oscillated_after_settling")
        after = " (it oscillated after it had settled)" if relapsed else ""
        out.append("the pendulum was not balanced" + after)
    if summary.get("oscillation") and not incomplete:
        from ..analysis import oscillation_line

        out.append(oscillation_line(summary["oscillation"]))
    if stats.get("balancer", {}).get("balancer_gave_up") and not incomplete:
        out.append("the balancer gave up: the pendulum passed the angle limit")
    out += _realtime_lines(res, summary, REALTIME_FAIL_FRACTION)
    drv = stats.get("can_driver")
    if drv is not None:
        if not drv.get("samples"):
            why = drv.get("last_problem") or _last_diag(res.bag, "can_driver")
            out.append(f"no samples from the CAN bus: {why}")
        elif not drv.get("armed"):
            out.append("the valve was never armed (`hydro arm`, or --arm)")
    if not summary.get("samples") and not out:
        out.append("no sensor samples were recorded")
    return out


def _last_diag(bag: Path, name: str) -> str:
    """The last /diagnostics message of node ``name`` in ``bag``."""
    from hydro_runtime import topics as T
    from hydro_runtime.bag import read_bag

    last = "no diagnostics recorded"
    try:
        for rec in read_bag(bag, [T.DIAGNOSTICS.name]):
            for st in rec.msg.status:
                if st.name.startswith(name):
                    last = st.message
    except Exception as exc:
        last = f"bag unreadable ({exc})"
    return last


def monitor_line(port: int, channel: str = "vcan0") -> str:
    """The ``cantools monitor`` command that watches the emulated rig's bus (the database
    comes first: ``--bus-kwargs`` takes every word after it)."""
    return (
        f"cantools monitor config/rig.dbc -i socketcand -c {channel} "
        f"--bus-kwargs host=127.0.0.1 port={port}"
    )


def cmd_launch_rig(args: argparse.Namespace) -> int:
    """The rig graph: CAN driver instead of the plant; ``--emulate`` adds the emulated rig,
    which serves its CAN bus over loopback TCP (the driver: python-can's socketcand client)."""
    from ..analysis import summarize
    from ..experiments.runs import _merge, pendulum_overrides, run_metadata
    from ..launcher import EMULATOR, RIG_GRAPH, emulated_rig, launch
    from ..setups import load_setup

    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    ov = _merge(pendulum_overrides(args.servo, args.theta0, args.law), _overrides(args.set))
    driver: dict[str, Any] = {}
    graph = list(RIG_GRAPH)
    clock = None
    if args.emulate:
        ov, port = emulated_rig(ov, args.jitter_us)
        ov = _merge(ov, _overrides(args.set))  # the user's --set wins (arm_on_start=false)
        console.print(
            f"CAN bus: socketcand on 127.0.0.1:{port}; watch it with\n  {monitor_line(port)}"
        )
        graph.insert(0, EMULATOR)  # it serves the bus; its clock starts with the driver
        clock = EMULATOR[0]
    else:
        driver.update(
            {
                "can_interface": args.can_interface,
                "can_channel": args.can_channel,
                "arm_on_start": bool(args.arm),
            }
        )
    if args.can_log:
        from hydro_can_driver.can_log import check_can_log_path

        try:
            driver["can_log"] = str(check_can_log_path(Path(args.can_log).resolve()))
        except ValueError as exc:
            console.print(f"[red]--can-log: {exc}[/red]")
            return 2
    ov = _merge(_merge(ov, {"can_driver": driver}), _no_rt(args, graph))
    graph, ov = _with_view(args, _processes(args, graph), ov)
    refused = _keystore(args, graph)
    if refused:
        console.print(f"[red]{escape(refused)}[/red]")
        return 2
    setup = load_setup(args.params, ov)
    if not args.emulate and not setup.values["can_driver"]["latch_file"]:
        ov = _merge(ov, {"can_driver": {"latch_file": str(rig_latch_file())}})
        setup = load_setup(args.params, ov)  # the real rig's latch outlives the driver
    custom = run_metadata(
        setup,
        "pendulum",
        {
            "theta0_deg": repr(args.theta0),
            "transport": f"{args.transport}, CAN "
            + (
                "emulated rig (socketcand over loopback TCP)"
                if args.emulate
                else f"{args.can_interface}:{args.can_channel}"
            ),
        },
    )
    duration = args.duration
    res = launch(
        out,
        graph,
        duration,
        ov,
        custom,
        args.params,
        say=lambda text: console.print(escape(text)),
        transport=_transports(args.transport),
        clock=clock,
        await_line={EMULATOR[0]: "serving the CAN bus"},
        expendable=("viewer",),
        secure=Path(args.secure) if args.secure else None,
    )
    return _report_launch(res, summarize, args, expected_nodes=_names(graph),
                          timing_node="can_driver")  # fmt: skip


def add_view_args(p: argparse.ArgumentParser) -> None:
    """``--view`` and its server options (launch, replay)."""
    p.add_argument("--view", action="store_true", help="serve every topic to Foxglove too")
    p.add_argument("--view-host", default="127.0.0.1", help="--view: WebSocket address")
    p.add_argument("--view-port", type=int, default=8765, help="--view: WebSocket port")
    p.add_argument(
        "--max-rate-hz",
        type=float,
        default=0.0,
        help="--view: decimate each topic to this rate (0: every message)",
    )


def register(sub: Any) -> None:
    """Add ``hydro launch`` to the CLI's subparsers."""
    p = sub.add_parser("launch", help="the node graph as separate processes over DDS")
    p.add_argument("target", choices=("sim", "rig"), help="sim: SIL plant; rig: CAN driver")
    p.add_argument(
        "--duration", type=_positive, default=None, help="run this long [s] (none: until Ctrl-C)"
    )
    p.add_argument("--out", required=True, help="output directory (bag, logs, summary)")
    p.add_argument("--servo", choices=SERVO_KINDS, default="proposed", help="force servo")
    p.add_argument("--theta0", type=float, default=-16.0, help="initial pendulum angle [deg]")
    p.add_argument("--law", choices=BALANCER_LAWS, default=None, help="balancer law")
    p.add_argument(
        "--no-rt",
        action="store_true",
        help="normal scheduling for every node, no CPU wake-up latency request (default: each "
        "node's rt_priority and cpu_wakeup_latency_us parameters)",
    )
    p.add_argument(
        "--transport",
        choices=("dds", "rclpy", "mixed"),
        default=None,
        help="node transport: hydro's Cyclone DDS transport (default), rclpy (ROS 2 sourced), "
        "or mixed (valve side and recorder on DDS, servo and balancer on rclpy)",
    )
    p.add_argument(
        "--secure",
        metavar="KEYSTORE",
        default=None,
        help="DDS Security: every node on rclpy in its enclave of KEYSTORE (hydro keystore "
        "init), authenticated, encrypted and access-controlled (docs/safety.md)",
    )
    p.add_argument(
        "--container",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the valve side, servo and balancer in one process (in-process delivery between "
        "them, every topic still on DDS; the recorder and viewer stay apart). Default on the "
        "DDS transport; --no-container: one process per node (as rclpy and mixed run)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    add_view_args(p)
    p.add_argument(
        "--emulate",
        action="store_true",
        help="rig: run against the emulated rig (a CAN bus over loopback TCP)",
    )
    p.add_argument(
        "--arm",
        action="store_true",
        help="rig: enable the valve as soon as every device is alive and the pressures are in "
        "their window (default: wait for `hydro arm`)",
    )
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="rig: record every CAN frame both ways to FILE, on the bag's clock; the suffix "
        "picks the format: .blf, .asc, .trc or .log (candump); read it with `hydro can decode`",
    )
    p.add_argument("--can-interface", default="socketcan", help="rig: python-can interface")
    p.add_argument("--can-channel", default="can0", help="rig: python-can channel")
    p.add_argument(
        "--jitter-us",
        type=float,
        default=50.0,
        help="rig --emulate: random delay of each cycle's sensor frames [us]",
    )
    _add_setup_args(p)
    p.set_defaults(func=cmd_launch)
