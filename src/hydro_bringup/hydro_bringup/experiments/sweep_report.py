"""``hydro sweep-report DIR``: the robustness maps of a finished (or partial) sweep.

Figures: balanced fraction and median settle time per servo against each varied parameter
(binned, shared axes, the nominal value marked), 2-D maps of the spec's pairs (each run a
dot, balanced or not), step-error distributions; and ``report.md`` with the tables.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import yaml

from .sweep import load_rows

__all__ = ["servo_table", "sweep_report"]

_BINS = 6


def _nominal_values() -> dict[str, float]:
    from ..setups import load_setup

    v = load_setup(None).values
    return {
        f"{node}__{k}": val
        for node in v
        for k, val in v[node].items()
        if isinstance(val, int | float)
    }


def _balanced(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    return np.array([r["balanced"] == 1.0 and not r["error"] for r in rows], dtype=bool)


def servo_table(rows: Sequence[dict[str, Any]], servos: Sequence[str]) -> list[dict[str, Any]]:
    """Per servo: runs, failed runs, balanced fraction, settle time median and 90th
    percentile over the balanced runs, step error median and 90th percentile."""
    out = []
    for servo in servos:
        rs = [r for r in rows if r["servo"] == servo]
        if not rs:
            continue
        bal = _balanced(rs)
        settle = np.array([r["settle_time_s"] for r, b in zip(rs, bal, strict=True) if b])
        settle = settle[np.isfinite(settle)]
        err = np.array([abs(r["steady_state_error_rel"]) for r in rs])
        err = err[np.isfinite(err)]
        out.append(
            {
                "servo": servo,
                "runs": len(rs),
                "failed": sum(bool(r["error"]) for r in rs),
                "balanced_fraction": float(bal.mean()),
                "settle_median_s": float(np.median(settle)) if settle.size else math.nan,
                "settle_p90_s": float(np.percentile(settle, 90)) if settle.size else math.nan,
                "step_error_median": float(np.median(err)) if err.size else math.nan,
                "step_error_p90": float(np.percentile(err, 90)) if err.size else math.nan,
            }
        )
    return out


def _edges(x: np.ndarray, log: bool) -> np.ndarray:
    """Bin edges over the drawn range: geometric for a log-uniform draw."""
    lo, hi = float(np.nanmin(x)), float(np.nanmax(x))
    if log and lo > 0:
        return np.geomspace(lo, hi * (1 + 1e-9), _BINS + 1)
    return np.linspace(lo, hi + 1e-12 * max(1.0, abs(hi)), _BINS + 1)


def _per_parameter(
    out: Path,
    rows: list[dict[str, Any]],
    servos: Sequence[str],
    columns: Sequence[str],
    nominal: dict[str, float],
    log_columns: set[str],
) -> Path:
    fig, axes = plt.subplots(
        2, len(columns), figsize=(2.6 * len(columns) + 1, 5.2), sharey="row", squeeze=False
    )
    for j, col in enumerate(columns):
        x_all = np.array([r[col] for r in rows], dtype=float)
        log = col in log_columns
        edges = _edges(x_all, log)
        mids = 0.5 * (edges[1:] + edges[:-1])
        for servo in servos:
            rs = [r for r in rows if r["servo"] == servo]
            x = np.array([r[col] for r in rs], dtype=float)
            bal = _balanced(rs)
            settle = np.array(
                [r["settle_time_s"] if b else np.nan for r, b in zip(rs, bal, strict=True)]
            )
            idx = np.clip(np.digitize(x, edges) - 1, 0, _BINS - 1)
            frac = [bal[idx == k].mean() if np.any(idx == k) else np.nan for k in range(_BINS)]
            med = [
                np.nanmedian(settle[idx == k]) if np.any(np.isfinite(settle[idx == k])) else np.nan
                for k in range(_BINS)
            ]
            axes[0, j].plot(mids, frac, "o-", label=servo)
            axes[1, j].plot(mids, med, "o-", label=servo)
        for ax in axes[:, j]:
            if col in nominal:
                ax.axvline(nominal[col], color="k", ls=":", lw=1)
            ax.grid(True, alpha=0.3)
            if log:
                ax.set_xscale("log")
        axes[1, j].set_xlabel(col.split("__", 1)[1], fontsize=8)
    axes[0, 0].set_ylabel("balanced fraction")
    axes[0, 0].set_ylim(-0.05, 1.05)
    axes[1, 0].set_ylabel("median settle [s]\n(balanced runs)")
    axes[0, -1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    fig.suptitle("per varied parameter (binned; dotted: the configured value)")
    fig.tight_layout()
    path = out / "sweep_parameters.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _maps(
    out: Path,
    rows: list[dict[str, Any]],
    servos: Sequence[str],
    pairs: Sequence[tuple[str, str]],
    nominal: dict[str, float],
) -> list[Path]:
    paths = []
    for a, b in pairs:
        ca, cb = a.replace(".", "__"), b.replace(".", "__")
        fig, axes = plt.subplots(
            1,
            len(servos),
            figsize=(3.6 * len(servos), 3.4),
            sharex=True,
            sharey=True,
            squeeze=False,
        )
        for ax, servo in zip(axes[0], servos, strict=True):
            rs = [r for r in rows if r["servo"] == servo]
            bal = _balanced(rs)
            x = np.array([r[ca] for r in rs])
            y = np.array([r[cb] for r in rs])
            ax.scatter(x[bal], y[bal], s=9, c="tab:green", label="balanced")
            ax.scatter(x[~bal], y[~bal], s=9, c="tab:red", marker="x", label="fell / failed")
            if ca in nominal and cb in nominal:
                ax.plot(nominal[ca], nominal[cb], "k*", ms=12, label="configured")
            ax.set_title(f"{servo}: {bal.mean():.0%} balanced", fontsize=9)
            ax.set_xlabel(a.split(".", 1)[1], fontsize=8)
            ax.grid(True, alpha=0.3)
        axes[0, 0].set_ylabel(b.split(".", 1)[1], fontsize=8)
        axes[0, -1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
        fig.tight_layout()
        path = out / f"map_{ca}__vs__{cb}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def _step_errors(out: Path, rows: list[dict[str, Any]], servos: Sequence[str]) -> Path | None:
    data = [
        np.array(
            [
                abs(r["steady_state_error_rel"]) * 100
                for r in rows
                if r["servo"] == s and np.isfinite(r["steady_state_error_rel"])
            ]
        )
        for s in servos
    ]
    if not any(d.size for d in data):
        return None
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.boxplot(data, tick_labels=list(servos))
    ax.set_ylabel("|steady-state error| [% of the step]")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = out / "step_errors.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def sweep_report(sweep_dir: str | Path) -> dict[str, Any]:
    """Write the figures and ``report.md`` into ``sweep_dir/report``; returns the tables."""
    d = Path(sweep_dir)
    spec_path = d / "spec.yaml"
    if not spec_path.is_file():
        raise FileNotFoundError(f"{spec_path}: not a sweep directory (run `hydro sweep` first)")
    spec = yaml.safe_load(spec_path.read_text())
    rows = load_rows(d)
    if not rows:
        raise ValueError(f"{d}: no finished runs yet")
    servos = [s for s in spec["servos"] if any(r["servo"] == s for r in rows)]
    columns = [dr["key"].replace(".", "__") for dr in spec["draws"]]
    nominal = _nominal_values()
    for dr in spec["draws"]:
        if dr.get("nominal") is not None:
            nominal[dr["key"].replace(".", "__")] = dr["nominal"]
    out = d / "report"
    out.mkdir(exist_ok=True)
    log_columns = {
        dr["key"].replace(".", "__") for dr in spec["draws"] if dr["kind"] == "loguniform"
    }
    figures = [_per_parameter(out, rows, servos, columns, nominal, log_columns)]
    figures += _maps(out, rows, servos, [tuple(p) for p in spec.get("pairs", [])], nominal)
    step = _step_errors(out, rows, servos) if spec["experiment"] == "step" else None
    if step:
        figures.append(step)
    table = servo_table(rows, servos)
    md = [f"# Sweep `{spec['name']}`: {spec['experiment']}, {len(rows)} runs", ""]
    md += [
        "| servo | runs | failed | balanced | settle median [s] | settle p90 [s] |"
        " step error median | step error p90 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in table:
        md.append(
            f"| {t['servo']} | {t['runs']} | {t['failed']} | {t['balanced_fraction']:.1%} | "
            f"{t['settle_median_s']:.3g} | {t['settle_p90_s']:.3g} | "
            f"{t['step_error_median']:.3g} | {t['step_error_p90']:.3g} |"
        )
    md += [
        "",
        "Balanced fraction in the lowest and highest third of each varied parameter:",
        "",
        "| parameter | " + " | ".join(f"{s} low / high" for s in servos) + " |",
        "|---|" + "---|" * len(servos),
    ]
    thirds: dict[str, dict[str, tuple[float, float]]] = {}
    for col in columns:
        x = np.array([r[col] for r in rows], dtype=float)
        lo, hi = np.nanpercentile(x, [33.3, 66.7])
        cells = []
        for servo in servos:
            rs = [r for r in rows if r["servo"] == servo]
            xs = np.array([r[col] for r in rs], dtype=float)
            bal = _balanced(rs)
            a = float(bal[xs <= lo].mean()) if np.any(xs <= lo) else math.nan
            b = float(bal[xs >= hi].mean()) if np.any(xs >= hi) else math.nan
            thirds.setdefault(col, {})[servo] = (a, b)
            cells.append(f"{a:.0%} / {b:.0%}")
        md.append(f"| {col.split('__', 1)[1]} | " + " | ".join(cells) + " |")
    md += [""] + [f"![{p.stem}]({p.name})" for p in figures]
    errors = sorted({r["error"] for r in rows if r["error"]})
    if errors:
        md += ["", "Failed runs' errors:", ""] + [f"- {e}" for e in errors[:10]]
    (out / "report.md").write_text("\n".join(md) + "\n")
    result = {
        "spec": spec["name"],
        "experiment": spec["experiment"],
        "runs": len(rows),
        "servos": table,
        "thirds": thirds,
        "figures": [str(p) for p in figures],
        "report": str(out / "report.md"),
    }
    (out / "report.json").write_text(json.dumps(result, indent=2, allow_nan=True) + "\n")
    return result
