"""``hydro identify``: fit the chamber parameters and eq. (8) from experiment bags
(:mod:`hydro_bringup.experiments.fit_bag`); ``--sim`` runs the chirp experiment on the SIL
graph first and fits its bag; ``--sim --builtin`` fits the built-in chirp
(:mod:`hydro_bringup.experiments.identify`, no node graph: the plant's calibration)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from ..experiments.identify_settings import IdentSettings
from ..ui import console, progress
from .common import _add_setup_args, _fmt, _fresh_out, _overrides, _positive

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    """Dispatch: bags, ``--sim`` (experiment + fit) or ``--sim --builtin``."""
    if args.bags and args.sim:
        console.print("[red]give bags to fit or --sim, not both[/red]")
        return 2
    if args.balance and (args.builtin or not args.sim):
        console.print("[red]--balance runs the balance experiment of --sim (not --builtin)[/red]")
        return 2
    if args.bags:
        return identify_bags(args)
    if not args.sim:
        console.print(
            "[red]give the bags to fit (BAG ...), or --sim to identify the SIL plant[/red]"
        )
        return 2
    if args.builtin:
        return _builtin(args)
    if args.rate_hz is not None:
        console.print(
            "[red]--rate-hz: the experiment runs at the graph's rate_hz (set it with --set "
            "NODE.rate_hz=...); --rate-hz is for --builtin[/red]"
        )
        return 2
    return _sim(args)


def _sim(args: argparse.Namespace) -> int:
    """``hydro identify --sim``: ``hydro experiment chirp`` on the SIL graph (lockstep,
    piston locked; ``--balance``: the balance experiment too, for b+- and Cc+-), then
    ``hydro identify`` on its bag(s). OUT: chirp/ (and balance/), fit.yaml, the report."""
    from ..experiments.excite import run_experiment
    from ..experiments.fit_bag import fit_bags, fit_summary, overlay_text
    from ..setups import load_setup

    out = Path(args.out)
    ov = _overrides(args.set)
    load_setup(args.params, ov)  # a bad parameter stops here, before anything is written
    _fresh_out(out, args.overwrite)
    chirp_ov = ov
    if args.duration is not None:
        chirp_ov = {**ov, "experiment": {**ov.get("experiment", {}), "excitation_s": args.duration}}
    runs = [("chirp", True, chirp_ov)] + ([("balance", False, ov)] if args.balance else [])
    bags = []
    for name, locked, o in runs:
        with progress() as prog:
            task = prog.add_task(f"experiment {name} on the SIL", total=1.0)
            res = run_experiment(
                out / name,
                name,
                locked,
                o,
                args.params,
                progress=lambda x, t=task, p=prog: p.update(t, completed=x),
            )
        if res.report["aborted"]:
            console.print(
                f"[red]experiment {name} aborted: {escape(res.report['aborted'])} "
                f"(bag: {res.bag})[/red]"
            )
            return 1
        bags.append(res.bag)
    try:
        result = fit_bags(bags, (args.band_hz[0], args.band_hz[1]))
    except ValueError as exc:
        console.print(f"[red]cannot identify: {escape(str(exc))}[/red]")
        return 1
    fit = result.fit
    if fit is None:  # the chirp's bag held no excitation to fit: say why
        for note in result.notes:
            console.print(f"[red]{escape(note)}[/red]")
        return 1
    overlay = out / "fit.yaml"
    overlay.write_text(overlay_text(result))
    summary = fit_summary(result)
    nom = result.nominal
    summary.update(
        {
            **_against_table2(fit, nom),
            "overlay": str(overlay),
            "figure": str(out / "identify_bode.png"),
        }
    )
    summary["report"] = _report(out, result, summary)
    return _said(args, result, summary, overlay)


def _against_table2(fit: Any, nom: Any) -> dict[str, float]:
    """The fitted u1..u3 of eq. (8) relative to the nominal (Table II) ones, and the rate."""
    return {
        "u1_rel_error": fit.u1 / nom.u1_s - 1.0,
        "u2_rel_error": fit.u2 / nom.u2 - 1.0,
        "u3_rel_error": fit.u3 / nom.u3 - 1.0,
        "sample_rate_hz": fit.rate_hz,
    }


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
    if args.report:
        _fresh_out(Path(args.report), args.overwrite)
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
        summary["report"] = _report(Path(args.report), result, summary)
    return _said(args, result, summary, out)


def _said(args: argparse.Namespace, result: Any, summary: dict[str, Any], overlay: Path) -> int:
    """The fit's tables (or ``--json``: one JSON object) and the paths."""
    if args.json:
        print(json.dumps(summary))
        return 0
    if result.chambers is not None:
        Console().print(_chamber_table(result))
    if result.fit is not None:
        Console().print(_factor_table(result))
        console.print(
            f"coherence in the band {result.mean_coherence_in_band:.3f}, "
            f"fit in time {fit_percent(result.nrmse_time)} (100 (1 - NRMSE), as MATLAB's "
            "compare)"
        )
    for note in result.notes:
        console.print(f"[yellow]{escape(note)}[/yellow]")
    console.print(f"overlay: {overlay}")
    if "report" in summary:
        console.print(f"report:  {summary['report']}")
    return 0


def fit_percent(goodness: float | None) -> str:
    """A fit as MATLAB's ``compare`` reports it, 100 (1 - NRMSE) [%], from the stored
    goodness 1 - NRMSE (1: perfect)."""
    if goodness is None or goodness != goodness:
        return "-"
    return f"{100.0 * goodness:.1f} %"


def _chamber_table(result: Any) -> Table:
    """b+-, Cc+- against Table II (or the products b Cc from locked bags only)."""
    nom = result.nominal
    cap, rod = result.chambers
    kinds = ", ".join("locked" if lk else "moving" for lk in result.locked)
    table = Table(title=f"eqs. (1)-(3) from {len(result.bags)} bag(s) ({kinds})")
    for col in ("", "nominal", "fit", "95 % interval", "fit % locked / moving"):
        table.add_column(col, justify="right")

    def nr(c: Any) -> str:
        return f"{fit_percent(c.nrmse_locked)} / {fit_percent(c.nrmse_moving)}"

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
    from ..experiments.fit_bag import U2_LOWER_BOUND

    fit, nom = result.fit, result.nominal
    against = "identified b, Cc" if result.identified else "recorded nominal"
    table = Table(title=f"eq. (8) against the {against}")
    for col in ("", "Table II", "fit", "95 % interval"):
        table.add_column(col, justify="right")
    ci = fit.ci95 or ((None, None),) * 3
    for (name, t2, val), (lo, hi) in zip(
        (("u1 \\[s]", nom.u1_s, fit.u1), ("u2", nom.u2, fit.u2), ("u3", nom.u3, fit.u3)),
        ci,
        strict=True,
    ):
        interval = f"{_fmt(lo)} .. {_fmt(hi)}"
        if name == "u2" and val <= U2_LOWER_BOUND * 1.001:
            interval = "on its lower bound: not resolved"
        table.add_row(name, _fmt(t2), _fmt(val), interval)
    return table


def _report(d: Path, result: Any, summary: dict[str, Any]) -> str:
    """Measured against model chamber flows, the Bode magnitude/phase of eq. (8) with the
    coherence, and a markdown summary into ``d``; returns the markdown's path."""
    from ..experiments.fit_bag import overlay_entries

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
        from hydro_model.identification import valid_up_to_hz

        fit = result.fit
        valid = valid_up_to_hz(result.f_hz, result.response, result.coherence, fit)
        _bode_png(d / "identify_bode.png", result, valid)
        md += [
            "",
            f"eq. (8): mean coherence in {fit.band_hz[0]:g}-{fit.band_hz[1]:g} Hz "
            f"{result.mean_coherence_in_band:.3f}; fit in time "
            f"{fit_percent(result.nrmse_time)} (100 (1 - NRMSE))",
            "",
            valid_band_line(valid, fit.band_hz[0]),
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


def _bode_png(path: Path, result: Any, valid_hz: float | None) -> None:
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
        valid_hz,
    )


def valid_band_line(valid_hz: float | None, start_hz: float) -> str:
    """What the Bode figure's dotted line says, for the console."""
    from hydro_model.identification import VALID_MAG_DB, VALID_PHASE_DEG

    close = f"within {VALID_MAG_DB:g} dB, {VALID_PHASE_DEG:g} deg of the measurement"
    if valid_hz is None:
        return f"eq. (8) as fitted is not {close} at any coherent bin"
    return (
        f"eq. (8) as fitted is {close} from {start_hz:g} to "
        f"{valid_hz:.3g} Hz; above, the measured factor holds hose and valve dynamics it "
        "leaves out (the Bode figure's dotted line)"
    )


def _builtin(args: argparse.Namespace) -> int:
    """``hydro identify --sim --builtin``: the built-in chirp in ``v`` on the locked plant
    model (no node graph), eq. (8) fitted; what the plant's calibration was checked with."""
    from ..experiments.identify import identify
    from ..plots import factor_bode
    from ..setups import load_setup

    setup = load_setup(args.params, _overrides(args.set))
    nom = setup.nominal
    settings = IdentSettings(
        rate_hz=args.rate_hz or setup.rate_hz,
        duration_s=args.duration if args.duration is not None else IdentSettings.duration_s,
        band_hz=(args.band_hz[0], args.band_hz[1]),
    )
    out = Path(args.out)
    _fresh_out(out, args.overwrite)
    with progress() as prog:
        task = prog.add_task("built-in chirp on the SIL plant", total=1.0)
        fit, (f, h, coh) = identify(
            nom, setup.plant, setup.chain, settings, lambda x: prog.update(task, completed=x)
        )
    from hydro_model.identification import valid_up_to_hz

    valid = valid_up_to_hz(f, h, coh, fit, settings.min_coherence)
    png = factor_bode(
        out / "identify_bode.png",
        f,
        h,
        coh,
        fit,
        (nom.u1_s, nom.u2, nom.u3),
        settings.f_stop_hz,
        f"v -> C_f uncertainty factor, fitted at {fit.rate_hz:g} Hz",
        valid,
    )
    result = {
        **fit.as_dict(),
        "table2": {"u1": nom.u1_s, "u2": nom.u2, "u3": nom.u3},
        **_against_table2(fit, nom),
        "valid_up_to_hz": valid,
        "figure": str(png),
    }
    (out / "identify.json").write_text(json.dumps(result, indent=2) + "\n")
    if args.json:
        print(json.dumps(result))
        return 0
    table = Table(
        title=f"uncertainty factor, eq. (8): built-in chirp at {fit.rate_hz:g} Hz, "
        f"band {settings.band_hz[0]:g}-{settings.band_hz[1]:g} Hz"
    )
    for col in ("", "Table II", "SIL fit", "error"):
        table.add_column(col, justify="right")
    for name, t2, val in (
        ("u1 \\[s]", nom.u1_s, fit.u1),
        ("u2", nom.u2, fit.u2),
        ("u3", nom.u3, fit.u3),
    ):
        table.add_row(name, f"{t2:.3g}", f"{val:.3g}", f"{100 * (val / t2 - 1):+.0f} %")
    table.add_row("leak \\[1/s]", "-", f"{fit.leak_rate_1_s:.3g}", "")
    Console().print(table)
    console.print(
        f"u2: the zero 1/(u1 u2) lies above the {fit.rate_hz / 2:g} Hz Nyquist "
        "frequency and is not resolved at this rate"
    )
    console.print(valid_band_line(valid, fit.band_hz[0]), soft_wrap=True)
    console.print(f"figure: {png}\njson:   {out / 'identify.json'}")
    return 0


def register(sub: Any) -> argparse.ArgumentParser:
    """``hydro identify`` on the subcommand parser ``sub``."""
    p = sub.add_parser(
        "identify",
        help="fit b+-, Cc+- (eqs. 1-3) and eq. (8) from experiment bags, or the SIL (--sim)",
    )
    p.add_argument("bags", nargs="*", help="bags of `hydro experiment` runs to fit from")
    p.add_argument(
        "--sim",
        action="store_true",
        help="identify the SIL plant: `hydro experiment chirp` on the lockstep graph into "
        "OUT/chirp, then fit its bag",
    )
    p.add_argument(
        "--balance",
        action="store_true",
        help="--sim: the balance experiment too (piston free), so b+- and Cc+- come out",
    )
    p.add_argument(
        "--builtin",
        action="store_true",
        help="--sim: the built-in chirp in v on the plant model, no node graph",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.add_argument(
        "--out",
        default="runs/identify",
        help="--sim: new directory for bags, fit.yaml, figures and JSON "
        "(default %(default)s); with bags: the overlay FILE.yaml",
    )
    p.add_argument("--report", default=None, help="with bags: figures and markdown here")
    p.add_argument("--overwrite", action="store_true", help="replace --out / --report")
    p.add_argument(
        "--rate-hz", type=float, default=None, help="--builtin: sample rate (default rate_hz)"
    )
    p.add_argument(
        "--duration",
        type=_positive,
        default=None,
        help="--sim: chirp length [s] (default: the experiment's excitation_s; --builtin 40)",
    )
    p.add_argument(
        "--band-hz",
        type=float,
        nargs=2,
        default=IdentSettings.band_hz,
        metavar=("LO", "HI"),
        help="fitted band [Hz] (default: 1 20, below the hose modes)",
    )
    _add_setup_args(p)
    p.set_defaults(func=run)
    return p
