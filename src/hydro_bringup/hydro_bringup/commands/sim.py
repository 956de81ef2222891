"""``hydro sim step | pendulum``: the paper's experiments on the SIL plant in lockstep
(:mod:`hydro_bringup.experiments.runs`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hydro_pendulum.laws import BALANCER_LAWS
from hydro_servo.kinds import SERVO_KINDS

from ..ui import console, progress
from .common import (
    _add_setup_args,
    _fresh_out,
    _overrides,
    _positive,
    print_summary,
)

__all__ = ["register"]


def _run_experiment(args: argparse.Namespace, kind: str) -> int:
    from ..experiments.runs import run_pendulum, run_step
    from ..setups import load_setup

    overrides = _overrides(args.set)
    out = Path(args.out)
    load_setup(args.params, overrides)  # a bad parameter stops here, before anything is written
    _fresh_out(out, args.overwrite)
    with progress() as prog:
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
        console.print(f"bag:     {res.bag}\nsummary: {out / 'summary.json'}", soft_wrap=True)
        for fig in res.figures:
            console.print(f"figure:  {fig}", soft_wrap=True)
    return 0


def cmd_sim_step(args: argparse.Namespace) -> int:
    return _run_experiment(args, "step")


def cmd_sim_pendulum(args: argparse.Namespace) -> int:
    return _run_experiment(args, "pendulum")


def register(sub: Any) -> None:
    """``hydro sim`` on the subcommand parser ``sub``."""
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
