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
    if args.graph in ("dds", "rig"):
        valve = "plant" if args.graph == "dds" else ("rig-emulated" if args.emulate else "rig")
        res = run_experiment_dds(
            out,
            args.name,
            not args.free,
            ov,
            args.params,
            say=lambda t: console.print(t),
            valve=valve,
            container=args.container,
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
        text = overlay_text(result)
    except ValueError as exc:
        console.print(f"[red]cannot identify: {escape(str(exc))}[/red]")
        return 1
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    summary = fit_summary(result)
    if args.report:
        summary["report"] = _report(Path(args.report), result, summary, args.overwrite)
    if args.json:
        print(json.dumps(summary))
        return 0
    console.print(_chamber_table(result))
    if result.fit is not None:
        console.print(_factor_table(result))
        console.print(
            f"coherence in the band {result.mean_coherence_in_band:.3f}, "
            f"NRMSE fit in time {result.nrmse_time:.3f}"
        )
    for note in result.notes:
        console.print(f"[yellow]{escape(note)}[/yellow]")
    console.print(f"overlay: {out}")
    return 0


def _chamber_table(result: Any) -> Table:
    """b+-, Cc+- against Table II (or the products b Cc from locked bags only)."""
    nom = result.nominal
    cap, rod = result.chambers
    kinds = ", ".join("locked" if lk else "moving" for lk in result.locked)
    table = Table(title=f"eqs. (1)-(3) from {len(result.bags)} bag(s) ({kinds})")
    for col in ("", "nominal", "fit", "95 % interval", "NRMSE locked / moving"):
        table.add_column(col, justify="right")

    def nr(c: Any) -> str:
        return f"{_fmt(c.nrmse_locked)} / {_fmt(c.nrmse_moving)}"

    fl = result.flow
    rows = [
        ("b+ [Pa]", nom.cap_bulk_modulus_pa, cap.bulk_modulus_pa, cap.bulk_modulus_ci95, nr(cap)),
        ("b- [Pa]", nom.rod_bulk_modulus_pa, rod.bulk_modulus_pa, rod.bulk_modulus_ci95, nr(rod)),
    ]
    if fl is not None:
        rows += [
            ("Cc+", nom.cap_flow_gain, fl.cap_flow_gain, fl.cap_flow_gain_ci95, ""),
            ("Cc-", nom.rod_flow_gain, fl.rod_flow_gain, fl.rod_flow_gain_ci95, ""),
        ]
    for c, label in ((cap, "b+ K"), (rod, "b- K")):
        if c.products is not None:
            for i, edge in enumerate(("a", "b")):
                lo, hi = c.products_ci95[i]
                rows.append((f"{label}_{edge}", None, c.products[i], (lo, hi), ""))
    for name, nominal, value, ci, quality in rows:
        table.add_row(
            name,
            _fmt(nominal),
            _fmt(value) if value is not None else "not identified",
            f"{_fmt(ci[0])} .. {_fmt(ci[1])}" if ci else "",
            quality,
        )
    return table


def _factor_table(result: Any) -> Table:
    fit, nom = result.fit, result.nominal
    against = "identified b, Cc" if result.identified else "recorded nominal"
    table = Table(title=f"eq. (8) against the {against}")
    for col in ("", "Table II", "fit", "95 % interval"):
        table.add_column(col, justify="right")
    ci = fit.ci95 or ((None, None),) * 3
    for (name, t2, val), (lo, hi) in zip(
        (("u1 [s]", nom.u1_s, fit.u1), ("u2", nom.u2, fit.u2), ("u3", nom.u3, fit.u3)),
        ci,
        strict=True,
    ):
        table.add_row(name, _fmt(t2), _fmt(val), f"{_fmt(lo)} .. {_fmt(hi)}")
    return table


def _report(d: Path, result: Any, summary: dict[str, Any], overwrite: bool) -> str:
    """Measured against model chamber flows, the Bode magnitude/phase of eq. (8) with the
    coherence, and a markdown summary; returns the markdown's path."""
    from ..experiments.fit_bag import overlay_entries

    _fresh_out(d, overwrite)
    d.mkdir(parents=True, exist_ok=True)
    md = ["# Identification from bags", ""]
    md += [
        f"- {b} ({'locked' if lk else 'moving'} piston)"
        for b, lk in zip(summary["bags"], summary["locked"], strict=True)
    ]
    md += ["", "| parameter | value | 95 % interval |", "|---|---|---|"]
    for key, value, comment in overlay_entries(result):
        md.append(f"| {key} | {value:.5g} | {comment} |")
    md += [""] + [f"- {n}" for n in result.notes]
    chambers = _chamber_png(d / "identify_chambers.png", result)
    if chambers:
        md += ["", "![chambers](identify_chambers.png)"]
    if result.fit is not None:
        _bode_png(d / "identify_bode.png", result)
        fit = result.fit
        md += [
            "",
            f"eq. (8): mean coherence in {fit.band_hz[0]:g}-{fit.band_hz[1]:g} Hz "
            f"{result.mean_coherence_in_band:.3f}; NRMSE fit in time {result.nrmse_time:.3f}",
            "",
            "![Bode](identify_bode.png)",
        ]
    (d / "identify.md").write_text("\n".join(md) + "\n")
    (d / "identify.json").write_text(json.dumps(summary, indent=2) + "\n")
    return str(d / "identify.md")


def _chamber_png(path: Path, result: Any) -> bool:
    """The first locked and the first moving record of each chamber, measured vs model."""
    import numpy as np

    from ..experiments.fit_bag import chamber_model
    from ..plots import chamber_fit_figure

    panels = []
    for lk, what, unit in ((True, "V dp/dt", "m^3 Pa/s"), (False, "A ds/dt", "m^3/s")):
        i = next((k for k, b in enumerate(result.locked) if b == lk), None)
        if i is None:
            continue
        for side, fit in zip(("cap", "rod"), result.chambers, strict=True):
            rec = result.records[i][0 if side == "cap" else 1]
            mm = chamber_model(fit, rec)
            if mm is None:
                continue
            n = min(len(mm[0]), 10_000)  # the first 10 s of fitted samples
            t = np.arange(n) / 1000.0
            name = f"{side} chamber, {'locked' if lk else 'moving'} piston: {what}"
            panels.append((name, t, mm[0][:n], mm[1][:n], unit))
    if not panels:
        return False
    chamber_fit_figure(path, panels, "chamber continuity, eqs. (1)-(3): measured vs fitted")
    return True


def _bode_png(path: Path, result: Any) -> None:
    from ..plots import factor_bode

    fit = result.fit
    base = result.identified or result.nominal
    factor_bode(
        path,
        result.f_hz,
        result.response,
        result.coherence,
        fit,
        (base.u1_s, base.u2, base.u3),
        0.5 * fit.rate_hz,
        "v -> C_f uncertainty factor from the bag(s)",
    )


def register(
    sub: Any, add_setup_args: Callable[[argparse.ArgumentParser], None]
) -> argparse.ArgumentParser:
    """``hydro experiment`` on the subcommand parser ``sub``."""
    from ..experiments.excite import EXPERIMENTS

    p = sub.add_parser(
        "experiment",
        help="identification experiment on the node graph (bag + experiment.json)",
    )
    p.add_argument(
        "name",
        choices=sorted(EXPERIMENTS),
        help="what is excited (balance: the pendulum catch, piston free: tells b from Cc)",
    )
    p.add_argument(
        "--graph",
        choices=("lockstep", "dds", "rig"),
        default="lockstep",
        help="which graph runs it",
    )
    p.add_argument("--emulate", action="store_true", help="the CAN path (emulated rig)")
    p.add_argument("--free", action="store_true", help="piston free (default: locked)")
    p.add_argument(
        "--no-container",
        dest="container",
        action="store_false",
        help="--graph dds|rig: every node its own process (default: the valve side, the "
        "experiment node and the controllers in one process, as hydro launch)",
    )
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
