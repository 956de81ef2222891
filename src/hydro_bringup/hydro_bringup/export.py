"""A bag as tables for tools outside ROS (pandas, MATLAB, spreadsheets): one table per
topic, columns named with their SI unit (``cap_pressure_pa``, ``spool_m``), time [s] from
the bag's start; or one table resampled onto a uniform grid. Written as CSV, Parquet
(pyarrow) or a MATLAB ``.mat`` file (scipy.io) with a struct per topic, and for an
identification experiment ``u``, ``y`` and ``Ts`` ready for ``iddata(y, u, Ts)``.

Times: ``t_s`` is the message's header stamp (the sample it belongs to) for stamped
messages, else its receive time; ``receive_t_s`` the time the recorder got it; both from the
bag's start (``t0_ns``, the first message's receive time on the graph's clock).
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hydro_runtime import topics as T
from hydro_runtime.bag import DamagedFile, read_bag, read_custom_data
from hydro_runtime.messages import parameters_of_event, stamp_ns
from hydro_runtime.valve_command import parse_valve_command

__all__ = [
    "EXPORT_FORMATS",
    "BagTables",
    "Table",
    "bag_tables",
    "export_bag",
    "parse_rate_hz",
    "resample",
    "table_name",
]

EXPORT_FORMATS = ("csv", "parquet", "mat")
#: the joint names of /rig/joint_states (hydro_runtime.topics.JOINT_NAMES) -> column
_JOINT_COLUMNS = {"piston": "piston_m", "joint": "joint_rad", "pendulum": "pendulum_rad",
                  "valve_spool": "spool_m"}  # fmt: skip
#: scalar topics -> their column
_SCALARS = {
    T.CAP_PRESSURE.name: "cap_pressure_pa",
    T.ROD_PRESSURE.name: "rod_pressure_pa",
    T.FORCE_REF.name: "force_ref_n",
}

#: topics of a bag that are reports, not signals: left out of a resampled table
_NOT_SIGNALS = {T.DIAGNOSTICS.name, T.PARAMETERS.name}


@dataclass
class Table:
    """One table: named columns of equal length (float arrays, or lists of str)."""

    name: str
    columns: dict[str, Any] = field(default_factory=dict)

    @property
    def rows(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


@dataclass
class BagTables:
    """The tables of a bag, its start [ns] and what could not be read."""

    tables: dict[str, Table]
    t0_ns: int
    damaged: list[DamagedFile]
    skipped: dict[str, str]  # topic -> its type, for the topics no table is made of
    custom: dict[str, str]


def table_name(topic: str) -> str:
    """A topic as a table (and MATLAB variable) name: ``/rig/pressure/cap`` ->
    ``rig_pressure_cap``."""
    name = re.sub(r"\W", "_", topic.strip("/")) or "root"
    return name if name[0].isalpha() else f"t_{name}"


def parse_rate_hz(text: str) -> float:
    """``1kHz``, ``500 Hz``, ``1000`` -> Hz; ValueError otherwise."""
    m = re.fullmatch(r"\s*([0-9.]+(?:e[+-]?\d+)?)\s*(k|M)?(?:hz)?\s*", text, re.I)
    if m is None:
        raise ValueError(f"{text!r} is no rate (for example 1kHz, 500Hz, 1000)")
    rate = float(m.group(1)) * {None: 1.0, "k": 1e3, "K": 1e3, "M": 1e6}[m.group(2)]
    if not math.isfinite(rate) or rate <= 0:
        raise ValueError(f"{text!r}: the rate must be positive")
    return rate


# --- messages -> rows ---------------------------------------------------------------------
_Row = dict[str, Any]


def _joint_rows(topic: str, msg: Any) -> list[_Row]:
    if topic == T.VALVE_COMMAND.name:  # a command, or the servo's stop (no position)
        cmd = parse_valve_command(msg)
        return [{"spool_command_m": math.nan if cmd.spool_m is None else cmd.spool_m,
                 "stop": 1.0 if cmd.is_stop else 0.0,
                 "stop_reason": cmd.why if cmd.is_stop else ""}]  # fmt: skip
    row: _Row = {}
    for i, name in enumerate(msg.name):
        col = _JOINT_COLUMNS.get(name, f"{name}_position")
        row[col] = float(msg.position[i]) if i < len(msg.position) else math.nan
        if i < len(msg.velocity):
            row[col.rsplit("_", 1)[0] + "_velocity"] = float(msg.velocity[i])
    return [row]


def _rows(topic: str, msgtype: str, msg: Any) -> list[_Row] | None:
    """The rows one message gives (None: a type no table is made of)."""
    kind = msgtype.rsplit("/", 1)[-1]
    last = table_name(topic.rsplit("/", 1)[-1])
    if kind == "FluidPressure":
        return [{_SCALARS.get(topic, f"{last}_pa"): float(msg.fluid_pressure)}]
    if kind == "WrenchStamped":
        return [{_SCALARS.get(topic, f"{last}_force_n"): float(msg.wrench.force.x)}]
    if kind == "JointState":
        return _joint_rows(topic, msg)
    if kind == "Bool":
        return [{last: 1.0 if msg.data else 0.0}]
    if kind == "Empty":
        return [{}]
    if kind == "DiagnosticArray":
        return [{"level": float(s.level), "name": s.name, "message": s.message}
                for s in msg.status]  # fmt: skip
    if kind == "ParameterEvent":
        return [{"node": msg.node, "parameter": k, "value": str(v)}
                for k, v in parameters_of_event(msg).items()]  # fmt: skip
    return None


def bag_tables(bag: Path) -> BagTables:
    """Every topic of ``bag`` as a table (what a damaged file held up to the damage)."""
    damaged: list[DamagedFile] = []
    rows: dict[str, list[_Row]] = {}
    skipped: dict[str, str] = {}
    t0: int | None = None
    for rec in read_bag(bag, damaged=damaged):
        t0 = rec.t_ns if t0 is None else min(t0, rec.t_ns)
        got = _rows(rec.topic, rec.msgtype, rec.msg)
        if got is None:
            skipped[rec.topic] = rec.msgtype
            continue
        t_ns = stamp_ns(rec.msg) if hasattr(rec.msg, "header") else rec.t_ns
        for r in got:
            rows.setdefault(rec.topic, []).append({"t_ns": t_ns, "receive_ns": rec.t_ns, **r})
    t0 = t0 or 0
    tables = {topic: _table(topic, rs, t0) for topic, rs in rows.items()}
    custom = {str(k): str(v) for k, v in read_custom_data(bag).items()}
    return BagTables(tables, t0, damaged, skipped, custom)


def _table(topic: str, rows: list[_Row], t0: int) -> Table:
    names: list[str] = []
    for r in rows:
        names += [k for k in r if k not in names]
    cols: dict[str, Any] = {
        # integer ns until t0 is off: an epoch stamp in float64 is good only to 256 ns
        "t_s": (np.array([r["t_ns"] for r in rows], dtype=np.int64) - t0) / 1e9,
        "receive_t_s": (np.array([r["receive_ns"] for r in rows], dtype=np.int64) - t0) / 1e9,
    }
    for n in names:
        if n in ("t_ns", "receive_ns"):
            continue
        values = [r.get(n) for r in rows]
        if all(isinstance(v, float) or v is None for v in values):
            cols[n] = np.array([math.nan if v is None else v for v in values], dtype=np.float64)
        else:
            cols[n] = ["" if v is None else str(v) for v in values]
    return Table(table_name(topic), cols)


def resample(tables: Iterable[Table], rate_hz: float) -> Table:
    """The numeric columns of ``tables`` on one uniform grid at ``rate_hz`` from the
    earliest to the latest sample: each value held from its sample to the next (zero-order
    hold, no value invented between samples); NaN before a column's first sample.
    Columns a name appears in twice are prefixed with their table's name."""
    tabs = [t for t in tables if t.rows and any(isinstance(c, np.ndarray) and k not in
                                                ("t_s", "receive_t_s")
                                                for k, c in t.columns.items())]  # fmt: skip
    if not tabs:
        raise ValueError("no numeric samples to resample")
    start = min(float(t.columns["t_s"].min()) for t in tabs)
    end = max(float(t.columns["t_s"].max()) for t in tabs)
    n = math.floor((end - start) * rate_hz + 1e-9) + 1
    grid = start + np.arange(n) / rate_hz
    seen: dict[str, int] = {}
    for t in tabs:
        for k in t.columns:
            seen[k] = seen.get(k, 0) + 1
    out: dict[str, Any] = {"t_s": grid}
    for t in tabs:
        order = np.argsort(t.columns["t_s"], kind="stable")
        ts = t.columns["t_s"][order]
        idx = np.searchsorted(ts, grid + 1e-12, side="right") - 1  # the sample at or before
        for k, c in t.columns.items():
            if k in ("t_s", "receive_t_s") or not isinstance(c, np.ndarray):
                continue
            vals = np.where(idx >= 0, c[order][np.clip(idx, 0, None)], np.nan)
            out[k if seen[k] == 1 else f"{t.name}_{k}"] = vals
    return Table("resampled", out)


# --- writers ------------------------------------------------------------------------------
def _write_csv(tables: list[Table], out: Path) -> list[Path]:
    paths = []
    for t in tables:
        path = out / f"{t.name}.csv"
        names = list(t.columns)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(names)
            for i in range(t.rows):
                w.writerow(
                    repr(float(t.columns[k][i])) if isinstance(t.columns[k], np.ndarray)
                    else t.columns[k][i] for k in names
                )  # fmt: skip
        paths.append(path)
    return paths


def _write_parquet(tables: list[Table], out: Path, meta: dict[str, str]) -> list[Path]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    paths = []
    for t in tables:
        table = pa.table(dict(t.columns)).replace_schema_metadata(meta)
        path = out / f"{t.name}.parquet"
        pq.write_table(table, path)
        paths.append(path)
    return paths


def _write_mat(tables: list[Table], out: Path, extra: dict[str, Any], name: str) -> list[Path]:
    from scipy.io import savemat

    doc: dict[str, Any] = dict(extra)
    for t in tables:
        doc[t.name] = {
            k: (c if isinstance(c, np.ndarray) else np.array(c, dtype=object))
            for k, c in t.columns.items()
        }
    path = out / f"{name}.mat"
    savemat(path, doc, long_field_names=True, do_compression=True, oned_as="column")
    return [path]


def _identification(bag: Path, custom: dict[str, str]) -> dict[str, Any]:
    """``u`` = v [N/s], ``y`` = C_f [N] and ``Ts`` [s] of an identification experiment
    (the excitation window :func:`~.experiments.fit_bag.excitation_record` fits)."""
    if not custom.get("experiment", "").startswith("identification"):
        return {}
    from .experiments.fit_bag import excitation_record

    try:
        v, y, rate_hz, _nominal = excitation_record(bag)
    except ValueError:
        return {}
    return {
        "u": v, "y": y, "Ts": 1.0 / rate_hz,
        "InputName": "v", "InputUnit": "N/s", "OutputName": "C_f", "OutputUnit": "N",
        "Notes": "v = g_f u (eq. 6): the nominal integrator's input the spool command "
                 "realises; C_f (eq. 5); the longest run of commanded samples",
    }  # fmt: skip


def export_bag(
    bag: Path,
    out: Path,
    fmt: str,
    resample_hz: float | None = None,
    say: Callable[[str], None] = lambda _: None,
) -> list[Path]:
    """Write ``bag``'s tables (or one resampled table) to ``out`` as ``fmt``; the paths."""
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format {fmt!r}: one of {', '.join(EXPORT_FORMATS)}")
    bt = bag_tables(bag)
    for d in bt.damaged:
        say(f"{d.path}: read {d.messages_read} messages, then {d.reason}; exported what it held")
    for topic, msgtype in sorted(bt.skipped.items()):
        say(f"{topic} ({msgtype}): no table for this type, not exported")
    tables = list(bt.tables.values())
    if resample_hz is not None:  # the signals: not the health reports and the parameters
        signals = [t for k, t in sorted(bt.tables.items()) if k not in _NOT_SIGNALS]
        tables = [resample(signals, resample_hz)]
    out.mkdir(parents=True, exist_ok=True)
    meta = {"bag": str(bag), "t0_ns": str(bt.t0_ns), **{f"custom.{k}": v for k, v in
                                                       bt.custom.items()}}  # fmt: skip
    if fmt == "csv":
        return _write_csv(tables, out)
    if fmt == "parquet":
        return _write_parquet(tables, out, meta)
    extra: dict[str, Any] = {"t0_ns": float(bt.t0_ns), "bag": str(bag)}
    if resample_hz is not None:
        extra["Ts"] = 1.0 / resample_hz
    ident = _identification(bag, bt.custom)
    if ident:
        extra.update(ident)
        say(f"u, y, Ts: the identification experiment's v -> C_f at Ts = {ident['Ts']:g} s "
            "(iddata(y, u, Ts))")  # fmt: skip
    name = bag.parent.name if bag.name == "bag" else bag.name
    return _write_mat(tables, out, extra, table_name(name))
