"""Identification from recorded bags alone: the uncertainty factor of eq. (8) from an
excitation experiment's ``v -> C_f``.

For each sample ``k`` of the excitation window the bag holds the measured pressures, the
piston position and the spool command ``u_k`` computed from that sample. With the nominal
model the node ran with (its recorded parameters): ``y_k = C_f`` (eq. 5) and ``v_k = g_f
u_k`` (eq. 6, the nominal-integrator input that ``u_k`` realises). The Welch estimate of
``v_k -> y_{k+1} - y_k`` (several bags: their spectra summed) is fitted as in
:mod:`hydro_model.identification`; the fit quality is given in frequency (coherence in the
band) and in time (NRMSE of ``y_{k+1} - y_k`` simulated from ``v`` by the fitted model).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.signal as sg
import yaml

from hydro_model import NominalParams, casimir, input_gain
from hydro_model.identification import FactorFit, fit_uncertainty_factor

from ..analysis import load_series, node_parameters

__all__ = ["BagFit", "excitation_record", "fit_bags", "fit_summary", "overlay_text"]

#: the fitter's lower bound on u2 (hydro_model.identification)
U2_LOWER_BOUND = 1e-4
#: the node whose recorded parameters hold the nominal model the experiment used
_NOMINAL_FROM = ("experiment", "force_servo", "plant_sim", "rig_emulator")


@dataclass(frozen=True)
class BagFit:
    """The fit, the data it came from, and how well it explains them."""

    fit: FactorFit
    nominal: NominalParams
    bags: tuple[Path, ...]
    f_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    mean_coherence_in_band: float
    nrmse_time: float  # 1 - |dy - dy_model| / |dy - mean|: 1 is a perfect fit


def excitation_record(bag: Path) -> tuple[np.ndarray, np.ndarray, float, NominalParams]:
    """``v_k`` [N/s], ``y_k = C_f`` [N], the sample rate and the nominal model, over the
    longest run of consecutive samples that each got a spool command."""
    params = node_parameters(bag)
    source = next((n for n in _NOMINAL_FROM if n in params), None)
    if source is None:
        raise ValueError(f"{bag}: no recorded parameters of {_NOMINAL_FROM}; not a hydro bag")
    nom = NominalParams.from_values(params[source])
    guard = float(params.get("experiment", {}).get("gf_guard_pa", 1e5))
    s = load_series(bag)
    cmd = dict(zip(np.round(s.cmd_t_s * 1e6).astype(np.int64), s.cmd_m, strict=True))
    keys = np.round(s.t_s * 1e6).astype(np.int64)
    has = np.array([k in cmd for k in keys])
    moving = has & np.array([abs(cmd.get(k, 0.0)) > 0.0 for k in keys])
    if not moving.any():
        raise ValueError(f"{bag}: no spool commands to fit (an excitation experiment's bag?)")
    # the longest run of samples with commands
    edges = np.flatnonzero(np.diff(np.concatenate([[0], has.astype(int), [0]])))
    starts, ends = edges[::2], edges[1::2]
    i = int(np.argmax(ends - starts))
    sl = slice(int(starts[i]), int(ends[i]))
    u = np.array([cmd[k] for k in keys[sl]])
    pc, pr, x = s.cap_pa[sl], s.rod_pa[sl], s.piston_m[sl]
    y = np.array([casimir(nom, xi, a, b) for xi, a, b in zip(x, pc, pr, strict=True)])
    g = np.array(
        [
            input_gain(nom, xi, a, b, 1.0 if ui >= 0 else -1.0, guard)
            for xi, a, b, ui in zip(x, pc, pr, u, strict=True)
        ]
    )
    if u.size < 1000:
        raise ValueError(f"{bag}: only {u.size} commanded samples in a row; excite longer")
    dt_s = float(np.median(np.diff(s.t_s[sl])))
    return g * u, y, 1.0 / dt_s, nom


def fit_bags(
    bags: Sequence[Path],
    band_hz: tuple[float, float] = (1.0, 20.0),
    min_coherence: float = 0.95,
    nperseg: int = 4096,
) -> BagFit:
    """Fit eq. (8) to the summed spectra of ``bags`` (one nominal model: the first's)."""
    pvy = pvv = pyy = None
    rate = 0.0
    nom = None
    records = []
    for bag in bags:
        v, y, rate, nom_b = excitation_record(Path(bag))
        nom = nom or nom_b
        dy = np.diff(y)
        vv = v[: dy.size]
        n = min(nperseg, dy.size)
        f, a = sg.csd(vv, dy, fs=rate, nperseg=n)
        _, b = sg.welch(vv, fs=rate, nperseg=n)
        _, c = sg.welch(dy, fs=rate, nperseg=n)
        pvy, pvv, pyy = (a, b, c) if pvy is None else (pvy + a, pvv + b, pyy + c)
        records.append((v, y))
    assert pvy is not None and pvv is not None and pyy is not None and nom is not None
    h = pvy / pvv
    coh = np.abs(pvy) ** 2 / (pvv * pyy)
    fit = fit_uncertainty_factor(
        f, h, coh, rate, band_hz, min_coherence, (nom.u1_s, nom.u2, nom.u3)
    )
    band = (f >= band_hz[0]) & (f <= band_hz[1])
    return BagFit(
        fit,
        nom,
        tuple(Path(b) for b in bags),
        f,
        h,
        coh,
        float(np.mean(coh[band])) if band.any() else float("nan"),
        _nrmse(records, fit),
    )


def _nrmse(records: list[tuple[np.ndarray, np.ndarray]], fit: FactorFit) -> float:
    """Time-domain fit: ``y_{k+1} - y_k`` from ``v`` through the fitted ZOH model, in the
    band the fit covers (both sides band-passed alike), against the measured increments."""
    t = 1.0 / fit.rate_hz
    num = [fit.u1 * fit.u2 * fit.u3, fit.u3]
    den = np.polymul([fit.u1, 1.0], [1.0, fit.leak_rate_1_s])
    b, a, _ = sg.cont2discrete((num, den), t, method="zoh")
    sos = sg.butter(2, fit.band_hz, btype="band", fs=fit.rate_hz, output="sos")
    err = ref = 0.0
    for v, y in records:
        # y_model[k] from v up to k - 1 (the ZOH image is strictly proper): increments
        # y_model[k+1] - y_model[k] line up with the measured y[k+1] - y[k]
        m = sg.sosfiltfilt(sos, np.diff(sg.lfilter(np.ravel(b), a, v)))
        d = sg.sosfiltfilt(sos, np.diff(y))
        skip = min(d.size // 10, round(fit.rate_hz))  # the filters' start-up
        err += float(np.sum((d[skip:] - m[skip:]) ** 2))
        ref += float(np.sum((d[skip:] - d[skip:].mean()) ** 2))
    return 1.0 - float(np.sqrt(err / ref)) if ref > 0 else float("nan")


def overlay_text(result: BagFit, when: dt.datetime | None = None) -> str:
    """A ROS 2 params overlay holding only the identified keys, under ``/**`` (every node
    that reads Table II), each with the bags, the date and its 95 % interval."""
    when = when or dt.datetime.now().astimezone()
    fit = result.fit
    names = ", ".join(str(b) for b in result.bags)
    ci = fit.ci95 or ((np.nan, np.nan),) * 3
    lines = [
        "# hydro identify: eq. (8) fitted from " + names,
        f"# on {when:%Y-%m-%d %H:%M %Z}; band {fit.band_hz[0]:g}-{fit.band_hz[1]:g} Hz, "
        f"{fit.points} points, mean coherence {result.mean_coherence_in_band:.3f}, "
        f"NRMSE fit {result.nrmse_time:.3f}",
        "# use: --params config/rig.yaml --params THIS_FILE (later files win)",
        "/**:",
        "  ros__parameters:",
    ]
    for key, value, (lo, hi) in (
        ("u1_s", fit.u1, ci[0]),
        ("u2", fit.u2, ci[1]),
        ("u3", fit.u3, ci[2]),
    ):
        if key == "u2" and value <= U2_LOWER_BOUND * 1.001:
            lines.append(
                "    # u2: not identified (the fit ends on its bound: the zero 1/(u1 u2) lies "
                "above the Nyquist frequency); the base file's value stays"
            )
            continue
        lines.append(f"    {key}: {value:.6g}  # 95 % CI [{lo:.4g}, {hi:.4g}]")
    text = "\n".join(lines) + "\n"
    yaml.safe_load(text)  # a valid params file, or fail here rather than in the next run
    return text


def fit_summary(result: BagFit) -> dict[str, Any]:
    """JSON-ready figures of the fit, beside the nominal (Table II) values."""
    nom = result.nominal
    return {
        **result.fit.as_dict(),
        "bags": [str(b) for b in result.bags],
        "table2": {"u1": nom.u1_s, "u2": nom.u2, "u3": nom.u3},
        "mean_coherence_in_band": result.mean_coherence_in_band,
        "nrmse_time": result.nrmse_time,
    }
