"""Figures in the manner of the paper (matplotlib, written as PNG without a display)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["bode_fit", "run_figures"]


def bode_fit(
    path: Path,
    f_hz: np.ndarray,
    measured: np.ndarray,
    fitted: np.ndarray,
    nominal: np.ndarray,
    coherence: np.ndarray,
    band_hz: tuple[float, float],
    title: str,
) -> Path:
    """Bode plot of the measured ``v -> C_f`` factor against the fit and Table II."""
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
    ax_c.semilogx(f_hz, coherence, "k.", ms=2)
    ax_m.set_ylabel("|unc| [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_c.set_ylabel("coherence")
    ax_c.set_xlabel("frequency [Hz]  (shaded: fitted band)")
    ax_m.legend()
    ax_m.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _finish(fig: Any, axes: Any, path: Path, title: str) -> Path:
    """Grid, title, layout; write the PNG and free the figure."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fig_time(series: object, path: Path, title: str) -> Path:
    s = series
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    axes[0].plot(s.cmd_t_s, s.cmd_m * 1e3, lw=0.8, label="command u")
    axes[0].plot(s.t_s, s.spool_m * 1e3, lw=0.8, label="spool (measured)")
    axes[0].set_ylabel("spool [mm]")
    axes[0].legend(loc="upper right")
    axes[1].plot(s.t_s, s.force_n, lw=0.8, label="F = A+ p+ - A- p-")
    axes[1].plot(s.ref_t_s, s.ref_n, "--", lw=0.8, label="F^d")
    axes[1].set_ylabel("force [N]")
    axes[1].legend(loc="upper right")
    axes[2].plot(s.t_s, np.degrees(s.pendulum_rad), lw=0.8, label="pendulum theta")
    axes[2].plot(s.t_s, np.degrees(s.joint_rad), lw=0.8, label="joint phi")
    axes[2].set_ylabel("angle [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="upper right")
    return _finish(fig, axes, path, title)


def _fig_step(series: object, path: Path, title: str) -> Path:
    s = series
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    axes[0].plot(s.cmd_t_s, s.cmd_m * 1e3, lw=0.8)
    axes[0].set_ylabel("spool command u [mm]")
    axes[1].plot(s.t_s, s.force_n, lw=0.8, label="F")
    axes[1].plot(s.ref_t_s, s.ref_n, "--", lw=0.8, label="F^d")
    axes[1].set_ylabel("force [N]")
    axes[1].set_xlabel("time [s]")
    axes[1].legend()
    return _finish(fig, axes, path, title)


def _fig_phase(series: object, path: Path, title: str) -> Path:
    s = series
    sdot = s.rate(s.piston_m)
    th = np.degrees(s.pendulum_rad)
    thdot = s.rate(th)
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(sdot, th, thdot, lw=0.8)
    ax.scatter([sdot[0]], [th[0]], [thdot[0]], color="g", label="start")
    ax.scatter([0], [0], [0], color="r", marker="x", label="origin")
    ax.set_xlabel("piston velocity [m/s]")
    ax.set_ylabel("theta [deg]")
    ax.set_zlabel("theta rate [deg/s]")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_figures(series: object, out: Path) -> list[Path]:
    """The figures of one run: time responses (Figs. 6/8) and, for the pendulum, Fig. 9."""
    c = series.custom
    label = f"{c.get('experiment', '')}, {c.get('servo', '')} servo"
    if c.get("experiment") == "step":
        return [_fig_step(series, out / "step_response.png", f"force step ({label})")]
    law = c.get("balancer_law", "")
    return [
        _fig_time(series, out / "time_response.png", f"pendulum ({label}, {law} balancer)"),
        _fig_phase(series, out / "trajectory.png", f"(s_dot, theta, theta_dot), {label}"),
    ]
