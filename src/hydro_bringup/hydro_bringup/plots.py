"""Figures in the manner of the paper (matplotlib, written as PNG without a display)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = [
    "bode_fit",
    "chamber_fit_figure",
    "phase_figure",
    "run_figures",
    "step_figure",
    "time_figure",
]


def bode_fit(
    path: Path,
    f_hz: np.ndarray,
    measured: np.ndarray,
    fitted: np.ndarray,
    nominal: np.ndarray,
    coherence: np.ndarray,
    band_hz: tuple[float, float],
    title: str,
    valid_hz: float | None = None,
) -> Path:
    """Bode plot of the measured ``v -> C_f`` factor against the fit and Table II;
    ``valid_hz``: the fit's valid band ends there (a dotted line, said in the legend)."""
    fig, (ax_m, ax_p, ax_c) = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for h, style, label in (
        (measured, ".", "SIL plant (measured)"),
        (fitted, "-", "fit of eq. (8)"),
        (nominal, "--", "Table II"),
    ):
        ax_m.semilogx(f_hz, 20 * np.log10(np.abs(h)), style, ms=2, label=label)
        ax_p.semilogx(f_hz, np.degrees(np.unwrap(np.angle(h))), style, ms=2, label=label)
    for ax in (ax_m, ax_p, ax_c):
        ax.axvspan(*band_hz, color="0.9", zorder=-1)
        ax.grid(True, which="both", alpha=0.3)
        if valid_hz is not None:
            from hydro_model.identification import VALID_MAG_DB, VALID_PHASE_DEG

            label = (
                f"eq. (8) within {VALID_MAG_DB:g} dB, {VALID_PHASE_DEG:g} deg up to "
                f"{valid_hz:.3g} Hz; above: hose and valve dynamics it leaves out"
                if ax is ax_m
                else None
            )
            ax.axvline(valid_hz, color="k", ls=":", lw=1.0, label=label)
    ax_c.semilogx(f_hz, coherence, "k.", ms=2)
    ax_m.set_ylabel("|unc| [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_c.set_ylabel("coherence")
    ax_c.set_xlabel("frequency [Hz]  (shaded: fitted band)")
    ax_m.legend(fontsize=7)
    ax_m.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def factor_bode(
    path: Path,
    f_hz: np.ndarray,
    response: np.ndarray,
    coherence: np.ndarray,
    fit: Any,
    nominal: tuple[float, float, float],
    f_max_hz: float,
    title: str,
    valid_hz: float | None = None,
) -> Path:
    """:func:`bode_fit` of the uncertainty factor itself: the measured ``v -> C_f`` response
    with the fit's leakage pole and the ZOH integrator divided out, against the fitted and
    the ``nominal`` ``(u1, u2, u3)`` of eq. (8), up to ``f_max_hz``; ``valid_hz``: where the
    fit stops describing the measurement (``hydro_model.identification.valid_up_to_hz``)."""
    from hydro_model.identification import factor_response

    sel = (f_hz > 0) & (f_hz <= f_max_hz)
    f = f_hz[sel]
    s = 2j * np.pi * f
    measured = response[sel] * (s + fit.leak_rate_1_s) / s
    integ = factor_response(f, 1.0, 1.0, 1.0, 0.0, fit.rate_hz)
    return bode_fit(
        path,
        f,
        measured / integ,
        factor_response(f, fit.u1, fit.u2, fit.u3, 0.0, fit.rate_hz) / integ,
        factor_response(f, *nominal, 0.0, fit.rate_hz) / integ,
        coherence[sel],
        fit.band_hz,
        title,
        valid_hz,
    )


def chamber_fit_figure(
    path: Path,
    panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, str]],
    title: str,
) -> Path:
    """Measured against model, one panel per ``(title, t_s, measured, model, ylabel)``:
    the chamber continuity of eqs. (1)-(3) on the low-passed signals."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.4 * len(panels)), squeeze=False)
    for ax, (name, t, measured, model, ylabel) in zip(axes[:, 0], panels, strict=True):
        ax.plot(t, measured, "k-", lw=1.0, label="measured")
        ax.plot(t, model, "C1--", lw=1.0, label="fitted model")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(ylabel)
    axes[-1, 0].set_xlabel("sample time [s] (fitted samples, low-passed)")
    _finish(fig, axes[:, 0], title)
    path.parent.mkdir(parents=True, exist_ok=True)
    return _save(fig, path)


def _finish(fig: Any, axes: Any, title: str) -> Any:
    """Grid, legends outside the data (right), title, layout."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _wrap_deg(rad: np.ndarray) -> np.ndarray:
    """Angles in (-180, 180] deg (a pendulum that fell does not unwrap to -300 deg)."""
    return np.degrees(np.angle(np.exp(1j * np.asarray(rad))))


def _robust_limits(*arrays: np.ndarray, pad: float = 0.15) -> tuple[float, float] | None:
    """y-limits from the 1st-99th percentiles of the data (a saturated outlier does not
    flatten the range that matters)."""
    parts = [a[np.isfinite(a)] for a in arrays if a.size]
    data = np.concatenate(parts) if parts else np.empty(0)
    if data.size == 0:
        return None
    lo, hi = np.percentile(data, [1, 99])
    span = max(hi - lo, 1e-9)
    return float(lo - pad * span), float(hi + pad * span)


def _mark_clipped(
    ax: Any, curves: list[tuple[str, np.ndarray, np.ndarray]], lim: tuple[float, float], unit: str
) -> None:
    """Where a curve leaves the axis (robust limits): red triangles at the edge, and the
    range it reaches said in the panel's title."""
    said = []
    for name, t, y in curves:
        out_lo, out_hi = y < lim[0], y > lim[1]
        if not (out_lo.any() or out_hi.any()):
            continue
        for out, edge, mark in ((out_lo, lim[0], "v"), (out_hi, lim[1], "^")):
            if out.any():
                ax.plot(t[out], np.full(int(out.sum()), edge), mark, color="r", ms=4,
                        clip_on=False, label=None)  # fmt: skip
        said.append(f"{name} {np.nanmin(y):.4g} to {np.nanmax(y):.4g} {unit}")
    if said:
        ax.set_title("axis clipped (red marks): " + ", ".join(said), fontsize=8, loc="right")


def _motion_end_s(t_s: np.ndarray, theta_deg: np.ndarray, rate_deg_s: np.ndarray) -> float:
    """When the pendulum's motion is over: the last instant outside the settle band
    (1 deg) or faster than 5 deg/s."""
    from .analysis import SETTLE_DEG

    moving = np.flatnonzero((np.abs(theta_deg) >= SETTLE_DEG) | (np.abs(rate_deg_s) >= 5.0))
    return float(t_s[moving[-1]]) if moving.size else float(t_s[-1])


def _events(axes: Any, events: dict[str, float | None]) -> None:
    """Vertical markers on every panel, labelled on the first."""
    styles = {"control start": ("k", ":"), "settled": ("g", "--"), "gave up": ("r", "-")}
    for name, t in events.items():
        if t is None:
            continue
        color, ls = styles.get(name, ("0.4", ":"))
        for i, ax in enumerate(axes):
            ax.axvline(t, color=color, ls=ls, lw=1.0, label=name if i == 0 else None)


def _safe_times(s: Any) -> np.ndarray:
    """Times of the samples for which no spool command came (the servo's explicit stops
    and samples it skipped): the valve side was at its safe spool then."""
    have = np.round(s.cmd_t_s * 1e6)
    missing = s.t_s[~np.isin(np.round(s.t_s * 1e6), have)]
    return np.unique(np.concatenate([missing[:-1], s.stop_t_s]))  # the last: the run ended


def time_figure(series: Any, title: str, summary: dict[str, Any]) -> Any:
    """Fig. 8 in our form: spool, force, pressures, piston, angles against time."""
    s = series
    c = s.custom
    t0 = float(c.get("control_start_s", "0") or 0)
    limit_deg = float(c.get("angle_limit_deg", "nan"))
    theta = _wrap_deg(s.pendulum_rad)
    beyond = np.flatnonzero(np.abs(theta) > limit_deg) if np.isfinite(limit_deg) else []
    fig, axes = plt.subplots(5, 1, figsize=(9, 11.5), sharex=True)
    ax = axes[0]
    ax.plot(s.t_s, s.spool_m * 1e3, lw=2.0, color="0.75", label="spool (measured)")
    ax.plot(s.cmd_t_s, s.cmd_m * 1e3, lw=0.7, color="C0", label="command u")
    travel = float(np.nanmax(np.abs(s.cmd_m))) * 1e3 if s.cmd_m.size else 0.0
    ax.set_ylabel("spool [mm]")
    safe = _safe_times(s)
    if safe.size:
        ax.plot(
            safe,
            np.full(safe.size, ax.get_ylim()[0]),
            "|",
            color="r",
            ms=8,
            label=f"no command ({safe.size} samples: valve safe)",
        )
    ax.set_title(f"largest command {travel:.3g} mm", fontsize=8, loc="right")
    ax = axes[1]
    ax.plot(s.t_s, s.force_n, lw=0.8, label="F = A+ p+ - A- p-")
    ax.plot(s.ref_t_s, s.ref_n, "--", lw=0.8, label="F^d (balancer)")
    after = s.t_s >= t0
    lim = _robust_limits(s.force_n[after], s.ref_n[s.ref_t_s >= t0] if s.ref_n.size else s.ref_n)
    if lim is not None:
        ax.set_ylim(*lim)
        _mark_clipped(ax, [("F", s.t_s, s.force_n), ("F^d", s.ref_t_s, s.ref_n)], lim, "N")
    ax.set_ylabel("force [N]")
    ax = axes[2]
    ax.plot(s.t_s, s.cap_pa / 1e6, lw=0.8, label="p+ (cap)")
    ax.plot(s.t_s, s.rod_pa / 1e6, lw=0.8, label="p- (rod)")
    ax.set_ylabel("pressure [MPa]")
    ax = axes[3]
    ax.plot(s.t_s, s.piston_m * 1e3, lw=0.8, label="piston s")
    for key, sign in (("cap_stroke_m", 1), ("rod_stroke_m", -1)):
        stroke = float(c.get(key, "nan"))
        if np.isfinite(stroke):
            ax.axhline(sign * stroke * 1e3, color="r", lw=0.6, ls=":")
            ax.text(s.t_s[-1], sign * stroke * 1e3, " end stop", fontsize=7, color="r", va="center")
    ax.set_ylabel("piston [mm]")
    ax = axes[4]
    ax.plot(s.t_s, theta, lw=0.8, label="pendulum theta")
    ax.plot(s.t_s, np.degrees(s.joint_rad), lw=0.8, label="joint phi")
    if np.isfinite(limit_deg):
        for sign in (1, -1):
            ax.axhline(sign * limit_deg, color="r", lw=0.6, ls=":", label=None)
        ax.text(s.t_s[-1], limit_deg, " give-up limit", fontsize=7, color="r", va="bottom")
    ax.set_ylabel("angle [deg]")
    ax.set_xlabel("time [s]")
    _events(
        axes,
        {
            "control start": t0,
            "settled": summary.get("settle_time_s"),
            "gave up": float(s.t_s[beyond[0]]) if len(beyond) else None,
        },
    )
    return _finish(fig, axes, title)


def step_figure(series: Any, title: str, summary: dict[str, Any]) -> Any:
    """Fig. 6 in our form: the force step, its first 100 ms zoomed, the spool."""
    s = series
    c = s.custom
    t_step = float(c.get("step_time_s", c.get("control_start_s", "0")) or 0)
    f_ref = float(c.get("force_ref_n", "nan"))
    fig, axes = plt.subplots(3, 1, figsize=(9, 8))
    ax = axes[0]
    ax.plot(s.t_s, s.force_n, lw=0.8, label="F")
    ax.plot(s.ref_t_s, s.ref_n, "--", lw=0.8, label="F^d")
    ax.set_ylabel("force [N]")
    ax.set_xlabel("time [s]")
    ax.axvspan(t_step - 0.01, t_step + 0.1, color="0.92", zorder=-1, label="zoomed below")
    ax = axes[1]
    zoom = (s.t_s >= t_step - 0.01) & (s.t_s <= t_step + 0.1)
    ax.plot((s.t_s[zoom] - t_step) * 1e3, s.force_n[zoom], ".-", ms=2, lw=0.8, label="F")
    zr = (s.ref_t_s >= t_step - 0.01) & (s.ref_t_s <= t_step + 0.1)
    ax.step((s.ref_t_s[zr] - t_step) * 1e3, s.ref_n[zr], "--", where="post", lw=0.8, label="F^d")
    err = summary.get("steady_state_error_n")
    over = summary.get("overshoot_rel")
    if np.isfinite(f_ref):
        ax.axhline(f_ref, color="0.5", lw=0.6)
        note = []
        if over is not None:
            note.append(f"overshoot {100 * over:.0f} %")
        if err is not None:
            note.append(f"steady-state error {err:.3g} N (mean of the last 0.2 s)")
        ax.set_title("; ".join(note), fontsize=8, loc="right")
    ax.set_ylabel("force [N]")
    ax.set_xlabel("time after the step [ms]")
    ax = axes[2]
    ax.plot(s.cmd_t_s, s.cmd_m * 1e3, lw=0.8, label="command u")
    ax.set_ylabel("spool [mm]")
    ax.set_xlabel("time [s]")
    return _finish(fig, axes, title)


def phase_figure(series: Any, title: str) -> Any:
    """Fig. 9 in two dimensions: theta against its rate, and the piston velocity."""
    s = series
    th = _wrap_deg(s.pendulum_rad)
    thdot = s.rate(np.unwrap(s.pendulum_rad) * 180 / np.pi)
    vel = s.rate(s.piston_m) * 1e3
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    ax = axes[0]
    # the colours span the motion (a catch is over in a second of a 10 s run); later is
    # the colour scale's end
    t_end = min(float(s.t_s[-1]), max(0.2, 1.2 * _motion_end_s(s.t_s, th, thdot)))
    sc = ax.scatter(th, thdot, c=s.t_s, s=2, cmap="viridis", vmin=float(s.t_s[0]), vmax=t_end)
    ax.plot([th[0]], [thdot[0]], "go", ms=6, label="start")
    ax.plot([0], [0], "rx", ms=8, mew=2, label="upright, at rest")
    ax.set_xlabel("pendulum angle theta [deg]")
    ax.set_ylabel("theta rate [deg/s]")
    later = t_end < float(s.t_s[-1])
    fig.colorbar(sc, ax=ax, label="time [s]" + (" (later: the top colour)" if later else ""),
                 extend="max" if later else "neither")  # fmt: skip
    ax = axes[1]
    ax.plot(s.t_s, vel, lw=0.8, label="piston velocity")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("piston velocity [mm/s]")
    _finish(fig, axes, title)
    # the trajectory's legend inside its panel: outside, the colour bar would cover it
    axes[0].legend(loc="upper right", fontsize=8, framealpha=0.8)
    return fig


def run_figures(series: Any, out: Path, summary: dict[str, Any] | None = None) -> list[Path]:
    """The figures of one run: time responses (Figs. 6/8) and, for the pendulum, the phase
    portrait of Fig. 9 in two dimensions. ``summary`` adds its markers (settle time ...)."""
    c = series.custom
    summary = summary or {}
    servo = f"{c.get('servo', '?')} servo"
    if c.get("experiment") == "step":
        f_ref = c.get("force_ref_n", "?")
        fig = step_figure(series, f"Force step to {f_ref} N, {servo}", summary)
        return [_save(fig, out / "step_response.png")]
    law = c.get("balancer_law", "")
    return [
        _save(
            time_figure(series, f"Pendulum, {servo}, {law} balancer", summary),
            out / "time_response.png",
        ),
        _save(phase_figure(series, f"Pendulum trajectory, {servo}"), out / "trajectory.png"),
    ]
