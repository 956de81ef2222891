"""Figures in the manner of the paper (matplotlib, written as PNG without a display)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["bode_fit"]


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
