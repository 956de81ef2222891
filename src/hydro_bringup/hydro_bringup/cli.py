"""The ``hydro`` command: experiments, identification, analysis and launch without ROS."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from hydro_model import ParamError
from hydro_pendulum.balancer import BALANCER_LAWS
from hydro_servo.servo import SERVO_KINDS

from .commands import faults
from .experiments.identify import IdentSettings
from .setups import load_setup, parse_set_args
from .ui import console
from .ui import progress as _progress

__all__ = ["main"]


def _overrides(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    return parse_set_args(items)


def _add_setup_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        type=Path,
        action="append",
        default=None,
        metavar="FILE",
        help="ROS 2 params file; repeat to layer overlays, later files win "
        "(default: config/rig.yaml)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.KEY=VALUE",
        help="override one parameter, e.g. plant_sim.seed=3 (repeatable)",
    )


def _positive(text: str) -> float:
    """argparse type: a duration or rate > 0."""
    try:
        x = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from exc
    if not x > 0 or x != x or x == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return x


def _fresh_out(out: Path, overwrite: bool) -> None:
    """``--out`` must be new or empty; ``--overwrite`` replaces it (nothing else ever is)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise FileExistsError(
                f"{out} exists and is not empty: choose another --out, or pass --overwrite "
                "to replace it"
            )
        shutil.rmtree(out) if out.is_dir() else out.unlink()


# --- hydro params check ----------------------------------------------------------------
def cmd_params_check(args: argparse.Namespace) -> int:
    files = [args.file] if args.file else args.params
    setup = load_setup(files, _overrides(args.set))
    names = ", ".join(str(p) for p in setup.paths)
    extra = f" with {len(args.set)} --set override(s)" if args.set else ""
    console.print(f"[green]ok[/green] {names}{extra}: {len(setup.values)} nodes valid")
    return 0


# --- hydro identify --------------------------------------------------------------------
def cmd_identify(args: argparse.Namespace) -> int:
    import numpy as np

    from hydro_model.identification import factor_response

    from .experiments.identify import identify
    from .plots import bode_fit

    if not args.sim:
        console.print(
            "[red]only --sim is implemented here: identification on the rig needs "
            "`hydro launch rig` and a recorded chirp[/red]"
        )
        return 2
    setup = load_setup(args.params, _overrides(args.set))
    nom = setup.nominal
    settings = IdentSettings(
        rate_hz=args.rate_hz or setup.rate_hz,
        duration_s=args.duration,
        band_hz=(args.band_hz[0], args.band_hz[1]),
    )
    with _progress() as prog:
        task = prog.add_task("chirp on the SIL plant", total=1.0)
        fit, (f, h, coh) = identify(
            nom, setup.plant, setup.chain, settings, lambda x: prog.update(task, completed=x)
        )
    out = Path(args.out)
    sel = (f > 0) & (f <= settings.f_stop_hz)
    lam = fit.leak_rate_1_s
    measured = h[sel] * (2j * np.pi * f[sel] + lam) / (2j * np.pi * f[sel])
    z_fit = factor_response(f[sel], fit.u1, fit.u2, fit.u3, 0.0, fit.rate_hz)
    z_nom = factor_response(f[sel], nom.u1_s, nom.u2, nom.u3, 0.0, fit.rate_hz)
    # divide out the ZOH integrator so the plot shows unc itself
    integ = factor_response(f[sel], 1.0, 1.0, 1.0, 0.0, fit.rate_hz)
    png = bode_fit(
        out / "identify_bode.png",
        f[sel],
        measured / integ,
        z_fit / integ,
        z_nom / integ,
        coh[sel],
        settings.band_hz,
        f"v -> C_f uncertainty factor, fitted at {fit.rate_hz:g} Hz",
    )
    result = {
        **fit.as_dict(),
        "table2": {"u1": nom.u1_s, "u2": nom.u2, "u3": nom.u3},
        "u1_rel_error": fit.u1 / nom.u1_s - 1.0,
        "u2_rel_error": fit.u2 / nom.u2 - 1.0,
        "u3_rel_error": fit.u3 / nom.u3 - 1.0,
        "sample_rate_hz": fit.rate_hz,
        "figure": str(png),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "identify.json").write_text(json.dumps(result, indent=2) + "\n")
    if args.json:
        print(json.dumps(result))
        return 0
    table = Table(
        title=f"uncertainty factor, eq. (8): SIL fit at {fit.rate_hz:g} Hz, "
        f"band {settings.band_hz[0]:g}-{settings.band_hz[1]:g} Hz"
    )
    for col in ("", "Table II", "SIL fit", "error"):
        table.add_column(col, justify="right")
    for name, t2, val in (
        ("u1 [s]", nom.u1_s, fit.u1),
        ("u2", nom.u2, fit.u2),
        ("u3", nom.u3, fit.u3),
    ):
        table.add_row(name, f"{t2:.3g}", f"{val:.3g}", f"{100 * (val / t2 - 1):+.0f} %")
    table.add_row("leak [1/s]", "-", f"{lam:.3g}", "")
    Console().print(table)
    console.print(
        f"u2: the zero 1/(u1 u2) lies above the {fit.rate_hz / 2:g} Hz Nyquist "
        "frequency and is not resolved at this rate"
    )
    console.print(f"figure: {png}\njson:   {out / 'identify.json'}")
    return 0


# --- hydro sim step | pendulum, hydro analyze ---------------------------------------
_SUMMARY_ORDER = (
    "experiment",
    "servo",
    "balancer_law",
    "rate_hz",
    "duration_s",
    "realtime_factor",
    "force_ref_n",
    "steady_state_error_n",
    "steady_state_error_rel",
    "rise_time_s",
    "overshoot_rel",
    "balanced",
    "settle_time_s",
    "max_abs_theta_deg_last_1s",
    "oscillations",
    "max_abs_joint_deg",
    "late_ticks",
    "safe_cycles",
)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def print_summary(summary: dict[str, Any], title: str) -> None:
    """The summary as a table on stdout."""
    table = Table(title=title)
    table.add_column("key")
    table.add_column("value", justify="right")
    for key in _SUMMARY_ORDER:
        if key in summary:
            table.add_row(key, _fmt(summary[key]))
    Console().print(table)


def _run_experiment(args: argparse.Namespace, kind: str) -> int:
    from .experiments.runs import run_pendulum, run_step

    overrides = _overrides(args.set)
    out = Path(args.out)
    load_setup(args.params, overrides)  # a bad parameter stops here, before anything is written
    _fresh_out(out, args.overwrite)
    with _progress() as prog:
        task = prog.add_task(
            f"{kind}, {args.servo} servo (lockstep, {args.duration:g} s)", total=1.0
        )

        def tick(x: float) -> None:
            prog.update(task, completed=x)

        if kind == "step":
            res = run_step(out, args.servo, args.force, args.duration, overrides, args.params, tick)
        else:
            res = run_pendulum(
                out, args.servo, args.theta0, args.duration, args.law, overrides, args.params, tick
            )
    if args.json:
        print(json.dumps(res.summary))
    else:
        print_summary(res.summary, f"{kind}: {args.servo} servo")
        console.print(f"bag:     {res.bag}\nsummary: {out / 'summary.json'}")
        for fig in res.figures:
            console.print(f"figure:  {fig}")
    return 0


def cmd_sim_step(args: argparse.Namespace) -> int:
    return _run_experiment(args, "step")


def cmd_sim_pendulum(args: argparse.Namespace) -> int:
    return _run_experiment(args, "pendulum")


def cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis import load_series, summarize
    from .plots import run_figures

    bag = Path(args.bag)
    if not (bag / "metadata.yaml").is_file():
        console.print(f"[red]{bag} is not a rosbag2 directory (no metadata.yaml)[/red]")
        return 2
    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    series = load_series(bag)
    summary = summarize(bag, series=series)
    _say_damaged(series.damaged)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figures = run_figures(series, out, summary)
    if args.json:
        print(json.dumps(summary))
    else:
        print_summary(summary, f"analysis of {bag}")
        console.print(f"summary: {out / 'summary.json'}")
        for fig in figures:
            console.print(f"figure:  {fig}")
    return 0


def cmd_results(args: argparse.Namespace) -> int:
    from .experiments.results import run_results

    _fresh_out(Path(args.out), args.overwrite)
    with console.status("running") as status:
        rep = run_results(Path(args.out), progress=lambda text: status.update(text))
    from rich.markdown import Markdown

    Console().print(Markdown(rep.markdown))  # rendered: tables, not raw markdown
    console.print(f"written: {Path(args.out) / 'results.md'} and the runs under {args.out}")
    return 0


def cmd_delay_margin(args: argparse.Namespace) -> int:
    from .experiments.results import delay_margin, delay_markdown

    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    delays = tuple(range(args.max_delay + 1))
    total = len(delays) * len(args.servo)
    with _progress(count=True) as prog:
        task = prog.add_task("delay margin", total=total)

        runs = {"n": 0}

        def tick(text: str) -> None:
            prog.update(task, description=text, completed=runs["n"])
            runs["n"] += 1

        rows = delay_margin(
            out,
            delays,
            tuple(args.servo),
            _overrides(args.set),
            args.duration,
            args.params,
            progress=tick,
        )
    md = delay_markdown(rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / "delay_margin.md").write_text(md)
    (out / "delay_margin.json").write_text(json.dumps(rows, indent=2) + "\n")
    table = Table(title="delay margin: F^d reaching the servo late (lockstep pendulum runs)")
    for col in ("servo", "F^d late [samples]", "balanced", "settle [s]", "spool std [um]"):
        table.add_column(col.replace("[", "\\["), justify="right")
    for r in rows:
        std = r["spool_command_std_m_second_half"]
        table.add_row(
            r["servo"],
            str(r["delay_samples"]),
            "yes" if r["balanced"] else "NO",
            _fmt(r["settle_time_s"]),
            _fmt(None if std is None else std * 1e6),
        )
    Console().print(table)
    console.print(f"written: {out / 'delay_margin.md'}")
    return 0


def cmd_launch(args: argparse.Namespace) -> int:
    from .analysis import summarize
    from .experiments.runs import _merge, pendulum_overrides, run_metadata
    from .launcher import SIM_GRAPH, launch

    if args.target != "sim":
        return cmd_launch_rig(args)
    out = Path(args.out)
    if args.overwrite and out.exists():
        shutil.rmtree(out)
    ov = _merge(pendulum_overrides(args.servo, args.theta0, args.law), _overrides(args.set))
    ov = _merge(ov, _no_rt(args, SIM_GRAPH))
    setup = load_setup(args.params, ov)
    custom = run_metadata(
        setup, "pendulum", {"theta0_deg": repr(args.theta0), "transport": args.transport}
    )
    res = launch(
        out,
        SIM_GRAPH,
        args.duration,
        ov,
        custom,
        args.params,
        say=lambda text: console.print(text),
        transport=_transports(args.transport),
    )
    return _report_launch(res, summarize, args, expected_nodes=[n for n, *_ in SIM_GRAPH])


def _transports(choice: str) -> str | dict[str, str]:
    """``--transport``: one for every node, or ``mixed``."""
    if choice != "mixed":
        return choice
    return {"force_servo": "rclpy", "balancer": "rclpy"}


def _no_rt(args: argparse.Namespace, graph: Sequence[tuple[str, str, str]]) -> dict[str, Any]:
    """``--no-rt``: every node of the graph at rt_priority 0."""
    return {name: {"rt_priority": 0} for name, *_ in graph} if args.no_rt else {}


def _report_launch(
    res: Any,
    summarize: Any,
    args: argparse.Namespace,
    expected_nodes: list[str],
    timing_node: str = "plant_sim",
) -> int:
    from .analysis import load_series
    from .plots import run_figures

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
    summary["plant_ticks"] = plant.get("plant_ticks", plant.get("ticks"))
    summary["expected_samples"] = (
        round(args.duration * load_setup(args.params).rate_hz) if args.duration else None
    )
    summary["exit_message"] = res.message
    summary["realtime_factor"] = 1.0
    problems = _launch_problems(res, summary)
    summary["problems"] = problems
    (res.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figures = run_figures(series, res.out, summary) if series is not None else []
    if (res.bag / "metadata.yaml").is_file():  # the live run's figures, for `hydro analyze`
        from .experiments.runs import set_custom

        live = {k: summary[k] for k in _LAUNCH_KEYS if k in summary}
        set_custom(res.bag, {"launch_summary": json.dumps(live)})
    if args.json:
        print(json.dumps(summary))
    else:
        print_summary(summary, f"hydro launch {args.target} (DDS, one process per node)")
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
            f"bag: {res.bag}\nlogs: {res.out / 'logs'}\nsummary: {res.out / 'summary.json'}"
        )
        for fig in figures:
            console.print(f"figure: {fig}")
    for line in problems:
        console.print(f"[red]{escape(line)}[/red]")
    if res.exit_code:
        return int(res.exit_code)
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
    "expected_samples",
    "exit_message",
    "realtime_factor",
    "problems",
)


def _launch_problems(res: Any, summary: dict[str, Any]) -> list[str]:
    """One plain line per way the run did not do what was asked (empty: it did)."""
    out = [res.message] if res.exit_code else []
    stats = res.stats
    if summary.get("experiment") == "pendulum" and summary.get("balanced") is False:
        out.append("the pendulum was not balanced")
    if stats.get("balancer", {}).get("balancer_gave_up"):
        out.append("the balancer gave up: the pendulum passed the angle limit")
    late = summary.get("late_fraction")
    if isinstance(late, float) and late > 0.05:
        out.append(f"{100 * late:.1f} % of the valve side's cycles came without a fresh command")
    stale = stats.get("force_servo", {}).get("servo_skipped_stale_ref", 0)
    if stale > 0.001 * max(1, summary.get("samples") or 0):
        out.append(f"the servo found F^d stale for {stale} samples and stopped commanding")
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


def cmd_launch_rig(args: argparse.Namespace) -> int:
    """The rig graph: CAN driver instead of the plant; ``--emulate`` adds the emulated rig,
    which serves its CAN bus over loopback TCP (the driver: python-can's socketcand client)."""
    from .analysis import summarize
    from .experiments.runs import _merge, pendulum_overrides, run_metadata
    from .launcher import EMULATOR, RIG_GRAPH, launch

    out = Path(args.out)
    if args.overwrite and out.exists():
        shutil.rmtree(out)
    ov = _merge(pendulum_overrides(args.servo, args.theta0, args.law), _overrides(args.set))
    driver: dict[str, Any] = {}
    graph = list(RIG_GRAPH)
    clock = None
    if args.emulate:
        port = _free_port()
        bus = {"can_channel": "vcan0", "can_port": port}
        # the emulated rig arms itself; hardware waits for `hydro arm` unless --arm
        driver.update({**bus, "can_interface": "socketcand", "arm_on_start": True})
        emulator = {
            **bus,
            **ov.get("plant_sim", {}),
            "can_interface": "socketcand_server",
            "jitter_us": args.jitter_us,
            "wait_for_driver_s": 60.0,
        }
        ov = _merge(ov, {"rig_emulator": emulator})
        console.print(
            f"CAN bus: socketcand on 127.0.0.1:{port}; watch it with\n  cantools monitor "
            f"config/rig.dbc -i socketcand -c vcan0 --bus-kwargs host=127.0.0.1 port={port}"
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
    ov = _merge(_merge(ov, {"can_driver": driver}), _no_rt(args, graph))
    setup = load_setup(args.params, ov)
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
        say=lambda text: console.print(text),
        transport=_transports(args.transport),
        clock=clock,
        await_line={EMULATOR[0]: "serving the CAN bus"},
    )
    return _report_launch(
        res, summarize, args, expected_nodes=[n for n, *_ in graph], timing_node="can_driver"
    )


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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


def cmd_replay(args: argparse.Namespace) -> int:
    from hydro_runtime.dds.replay import replay

    bag = Path(args.bag)
    if not (bag / "metadata.yaml").is_file():
        console.print(f"[red]{bag} is not a rosbag2 directory (no metadata.yaml)[/red]")
        return 2
    damaged: list[Any] = []
    with _progress() as prog:
        task = prog.add_task(f"replaying {bag} at x{args.rate:g}", total=1.0)
        n = replay(
            bag,
            args.rate,
            args.topics or None,
            args.wait,
            lambda x: prog.update(task, completed=x),
            int(os.environ.get("ROS_DOMAIN_ID", "0")),
            damaged,
        )
    console.print(f"published {n} messages")
    _say_damaged(damaged)
    return 1 if damaged else 0


def _say_damaged(damaged: Sequence[Any]) -> None:
    """One line per bag file that did not read to its end."""
    for d in damaged:
        console.print(
            f"[yellow]damaged bag file {escape(d.path)}: {escape(d.reason)}; "
            f"{d.messages_read} of its messages used, the other files read on[/yellow]"
        )


class _Parser(argparse.ArgumentParser):
    """Every (sub)command's ``--help`` shows the defaults (subparsers share the class)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hydro`` (all subcommands)."""
    parser = _Parser(
        prog="hydro", description="hydro rig: SIL experiments, identification, analysis."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("params", help="parameter files")
    psub = p.add_subparsers(dest="params_command", required=True)
    pc = psub.add_parser("check", help="validate a params file (every node section)")
    pc.add_argument("file", nargs="?", type=Path, default=None)
    _add_setup_args(pc)
    pc.set_defaults(func=cmd_params_check)

    p = sub.add_parser("identify", help="fit the uncertainty factor of eq. (8)")
    p.add_argument("--sim", action="store_true", help="identify the SIL plant")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.add_argument("--out", default="runs/identify", help="directory for figure and JSON")
    p.add_argument("--rate-hz", type=float, default=None, help="sample rate (default rate_hz)")
    p.add_argument("--duration", type=_positive, default=40.0, help="chirp length [s]")
    p.add_argument(
        "--band-hz",
        type=float,
        nargs=2,
        default=IdentSettings.band_hz,
        metavar=("LO", "HI"),
        help="fitted band [Hz] (default: 1 20, below the hose modes)",
    )
    _add_setup_args(p)
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("sim", help="the paper's experiments on the SIL plant (lockstep)")
    ssub = p.add_subparsers(dest="sim_command", required=True)
    for name, helptext in (
        ("step", "force step, piston locked at mid-stroke (Fig. 8)"),
        ("pendulum", "inverted pendulum from theta0 (Figs. 6, 7, 9)"),
    ):
        q = ssub.add_parser(name, help=helptext)
        q.add_argument("--servo", choices=SERVO_KINDS, default="proposed")
        q.add_argument("--out", required=True, help="output directory (bag, summary, figures)")
        q.add_argument("--json", action="store_true", help="print the summary as JSON")
        q.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
        if name == "step":
            q.add_argument("--force", type=float, default=500.0, help="F^d after the step [N]")
            q.add_argument("--duration", type=_positive, default=1.0, help="simulated time [s]")
            q.set_defaults(func=cmd_sim_step)
        else:
            q.add_argument("--theta0", type=float, default=-16.0, help="initial angle [deg]")
            q.add_argument("--duration", type=_positive, default=10.0, help="simulated time [s]")
            q.add_argument(
                "--law",
                choices=BALANCER_LAWS,
                default=None,
                help="balancer law (default: the params file)",
            )
            q.set_defaults(func=cmd_sim_pendulum)
        _add_setup_args(q)

    p = sub.add_parser("launch", help="the node graph as separate processes over DDS")
    p.add_argument("target", choices=("sim", "rig"), help="sim: SIL plant; rig: CAN driver")
    p.add_argument(
        "--duration", type=_positive, default=None, help="run this long [s] (default: until Ctrl-C)"
    )
    p.add_argument("--out", required=True, help="output directory (bag, logs, summary)")
    p.add_argument("--servo", choices=SERVO_KINDS, default="proposed")
    p.add_argument("--theta0", type=float, default=-16.0, help="initial pendulum angle [deg]")
    p.add_argument("--law", choices=BALANCER_LAWS, default=None, help="balancer law")
    p.add_argument(
        "--no-rt",
        action="store_true",
        help="normal scheduling for every node (default: each node's rt_priority parameter)",
    )
    p.add_argument(
        "--transport",
        choices=("dds", "rclpy", "mixed"),
        default="dds",
        help="node transport: hydro's Cyclone DDS transport, rclpy (ROS 2 sourced), or mixed "
        "(valve side and recorder on DDS, servo and balancer on rclpy)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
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

    faults.register(sub, _add_setup_args)

    p = sub.add_parser("replay", help="republish a bag over DDS with its recorded timing")
    p.add_argument("bag", help="rosbag2 directory")
    p.add_argument("--rate", type=_positive, default=1.0, help="time scale (2 = twice as fast)")
    p.add_argument("--topics", nargs="*", default=None, help="only these topics")
    p.add_argument(
        "--wait",
        type=float,
        default=2.0,
        help="wait up to this long [s] for subscribers before playing",
    )
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("results", help="paper vs SIL: both servos, both experiments, sweep")
    p.add_argument("--out", default="runs/results", help="output directory (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=cmd_results)

    p = sub.add_parser(
        "delay-margin",
        help="pendulum runs with F^d reaching the servo 0..N samples late (lockstep)",
    )
    p.add_argument("--out", default="runs/delay_margin", help="output directory (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--max-delay", type=int, default=5, help="largest delay [samples]")
    p.add_argument(
        "--servo",
        nargs="+",
        default=["proposed", "conventional"],
        choices=["proposed", "conventional"],
        help="servos to run",
    )
    p.add_argument("--duration", type=_positive, default=10.0, help="run length [s]")
    _add_setup_args(p)
    p.set_defaults(func=cmd_delay_margin)

    p = sub.add_parser("analyze", help="recompute a run's summary and figures from its bag")
    p.add_argument("bag", help="rosbag2 directory written by hydro")
    p.add_argument(
        "--out", required=True, help="new (or empty) directory for summary.json and figures"
    )
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_analyze)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hydro`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ParamError as exc:
        console.print(f"[red]parameter error:[/red] {escape(str(exc))}")
        return 2
    except FileExistsError as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return 2
    except KeyboardInterrupt:
        console.print("[yellow]interrupted[/yellow]")
        return 130


if __name__ == "__main__":
    sys.exit(main())
