"""The ``hydro`` command: experiments, identification, analysis and launch without ROS."""

from __future__ import annotations

import argparse
import json
import os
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

from .commands import estop, experiment, faults, identify, launch, sweep, view
from .commands.common import _add_setup_args, _fmt, _fresh_out, _overrides, _positive, print_summary
from .setups import load_setup
from .ui import console
from .ui import progress as _progress

__all__ = ["main"]


def cmd_params_check(args: argparse.Namespace) -> int:
    files = [args.file] if args.file else args.params
    setup = load_setup(files, _overrides(args.set))
    names = ", ".join(str(p) for p in setup.paths)
    extra = f" with {len(args.set)} --set override(s)" if args.set else ""
    console.print(f"[green]ok[/green] {names}{extra}: {len(setup.values)} nodes valid")
    return 0


# --- hydro sim step | pendulum, hydro analyze ---------------------------------------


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
        prog.update(task, completed=total)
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


def cmd_replay(args: argparse.Namespace) -> int:
    from hydro_runtime.dds.replay import replay

    bag = Path(args.bag)
    if not (bag / "metadata.yaml").is_file():
        console.print(f"[red]{bag} is not a rosbag2 directory (no metadata.yaml)[/red]")
        return 2
    damaged: list[Any] = []
    if args.view:
        return _replay_view(args, bag, damaged)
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


def _replay_view(args: argparse.Namespace, bag: Path, damaged: list[Any]) -> int:
    """``hydro replay BAG --view``: the bag into the Foxglove viewer, no DDS."""
    from .viewer import how_to_open
    from .viewer.replay import replay_into_view

    url = f"ws://{args.view_host}:{args.view_port}"
    console.print(how_to_open(url) + "; play/pause and seek from Foxglove's playback bar")
    try:
        with _progress() as prog:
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
    _say_damaged(damaged)
    return 1 if damaged else 0


def _say_damaged(damaged: Sequence[Any]) -> None:
    """One line per bag file that did not read to its end."""
    for d in damaged:
        console.print(
            f"[yellow]damaged bag file {escape(d.path)}: {escape(d.reason)}; "
            f"{d.messages_read} of its messages used, the other files read on[/yellow]",
            soft_wrap=True,  # one line: rich would break the path itself at the width
        )


class _DefaultsFormatter(argparse.HelpFormatter):
    """Help lines end in "(default: X)" where there is a default worth saying: not for
    required options, flags, empty values or help that already says its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (
            "default" in text
            or action.required
            or d in (None, False, [], "", argparse.SUPPRESS)
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)".lstrip()


class _Parser(argparse.ArgumentParser):
    """Every (sub)command's ``--help`` shows the defaults (subparsers share the class)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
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

    identify.register(sub)

    p = sub.add_parser("sim", help="the paper's experiments on the SIL plant (lockstep)")
    ssub = p.add_subparsers(dest="sim_command", required=True)
    for name, helptext in (
        ("step", "force step, piston locked at mid-stroke (Fig. 8)"),
        ("pendulum", "inverted pendulum from theta0 (Figs. 6, 7, 9)"),
    ):
        q = ssub.add_parser(name, help=helptext)
        q.add_argument("--servo", choices=SERVO_KINDS, default="proposed", help="force servo")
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

    launch.register(sub)
    estop.register(sub)
    experiment.register(sub, _add_setup_args)
    faults.register(sub, _add_setup_args)
    sweep.register(sub)
    view.register(sub, _add_setup_args)

    p = sub.add_parser(
        "replay", help="republish a bag over DDS with its recorded timing (--view: to Foxglove)"
    )
    p.add_argument("bag", help="rosbag2 directory")
    p.add_argument("--rate", type=_positive, default=1.0, help="time scale (2 = twice as fast)")
    p.add_argument("--topics", nargs="*", default=None, help="only these topics")
    p.add_argument(
        "--wait",
        type=float,
        default=2.0,
        help="wait up to this long [s] for subscribers before playing",
    )
    launch.add_view_args(p)
    p.add_argument("--json", action="store_true", help="--view: print what was served as JSON")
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
