"""Identification from recorded bags alone: the chamber parameters b+-, Cc+- of eqs.
(1)-(3) (:mod:`hydro_model.chamber_fit`: products from locked-piston bags, the split from a
bag with piston motion) and the uncertainty factor of eq. (8) from an excitation
experiment's ``v -> C_f``, against the identified chambers where they were identified.

A bag counts as locked when its piston moved less than :data:`LOCKED_TOLERANCE_M`.

For each sample ``k`` of the excitation window the bag holds the measured pressures, the
piston position and the spool command ``u_k`` computed from that sample. With the nominal
model the node ran with (its recorded parameters): ``y_k = C_f`` (eq. 5) and ``v_k = g_f
u_k`` (eq. 6, the nominal-integrator input that ``u_k`` realises). The Welch estimate of
``v_k -> y_{k+1} - y_k`` (several bags: their spectra summed) is fitted as in
:mod:`hydro_model.identification`; the fit quality is given in frequency (coherence in the
band) and in time (NRMSE of ``y_{k+1} - y_k`` simulated from ``v`` by the fitted model).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.signal as sg
import yaml

from hydro_model import NominalParams, casimir, input_gain
from hydro_model.chamber_fit import (
    ChamberFit,
    ChamberRecord,
    FlowGainFit,
    chamber_records,
    fit_chamber,
    flow_gains,
)
from hydro_model.identification import FactorFit, fit_uncertainty_factor

from ..analysis import (
    NOMINAL_FROM,
    RunSeries,
    load_series,
    node_parameters,
    recorded_nominal,
    sample_period_s,
)

__all__ = [
    "LOCKED_TOLERANCE_M",
    "OVERLAY_NODES",
    "BagFit",
    "chamber_model",
    "command_match",
    "excitation_record",
    "fit_bags",
    "fit_summary",
    "overlay_entries",
    "overlay_text",
    "sample_period",
]

#: a bag whose piston moved less than this [m] is a locked-piston bag
LOCKED_TOLERANCE_M = 1e-4
#: the nodes that design from the nominal model; an overlay never touches the plant's
#: own values (on the SIL those are the truth the fit is checked against)
OVERLAY_NODES = ("force_servo", "balancer", "experiment")

#: the fitter's lower bound on u2 (hydro_model.identification)
U2_LOWER_BOUND = 1e-4
#: the valve-side nodes, whose command_timeout_s says how long a missed command was held
_VALVE_SIDE = ("plant_sim", "rig_emulator", "can_driver")


@dataclass(frozen=True)
class BagFit:
    """The fits, the data they came from, and how well they explain them."""

    fit: FactorFit | None  # eq. (8); None without a locked-piston excitation bag
    nominal: NominalParams  # as recorded in the first bag
    bags: tuple[Path, ...]
    f_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    mean_coherence_in_band: float
    nrmse_time: float  # 1 - |dy - dy_model| / |dy - mean|: 1 is a perfect fit
    chambers: tuple[ChamberFit, ChamberFit] | None = None  # cap, rod
    flow: FlowGainFit | None = None  # Cc+- (None: no bag with piston motion)
    identified: NominalParams | None = None  # nominal with the identified b+-, Cc+-
    locked: tuple[bool, ...] = ()  # per bag
    notes: tuple[str, ...] = ()  # bags or fits left out, and why
    records: tuple[tuple[ChamberRecord, ChamberRecord], ...] = ()  # per bag: cap, rod
    commands: tuple[dict[str, int], ...] = ()  # per bag: :func:`command_match`


def _nominal_of(bag: Path, params: dict[str, dict[str, Any]]) -> NominalParams:
    nom = recorded_nominal(params)
    if nom is None:
        raise ValueError(f"{bag}: no recorded parameters of {NOMINAL_FROM}; not a hydro bag")
    return nom


def sample_period(s: RunSeries, params: dict[str, dict[str, Any]]) -> float:
    """The time between two samples [s]: one cycle of the valve side (``1 / rate_hz`` as
    recorded), the time base of the physics. Real-time stamps say when a sample was sent,
    not when it was taken: they jitter and come in bursts after a late cycle (their median
    interval is short by 0.1-0.6 % on the emulated rig), and they jump over cycles the
    emulated rig skipped after a stall (its plant paused; their span is then long). Without
    a recorded rate: the mean interval of the stamps."""
    for node in _VALVE_SIDE:
        rate = params.get(node, {}).get("rate_hz")
        if rate:
            return 1.0 / float(rate)
    return sample_period_s(s.t_s)


def command_match(s: RunSeries) -> dict[str, int]:
    """How the bag's spool commands line up with its samples: ``commands``, how many of
    them carry the stamp of a sample in the bag (``on_own_sample``: the fit takes each of
    those at its own sample), ``samples``, and the samples without a command of their own
    (``samples_without_own_command``: the fit holds the previous one for them)."""
    sample_keys = np.round(s.t_s * 1e6).astype(np.int64)
    cmd_keys = np.round(s.cmd_t_s * 1e6).astype(np.int64)
    own = np.isin(cmd_keys, sample_keys)
    return {
        "commands": int(cmd_keys.size),
        "on_own_sample": int(np.count_nonzero(own)),
        "samples": int(sample_keys.size),
        "samples_without_own_command": int(np.count_nonzero(~np.isin(sample_keys, cmd_keys))),
    }


def _chamber_records(
    s: RunSeries, nom: NominalParams, locked: bool, cutoff_hz: float, period_s: float
) -> tuple[ChamberRecord, ChamberRecord]:
    return chamber_records(
        nom, s.piston_m, s.cap_pa, s.rod_pa, s.spool_m, 1.0 / period_s, cutoff_hz, locked=locked
    )


def excitation_record(
    bag: Path,
    nominal: NominalParams | None = None,
    series: RunSeries | None = None,
    params: dict[str, dict[str, Any]] | None = None,
) -> tuple[np.ndarray, np.ndarray, float, NominalParams]:
    """``v_k`` [N/s], ``y_k = C_f`` [N], the sample rate and the nominal model (``nominal``,
    else the recorded one), over the longest run of samples that each got a spool command.
    ``series`` and ``params`` (the bag's recorded parameters), if the caller has them."""
    params = params if params is not None else node_parameters(bag)
    nom = nominal or _nominal_of(bag, params)
    guard = float(params.get("experiment", {}).get("gf_guard_pa", 1e5))
    s = series if series is not None else load_series(bag)
    cmd = dict(zip(np.round(s.cmd_t_s * 1e6).astype(np.int64), s.cmd_m, strict=True))
    keys = np.round(s.t_s * 1e6).astype(np.int64)
    if not any(abs(cmd.get(k, 0.0)) > 0.0 for k in keys):
        raise ValueError(f"{bag}: no spool commands to fit (an excitation experiment's bag?)")
    # a sample without a command of its own (real time: the node missed it) had the last
    # command on the valve, for up to command_timeout_s; past that the valve went safe
    valve = next((params[n] for n in _VALVE_SIDE if n in params), {})
    period_s = sample_period(s, params)
    hold = max(1, round(float(valve.get("command_timeout_s", 0.005)) / period_s))
    u_all = np.full(keys.size, np.nan)
    last, age = np.nan, hold + 1
    for i, k in enumerate(keys):
        if k in cmd:
            last, age = cmd[k], 0
        else:
            age += 1
        if age <= hold:
            u_all[i] = last
    has = np.isfinite(u_all)
    # the longest run of samples with a command on the valve
    edges = np.flatnonzero(np.diff(np.concatenate([[0], has.astype(int), [0]])))
    starts, ends = edges[::2], edges[1::2]
    i = int(np.argmax(ends - starts))
    sl = slice(int(starts[i]), int(ends[i]))
    u = u_all[sl]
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
    return g * u, y, 1.0 / period_s, nom


def fit_bags(
    bags: Sequence[Path],
    band_hz: tuple[float, float] = (1.0, 20.0),
    min_coherence: float = 0.95,
    nperseg: int = 4096,
    cutoff_hz: float = 5.0,
) -> BagFit:
    """b+-, Cc+- from every bag, then eq. (8) from the locked-piston bags' summed spectra
    (against the identified chambers if both were identified, else the first bag's
    recorded nominal model)."""
    if not bags:
        raise ValueError("no bags given")
    paths = [Path(b) for b in bags]
    recorded = [node_parameters(b) for b in paths]
    nom = _nominal_of(paths[0], recorded[0])
    series = [load_series(b) for b in paths]
    locked = tuple(bool(np.ptp(s.piston_m) < LOCKED_TOLERANCE_M) for s in series)
    recs = [
        _chamber_records(s, nom, lk, cutoff_hz, sample_period(s, prm))
        for s, lk, prm in zip(series, locked, recorded, strict=True)
    ]
    cap = fit_chamber([r[0] for r in recs])
    rod = fit_chamber([r[1] for r in recs])
    flow = flow_gains(nom.flow_gain_reading, cap, rod)
    identified = None
    if flow is not None and cap.bulk_modulus_pa and rod.bulk_modulus_pa:
        identified = dataclasses.replace(
            nom,
            cap_bulk_modulus_pa=cap.bulk_modulus_pa,
            rod_bulk_modulus_pa=rod.bulk_modulus_pa,
            cap_flow_gain=flow.cap_flow_gain,
            rod_flow_gain=flow.rod_flow_gain,
        )
    notes: list[str] = []
    for bag, srs, prm in zip(paths, series, recorded, strict=True):
        cycles = round((srs.t_s[-1] - srs.t_s[0]) / sample_period(srs, prm)) + 1
        if abs(cycles - srs.t_s.size) > max(10, srs.t_s.size // 1000):
            notes.append(
                f"{bag}: the stamps span {cycles} cycles for {srs.t_s.size} samples (the valve "
                "side skipped cycles after a stall, or samples were lost); the fit takes the "
                "samples as consecutive cycles"
            )
    if flow is None:
        notes.append(
            "b+- and Cc+- not separated: every bag has a locked piston, which fixes only the "
            "products b Cc; add a bag with piston motion (hydro experiment balance)"
        )
    if not any(locked):
        notes.append(
            "no locked-piston bag: the products b Cc and eq. (8) come from a locked-piston "
            "excitation (hydro experiment chirp)"
        )
    pvy = pvv = pyy = None
    rate = 0.0
    records = []
    for bag, s, lk, params in zip(paths, series, locked, recorded, strict=True):
        if not lk:
            continue  # closed-loop or moving: not an eq. (8) excitation
        try:
            v, y, rate, _ = excitation_record(bag, identified, s, params)
        except ValueError as exc:
            notes.append(f"eq. (8): {exc}")  # it still served the chambers
            continue
        dy = np.diff(y)
        vv = v[: dy.size]
        n = min(nperseg, dy.size)
        f, a = sg.csd(vv, dy, fs=rate, nperseg=n)
        _, b = sg.welch(vv, fs=rate, nperseg=n)
        _, c = sg.welch(dy, fs=rate, nperseg=n)
        pvy, pvv, pyy = (a, b, c) if pvy is None else (pvy + a, pvv + b, pyy + c)
        records.append((v, y))
    common = {
        "nominal": nom,
        "bags": tuple(paths),
        "chambers": (cap, rod),
        "flow": flow,
        "identified": identified,
        "locked": locked,
        "notes": tuple(notes),
        "records": tuple(recs),
        "commands": tuple(command_match(s) for s in series),
    }
    if pvy is None or pvv is None or pyy is None:
        empty = np.zeros(0)
        return BagFit(
            None,
            f_hz=empty,
            response=empty,
            coherence=empty,
            mean_coherence_in_band=float("nan"),
            nrmse_time=float("nan"),
            **common,
        )
    h = pvy / pvv
    coh = np.abs(pvy) ** 2 / (pvv * pyy)
    base = identified or nom
    fit = fit_uncertainty_factor(
        f, h, coh, rate, band_hz, min_coherence, (base.u1_s, base.u2, base.u3)
    )
    band = (f >= band_hz[0]) & (f <= band_hz[1])
    return BagFit(
        fit,
        f_hz=f,
        response=h,
        coherence=coh,
        mean_coherence_in_band=float(np.mean(coh[band])) if band.any() else float("nan"),
        nrmse_time=_nrmse(records, fit),
        **common,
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


def chamber_model(fit: ChamberFit, rec: ChamberRecord) -> tuple[np.ndarray, np.ndarray] | None:
    """``(measured, model)`` of one record: ``V dp/dt`` of a locked record from the
    products, the displacement flow of a moving one from the gains and ``b``."""
    if not rec.moving and fit.products is not None:
        return rec.vdp, rec.regressors @ np.array(fit.products)
    if rec.moving and fit.edge_gains is not None and fit.bulk_modulus_pa:
        assert fit.leak_m3_s_pa is not None
        gains = np.array([*fit.edge_gains, fit.leak_m3_s_pa])
        return rec.flow, rec.regressors @ gains - rec.vdp / fit.bulk_modulus_pa
    return None


def _fmt_ci(ci: tuple[float, float] | None) -> str:
    return f"[{ci[0]:.4g}, {ci[1]:.4g}]" if ci else "[n/a]"


def overlay_entries(result: BagFit) -> list[tuple[str, float, str]]:
    """``(key, value, comment)`` of every identified parameter."""
    out: list[tuple[str, float, str]] = []
    if result.identified is not None and result.chambers is not None and result.flow:
        cap, rod = result.chambers
        fl = result.flow
        for key, value, ci in (
            ("cap_bulk_modulus_pa", cap.bulk_modulus_pa, cap.bulk_modulus_ci95),
            ("rod_bulk_modulus_pa", rod.bulk_modulus_pa, rod.bulk_modulus_ci95),
            ("cap_flow_gain", fl.cap_flow_gain, fl.cap_flow_gain_ci95),
            ("rod_flow_gain", fl.rod_flow_gain, fl.rod_flow_gain_ci95),
        ):
            assert value is not None
            out.append((key, value, f"95 % CI {_fmt_ci(ci)}, eqs. (1)-(3)"))
    fit = result.fit
    if fit is not None:
        ci = fit.ci95 or ((np.nan, np.nan),) * 3
        against = "the identified b, Cc" if result.identified else "the recorded nominal"
        for key, value, interval in (
            ("u1_s", fit.u1, ci[0]),
            ("u2", fit.u2, ci[1]),
            ("u3", fit.u3, ci[2]),
        ):
            if key == "u2" and value <= U2_LOWER_BOUND * 1.001:
                continue  # on its bound: the zero 1/(u1 u2) lies above the Nyquist frequency
            out.append((key, value, f"95 % CI {_fmt_ci(interval)}, eq. (8) against {against}"))
    return out


def overlay_text(result: BagFit, when: dt.datetime | None = None) -> str:
    """A ROS 2 params overlay holding only the identified keys, for each node that designs
    from the nominal model (:data:`OVERLAY_NODES`), each with the bags, the date and its
    95 % interval. The plant's and the emulator's own values are left alone."""
    when = when or dt.datetime.now().astimezone()
    names = ", ".join(str(b) for b in result.bags)
    entries = overlay_entries(result)
    if not entries:
        raise ValueError("nothing identified: " + "; ".join(result.notes))
    lines = [
        "# hydro identify: fitted from " + names,
        f"# on {when:%Y-%m-%d %H:%M %Z}",
    ]
    fit = result.fit
    if fit is not None:
        lines.append(
            f"# eq. (8): band {fit.band_hz[0]:g}-{fit.band_hz[1]:g} Hz, {fit.points} points, "
            f"mean coherence {result.mean_coherence_in_band:.3f}, fit "
            f"{100 * result.nrmse_time:.1f} % (100 (1 - NRMSE))"
        )
        if fit.u2 <= U2_LOWER_BOUND * 1.001:
            lines.append(
                "# u2: not identified (the fit ends on its bound: the zero 1/(u1 u2) lies "
                "above the Nyquist frequency); the base file's value stays"
            )
    lines += [f"# {n}" for n in result.notes]
    lines.append("# use: --params config/rig.yaml --params THIS_FILE (later files win)")
    for node in OVERLAY_NODES:
        lines += [f"{node}:", "  ros__parameters:"]
        lines += [f"    {key}: {value:.6g}  # {comment}" for key, value, comment in entries]
    text = "\n".join(lines) + "\n"
    yaml.safe_load(text)  # a valid params file, or fail here rather than in the next run
    return text


def _chamber_summary(c: ChamberFit) -> dict[str, Any]:
    return {
        "products_bK_a_bK_b_bG": c.products,
        "products_ci95": c.products_ci95,
        "bulk_modulus_pa": c.bulk_modulus_pa,
        "bulk_modulus_ci95": c.bulk_modulus_ci95,
        "edge_gains": c.edge_gains,
        "edge_gains_ci95": c.edge_gains_ci95,
        "leak_m3_s_pa": c.leak_m3_s_pa,
        "nrmse_locked": c.nrmse_locked,
        "nrmse_moving": c.nrmse_moving,
        "samples_locked": c.samples_locked,
        "samples_moving": c.samples_moving,
    }


def fit_summary(result: BagFit) -> dict[str, Any]:
    """JSON-ready figures of the fits, beside the nominal (Table II) values."""
    nom = result.nominal
    out: dict[str, Any] = {
        "bags": [str(b) for b in result.bags],
        "locked": list(result.locked),
        "commands": list(result.commands),
        "notes": list(result.notes),
        "table2": {
            "u1": nom.u1_s,
            "u2": nom.u2,
            "u3": nom.u3,
            "cap_bulk_modulus_pa": nom.cap_bulk_modulus_pa,
            "rod_bulk_modulus_pa": nom.rod_bulk_modulus_pa,
            "cap_flow_gain": nom.cap_flow_gain,
            "rod_flow_gain": nom.rod_flow_gain,
        },
        "identified": {key: value for key, value, _ in overlay_entries(result)},
    }
    if result.chambers is not None:
        out["chambers"] = {c.side: _chamber_summary(c) for c in result.chambers}
    if result.flow is not None:
        out["flow_gains"] = dataclasses.asdict(result.flow)
    if result.fit is not None:
        out.update(result.fit.as_dict())
        out["mean_coherence_in_band"] = result.mean_coherence_in_band
        out["nrmse_time"] = result.nrmse_time
        out["eq8_against"] = "identified" if result.identified else "recorded nominal"
    return out
