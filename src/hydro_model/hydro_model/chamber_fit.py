"""Identification of the chamber parameters b+-, Cc+- of eqs. (1)-(3) from sampled records.

Each chamber obeys the continuity equation of eq. (1) with the valve flow of eqs. (2)-(3)
and a laminar null leakage ``G`` through the valve:

    cap:  V+ dp+/dt / b+ + A+ ds/dt =  K_a sqrt(P - p+) u+  +  K_b sqrt(p+) u-  +  G (P - 2 p+)
    rod:  V- dp-/dt / b- - A- ds/dt = -K_a sqrt(p-) u+  -  K_b sqrt(P - p-) u-  +  G (P - 2 p-)

with ``u+ = max(u, 0)``, ``u- = min(u, 0)`` (the measured spool) and ``K_a, K_b`` the gains
of the two metering edges the chamber sees (which of Cc+ and Cc- they are depends on the
reading of eq. (3), ``flow_gain_reading``).

Identifiability:

* **Locked piston** (``ds/dt = 0``): ``V dp/dt = b K_a ... + b K_b ... + b G ...``. Only the
  products ``b K_a``, ``b K_b`` and ``b G`` are identifiable: scaling ``b`` up and every
  gain down explains the same pressures.
* **Moving piston**: the displacement flow ``A ds/dt`` is known without ``b``. With the
  products from a locked record, ``A ds/dt = c (b K phi - V dp/dt)`` has one unknown per
  chamber, the compliance ``c = 1/b``; then ``K = (b K) c``. Without a locked record the
  moving record alone gives ``K_a, K_b, G, c`` by least squares (``c`` then rests on the
  small compressibility share of the flow and is poorly determined).

Every signal passes the same zero-phase low-pass filter (``cutoff_hz``) before the least
squares: the relation is linear with constant coefficients, so it holds for the filtered
signals too, while noise, the hose's wave dynamics and the valve's high-frequency lag (the
uncertainty factor of eq. (8)) stay out. 95 % intervals treat the filtered samples as
``rate / (2 cutoff)``-fold correlated (the filter's bandwidth).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal as sg

from .cylinder import EDGES, edge_sources
from .nominal import NominalParams

__all__ = [
    "ChamberFit",
    "ChamberRecord",
    "FlowGainFit",
    "chamber_records",
    "fit_chamber",
    "flow_gains",
]

#: samples with a pressure this close to 0 or P are left out (the orifice's laminar zone)
_PRESSURE_MARGIN_PA = 3e5
_Z95 = 1.959964


@dataclass(frozen=True)
class ChamberRecord:
    """One chamber's filtered signals over one record (rows: samples)."""

    side: str  # "cap" or "rod"
    vdp: np.ndarray  # V dp/dt [m^3 Pa/s]
    flow: np.ndarray  # +-A ds/dt [m^3/s], the displacement flow in the continuity equation
    regressors: np.ndarray  # (n, 3): edge a [m sqrt(Pa)], edge b [m sqrt(Pa)], leak [Pa]
    correlation: float  # samples per independent sample (rate / (2 cutoff))

    @property
    def moving(self) -> bool:
        """Whether the displacement flow carries information (a free piston)."""
        return bool(np.any(self.flow != 0.0))


def chamber_records(
    nom: NominalParams,
    s_m: np.ndarray,
    p_cap_pa: np.ndarray,
    p_rod_pa: np.ndarray,
    spool_m: np.ndarray,
    rate_hz: float,
    cutoff_hz: float = 5.0,
    trim_s: float = 1.0,
    locked: bool = False,
) -> tuple[ChamberRecord, ChamberRecord]:
    """The cap and rod records of one run; ``locked``: the piston did not move (its
    displacement flow is exactly zero, not a noisy estimate of it)."""
    n = len(s_m)
    if not (len(p_cap_pa) == len(p_rod_pa) == len(spool_m) == n):
        raise ValueError("chamber_records: the signals must have the same length")
    trim = round(trim_s * rate_hz)
    if n < 2 * trim + round(4.0 * rate_hz / cutoff_hz):
        raise ValueError(
            f"only {n} samples: too short for a {cutoff_hz:g} Hz fit after trimming {trim_s:g} s"
        )
    s, pc, pr, u = (np.asarray(a, dtype=float) for a in (s_m, p_cap_pa, p_rod_pa, spool_m))
    ps = nom.supply_pressure_pa
    half = 0.5 * nom.stroke_m
    v_cap = nom.cap_pipe_volume_m3 + nom.cap_area_m2 * (half + s)
    v_rod = nom.rod_pipe_volume_m3 + nom.rod_area_m2 * (half - s)
    sos = sg.butter(4, cutoff_hz, fs=rate_hz, output="sos")

    def low(x: np.ndarray) -> np.ndarray:
        return sg.sosfiltfilt(sos, x)

    def rate(x: np.ndarray) -> np.ndarray:
        return np.gradient(x, 1.0 / rate_hz)

    def root(x: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(x, 0.0))

    up, down = np.maximum(u, 0.0), np.minimum(u, 0.0)
    ds = np.zeros(n) if locked else rate(s)
    keep = slice(trim, n - trim)
    ok = np.all(
        [(p > _PRESSURE_MARGIN_PA) & (p < ps - _PRESSURE_MARGIN_PA) for p in (pc, pr)], axis=0
    )
    mask = ok[keep]
    corr = max(1.0, rate_hz / (2.0 * cutoff_hz))
    cap = ChamberRecord(
        "cap",
        low(v_cap * rate(pc))[keep][mask],
        low(nom.cap_area_m2 * ds)[keep][mask],
        np.column_stack([low(root(ps - pc) * up), low(root(pc) * down), low(ps - 2.0 * pc)])[keep][
            mask
        ],
        corr,
    )
    rod = ChamberRecord(
        "rod",
        low(v_rod * rate(pr))[keep][mask],
        low(-nom.rod_area_m2 * ds)[keep][mask],
        np.column_stack([low(-root(pr) * up), low(-root(ps - pr) * down), low(ps - 2.0 * pr)])[
            keep
        ][mask],
        corr,
    )
    return cap, rod


@dataclass(frozen=True)
class ChamberFit:
    """What one chamber's records determine; None where they do not."""

    side: str
    products: tuple[float, float, float] | None  # b K_a, b K_b [m^2 Pa/(s sqrt(Pa))], b G
    products_ci95: tuple[tuple[float, float], ...] | None
    bulk_modulus_pa: float | None
    bulk_modulus_ci95: tuple[float, float] | None
    edge_gains: tuple[float, float] | None  # K_a, K_b [m^2/(s sqrt(Pa))]
    edge_gains_ci95: tuple[tuple[float, float], tuple[float, float]] | None
    leak_m3_s_pa: float | None
    nrmse_locked: float | None  # 1 - |residual| / |signal - mean|: 1 is a perfect fit
    nrmse_moving: float | None
    samples_locked: int
    samples_moving: int


def _lstsq(x: np.ndarray, y: np.ndarray, corr: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Coefficients, their covariance (correlation-corrected), NRMSE. The columns are
    scaled to unit norm first: they differ by many orders of magnitude."""
    norms = np.linalg.norm(x, axis=0)
    norms[norms == 0.0] = 1.0
    xs = x / norms
    theta_s, *_ = np.linalg.lstsq(xs, y, rcond=None)
    theta = theta_s / norms
    r = y - x @ theta
    dof = max(1, len(y) - x.shape[1])
    cov = float(r @ r) / dof * np.linalg.pinv(xs.T @ xs) / np.outer(norms, norms) * corr
    ref = float(np.linalg.norm(y - y.mean()))
    return theta, cov, (1.0 - float(np.linalg.norm(r)) / ref) if ref > 0 else math.nan


def _ci(value: float, sd: float) -> tuple[float, float]:
    return (value - _Z95 * sd, value + _Z95 * sd)


def fit_chamber(records: Sequence[ChamberRecord]) -> ChamberFit:
    """Fit one chamber from its locked and moving records (see the module docstring)."""
    if not records:
        raise ValueError("fit_chamber: no records")
    side = records[0].side
    locked = [r for r in records if not r.moving]
    moving = [r for r in records if r.moving]
    corr = max(r.correlation for r in records)
    products = products_ci = None
    nr_locked = nr_moving = None
    b = b_ci = gains = gains_ci = leak = None
    if locked:
        x = np.vstack([r.regressors for r in locked])
        y = np.concatenate([r.vdp for r in locked])
        th, cov, nr_locked = _lstsq(x, y, corr)
        sd = np.sqrt(np.diag(cov))
        products = (float(th[0]), float(th[1]), float(th[2]))
        products_ci = tuple(_ci(float(v), float(e)) for v, e in zip(th, sd, strict=True))
    if moving:
        z = np.concatenate([r.flow for r in moving])
        if products is not None:
            # one unknown: A ds/dt = c (b K phi - V dp/dt)
            w = np.concatenate([r.regressors @ np.array(products) - r.vdp for r in moving])
            c_arr, c_cov, nr_moving = _lstsq(w[:, None], z, corr)
            c, c_sd = float(c_arr[0]), float(math.sqrt(c_cov[0, 0]))
            rel_c = c_sd / abs(c) if c else math.inf
            gains = (products[0] * c, products[1] * c)
            gains_ci = tuple(  # type: ignore[assignment]
                _ci(g, abs(g) * math.hypot(rel_c, _rel_sd(products_ci, i, products)))
                for i, g in enumerate(gains)
            )
            leak = products[2] * c
        else:
            # moving only: A ds/dt = K_a phi_a + K_b phi_b + G psi - c V dp/dt
            x = np.vstack([np.column_stack([r.regressors, -r.vdp]) for r in moving])
            th, cov, nr_moving = _lstsq(x, z, corr)
            sd = np.sqrt(np.diag(cov))
            c, rel_c = float(th[3]), float(sd[3] / abs(th[3])) if th[3] else math.inf
            gains = (float(th[0]), float(th[1]))
            gains_ci = (_ci(gains[0], float(sd[0])), _ci(gains[1], float(sd[1])))
            leak = float(th[2])
        if c > 0:
            b = 1.0 / c
            b_ci = (b / (1.0 + _Z95 * rel_c), b / max(1.0 - _Z95 * rel_c, 1e-12))
    return ChamberFit(
        side,
        products,
        products_ci,
        b,
        b_ci,
        gains,
        gains_ci,
        leak,
        nr_locked,
        nr_moving,
        sum(len(r.vdp) for r in locked),
        sum(len(r.vdp) for r in moving),
    )


def _rel_sd(ci: tuple[tuple[float, float], ...] | None, i: int, values: tuple[float, ...]) -> float:
    if ci is None or not values[i]:
        return 0.0
    return (ci[i][1] - ci[i][0]) / (2.0 * _Z95) / abs(values[i])


@dataclass(frozen=True)
class FlowGainFit:
    """Cc+ and Cc- [m^2/(s sqrt(Pa))] with 95 % intervals, from the four metering edges."""

    cap_flow_gain: float
    rod_flow_gain: float
    cap_flow_gain_ci95: tuple[float, float]
    rod_flow_gain_ci95: tuple[float, float]


def flow_gains(reading: str, cap: ChamberFit, rod: ChamberFit) -> FlowGainFit | None:
    """Combine the edges into Cc+- by the reading of eq. (3) (inverse-variance means).

    Edges: the cap chamber's ``a`` is supply-to-cap, ``b`` cap-to-tank; the rod chamber's
    ``a`` is rod-to-tank, ``b`` supply-to-rod. ``eq3``: Cc+ on the supply edges, Cc- on the
    tank edges; ``table2``: Cc+ on the cap side, Cc- on the rod side.
    """
    if cap.edge_gains is None or rod.edge_gains is None:
        return None
    assert cap.edge_gains_ci95 is not None and rod.edge_gains_ci95 is not None
    edges = {
        "cap_supply": (cap.edge_gains[0], cap.edge_gains_ci95[0]),
        "cap_tank": (cap.edge_gains[1], cap.edge_gains_ci95[1]),
        "rod_tank": (rod.edge_gains[0], rod.edge_gains_ci95[0]),
        "rod_supply": (rod.edge_gains[1], rod.edge_gains_ci95[1]),
    }
    sources = dict(zip(EDGES, edge_sources(reading), strict=True))
    plus = tuple(e for e in EDGES if sources[e] == "Cc+")
    minus = tuple(e for e in EDGES if sources[e] == "Cc-")

    def mean(names: tuple[str, ...]) -> tuple[float, tuple[float, float]]:
        vals = [edges[n][0] for n in names]
        sds = [max((edges[n][1][1] - edges[n][1][0]) / (2 * _Z95), 1e-30) for n in names]
        w = [1.0 / sd**2 for sd in sds]
        m = sum(wi * v for wi, v in zip(w, vals, strict=True)) / sum(w)
        return m, _ci(m, 1.0 / math.sqrt(sum(w)))

    cp, cp_ci = mean(plus)
    cm, cm_ci = mean(minus)
    return FlowGainFit(cp, cm, cp_ci, cm_ci)
