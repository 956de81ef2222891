"""``hydro experiment`` (excite the graph, record a bag) and ``hydro identify BAG ...`` (fit
from bags alone): :mod:`hydro_bringup.experiments.excite` and ``.fit_bag``."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.markup import escape
from rich.table import Table

from ..ui import console, progress
from .common import _fmt, _fresh_out, _overrides, _positive

__all__ = ["identify_bags", "register"]


def run(args: argparse.Namespace) -> int:
    from ..experiments.excite import run_experiment, run_experiment_dds

    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    ov = _overrides(args.set)
    if args.excitation_s is not None:
        ov.setdefault("experiment", {})["excitation_s"] = args.excitation_s
    if args.graph == "rig":
        console.print(
            "[red]--graph rig: not yet; use --graph lockstep --emulate for the CAN path[/red]"
        )
        return 2
    if args.graph == "dds":
        res = run_experiment_dds(
            out, args.name, not args.free, ov, args.params, say=lambda t: console.print(t)
        )
        return _said(args, res)
    with progress() as prog:
        task = prog.add_task(f"experiment {args.name}", total=1.0)
        try:
            res = run_experiment(
                out,
                args.name,
                locked=not args.free,
                overrides=ov,
                params=args.params,
                progress=lambda x: prog.update(task, completed=x),
                can=args.emulate,
            )
        except KeyboardInterrupt:
            console.print(f"[yellow]interrupted: the bag in {out / 'bag'} is readable[/yellow]")
            return 130
    return _said(args, res)


def _said(args: argparse.Namespace, res: Any) -> int:
    """The experiment's table, paths and exit code (1: aborted)."""
    out = res.out
    r = res.report
    if args.json:
        print(json.dumps(r))
    table = Table(title=f"hydro experiment {args.name} ({r['graph']})")
    table.add_column("")
    table.add_column("value", justify="right")
    for key in ("mode", "excitation", "lock_piston", "amplitude", "excitation_s", "samples"):
        table.add_row(key, _fmt(r[key]))
    table.add_row("aborted", r["aborted"] or "no")
    console.print(table)
    console.print(f"bag: {res.bag}\nreport: {out / 'experiment.json'}")
    if r["aborted"]:
        at = r["abort_time_s"]
        when = f" at {at:.3f} s" if at is not None else ""
        console.print(f"[red]aborted{when}: {escape(r['aborted'])}[/red]")
        return 130 if r["aborted"] == "interrupted" else 1
    return 0


def identify_bags(args: argparse.Namespace) -> int:
    """``hydro identify BAG [BAG ...] --out FILE.yaml [--report DIR] [--json]``."""
    from ..experiments.fit_bag import fit_bags, fit_summary, overlay_text

    out = Path(args.out)
    if out.suffix not in (".yaml", ".yml"):
        console.print(f"[red]--out {out}: with bags, --out names the overlay FILE.yaml[/red]")
        return 2
    if out.exists() and not args.overwrite:
        console.print(f"[red]{out} exists; choose another --out or pass --overwrite[/red]")
        return 2
    try:
        result = fit_bags([Path(b) for b in args.bags], (args.band_hz[0], args.band_hz[1]))
    except ValueError as exc:
        console.print(f"[red]cannot identify: {escape(str(exc))}[/red]")
        return 1
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(overlay_text(result))
    summary = fit_summary(result)
    if args.report:
        summary["report"] = _report(Path(args.report), result, summary, args.overwrite)
    if args.json:
        print(json.dumps(summary))
        return 0
    fit, nom = result.fit, result.nominal
    table = Table(title=f"eq. (8) from {len(result.bags)} bag(s)")
    for col in ("", "Table II", "fit", "95 % interval"):
        table.add_column(col, justify="right")
    ci = fit.ci95 or ((None, None),) * 3
    for (name, t2, val), (lo, hi) in zip(
        (("u1 [s]", nom.u1_s, fit.u1), ("u2", nom.u2, fit.u2), ("u3", nom.u3, fit.u3)),
        ci,
        strict=True,
    ):
        table.add_row(name, _fmt(t2), _fmt(val), f"{_fmt(lo)} .. {_fmt(hi)}")
    console.print(table)
    console.print(
        f"coherence in the band {result.mean_coherence_in_band:.3f}, "
        f"NRMSE fit in time {result.nrmse_time:.3f}\noverlay: {out}"
    )
    return 0


def _report(d: Path, result: Any, summary: dict[str, Any], overwrite: bool) -> str:
    """Bode magnitude/phase of the fit with the coherence, and a markdown summary."""
    import numpy as np

    from hydro_model.identification import factor_response

    from ..plots import bode_fit

    _fresh_out(d, overwrite)
    d.mkdir(parents=True, exist_ok=True)
    fit, nom = result.fit, result.nominal
    f = result.f_hz
    sel = (f > 0) & (f <= 0.5 * fit.rate_hz)
    s = 2j * np.pi * f[sel]
    measured = result.response[sel] * (s + fit.leak_rate_1_s) / s
    integ = factor_response(f[sel], 1.0, 1.0, 1.0, 0.0, fit.rate_hz)
    png = bode_fit(
        d / "identify_bode.png",
        f[sel],
        measured / integ,
        factor_response(f[sel], fit.u1, fit.u2, fit.u3, 0.0, fit.rate_hz) / integ,
        factor_response(f[sel], nom.u1_s, nom.u2, nom.u3, 0.0, fit.rate_hz) / integ,
        result.coherence[sel],
        fit.band_hz,
        "v -> C_f uncertainty factor from the bag(s)",
    )
    rows = [
        "| | Table II | fit | 95 % interval |",
        "|---|---|---|---|",
    ]
    for key, t2 in (("u1", nom.u1_s), ("u2", nom.u2), ("u3", nom.u3)):
        lo, hi = summary.get("ci95", {}).get(key, (float("nan"), float("nan")))
        rows.append(f"| {key} | {t2:.4g} | {summary[key]:.4g} | {lo:.4g} .. {hi:.4g} |")
    (d / "identify.md").write_text(
        "# Identification from bags\n\n"
        + "".join(f"- {b}\n" for b in summary["bags"])
        + "\n"
        + "\n".join(rows)
        + f"\n\nmean coherence in {fit.band_hz[0]:g}-{fit.band_hz[1]:g} Hz: "
        f"{result.mean_coherence_in_band:.3f}; NRMSE fit in time: {result.nrmse_time:.3f}\n\n"
        "![Bode](identify_bode.png)\n"
    )
    (d / "identify.json").write_text(json.dumps(summary, indent=2) + "\n")
    return str(png)


def register(
    sub: Any, add_setup_args: Callable[[argparse.ArgumentParser], None]
) -> argparse.ArgumentParser:
    """``hydro experiment`` on the subcommand parser ``sub``."""
    from ..experiments.excite import EXPERIMENTS

    p = sub.add_parser(
        "experiment",
        help="identification experiment on the node graph (bag + experiment.json)",
    )
    p.add_argument("name", choices=sorted(EXPERIMENTS), help="what is excited")
    p.add_argument(
        "--graph",
        choices=("lockstep", "dds", "rig"),
        default="lockstep",
        help="which graph runs it",
    )
    p.add_argument("--emulate", action="store_true", help="the CAN path (emulated rig)")
    p.add_argument("--free", action="store_true", help="piston free (default: locked)")
    p.add_argument("--out", required=True, help="output directory (bag, experiment.json)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument(
        "--excitation-s",
        type=_positive,
        default=None,
        help="length of the excitation [s] (default: the params file)",
    )
    p.add_argument("--json", action="store_true", help="print experiment.json as JSON too")
    add_setup_args(p)
    p.set_defaults(func=run)
    return p
