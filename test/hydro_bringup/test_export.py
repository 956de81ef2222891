"""`hydro export`: a chirp bag's tables in CSV, Parquet and MATLAB files, each read back by
an independent reader (csv, pyarrow, scipy.io) and compared with the bag as rosbags'
AnyReader reads it."""

from __future__ import annotations

import csv
import math
import shutil

import numpy as np
import pytest
import scipy.io as sio
from rosbags.highlevel import AnyReader

from hydro_bringup.cli import main


@pytest.fixture(scope="module")
def chirp(tmp_path_factory):
    run = tmp_path_factory.mktemp("export") / "chirp"
    assert main(["experiment", "chirp", "--excitation-s", "3", "--out", str(run)]) == 0
    return run


def _bag(run):
    """{topic: [(stamp or receive time [ns], receive time [ns], message)]} and the start."""
    got: dict[str, list] = {}
    with AnyReader([run / "bag"]) as reader:
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            h = getattr(msg, "header", None)
            stamp = t_ns if h is None else h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
            got.setdefault(conn.topic, []).append((stamp, t_ns, msg))
    t0 = min(r[1] for rs in got.values() for r in rs)
    return got, t0


def test_csv_holds_every_sample_of_every_signal_as_the_bag(chirp, tmp_path):
    out = tmp_path / "csv"
    assert main(["export", str(chirp), "--to", str(out), "--format", "csv"]) == 0
    bag, t0 = _bag(chirp)
    with (out / "rig_pressure_cap.csv").open() as f:
        rows = list(csv.DictReader(f))
    want = bag["/rig/pressure/cap"]
    assert len(rows) == len(want) > 3000
    assert [float(r["cap_pressure_pa"]) for r in rows] == [m.fluid_pressure for *_, m in want]
    assert [float(r["t_s"]) for r in rows] == [(s - t0) / 1e9 for s, _, _ in want]
    with (out / "rig_joint_states.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert set(rows[0]) == {"t_s", "receive_t_s", "piston_m", "joint_rad", "pendulum_rad",
                            "spool_m"}  # fmt: skip
    assert [float(r["spool_m"]) for r in rows] == [m.position[3] for *_, m in bag[
        "/rig/joint_states"]]  # fmt: skip
    with (out / "diagnostics.csv").open() as f:
        diag = list(csv.DictReader(f))
    assert len(diag) == sum(len(m.status) for *_, m in bag["/diagnostics"])
    assert {d["message"] for d in diag} == {s.message for *_, m in bag["/diagnostics"]
                                            for s in m.status}  # fmt: skip


def test_parquet_reads_back_in_pyarrow_with_the_bags_samples(chirp, tmp_path):
    import pyarrow.parquet as pq

    out = tmp_path / "pq"
    assert main(["export", str(chirp), "--to", str(out), "--format", "parquet"]) == 0
    bag, t0 = _bag(chirp)
    table = pq.read_table(out / "valve_command.parquet")
    cols = table.to_pydict()
    want = bag["/valve/command"]
    assert table.num_rows == len(want)
    cmd = [m.position[0] if len(m.position) else math.nan for *_, m in want]
    np.testing.assert_array_equal(np.array(cols["spool_command_m"]), np.array(cmd))
    assert cols["receive_t_s"] == [(r - t0) / 1e9 for _, r, _ in want]
    assert table.schema.metadata[b"custom.experiment"] == b"identification:chirp"
    params = pq.read_table(out / "hydro_parameters.parquet").to_pydict()
    assert "/plant_sim" in params["node"] and "rate_hz" in params["parameter"]


def test_mat_loads_in_scipy_with_a_struct_per_topic_and_iddata_inputs(chirp, tmp_path):
    out = tmp_path / "mat"
    assert main(["export", str(chirp), "--to", str(out), "--format", "mat"]) == 0
    bag, t0 = _bag(chirp)
    doc = sio.loadmat(out / "chirp.mat", squeeze_me=True, struct_as_record=False)
    rod = doc["rig_pressure_rod"]
    want = bag["/rig/pressure/rod"]
    np.testing.assert_array_equal(rod.rod_pressure_pa, [m.fluid_pressure for *_, m in want])
    np.testing.assert_array_equal(rod.t_s, [(s - t0) / 1e9 for s, _, _ in want])
    js = doc["rig_joint_states"]
    np.testing.assert_array_equal(js.piston_m, [m.position[0] for *_, m in bag[
        "/rig/joint_states"]])  # fmt: skip
    # the identification experiment: u, y, Ts as iddata(y, u, Ts) takes them
    assert doc["Ts"] == pytest.approx(1e-3)
    u, y = np.asarray(doc["u"]), np.asarray(doc["y"])
    assert u.shape == y.shape and u.size >= 1000 and np.isfinite(u).all() and np.isfinite(y).all()
    assert doc["InputUnit"] == "N/s" and doc["OutputName"] == "C_f"
    assert np.std(u) > 0  # the chirp, not a constant


def test_resample_holds_each_sample_on_a_uniform_grid(chirp, tmp_path):
    out = tmp_path / "rs"
    assert main(["export", str(chirp), "--to", str(out), "--format", "mat",
                 "--resample", "2kHz"]) == 0  # fmt: skip
    bag, t0 = _bag(chirp)
    rs = sio.loadmat(out / "chirp.mat", squeeze_me=True, struct_as_record=False)["resampled"]
    assert np.allclose(np.diff(rs.t_s), 5e-4)
    assert "level" not in rs._fieldnames and "node" not in rs._fieldnames  # reports stay out
    stamps = np.array([(s - t0) / 1e9 for s, _, _ in bag["/rig/pressure/cap"]])
    values = np.array([m.fluid_pressure for *_, m in bag["/rig/pressure/cap"]])
    for i in (0, 1, 2, 3, 1001, len(rs.t_s) - 1):
        k = np.searchsorted(stamps, rs.t_s[i] + 1e-12, side="right") - 1
        want = values[k] if k >= 0 else math.nan
        assert rs.cap_pressure_pa[i] == want or (math.isnan(want) and math.isnan(
            rs.cap_pressure_pa[i]))  # fmt: skip


def test_a_damaged_bag_exports_what_it_holds_and_says_so(chirp, tmp_path, capsys):
    run = tmp_path / "damaged"
    shutil.copytree(chirp, run)
    last = sorted((run / "bag").glob("*.mcap"))[-1]
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    out = tmp_path / "out"
    assert main(["export", str(run), "--to", str(out)]) == 0
    assert "exported what it held" in capsys.readouterr().err
    with (out / "rig_pressure_cap.csv").open() as f:
        assert len(list(csv.DictReader(f))) > 2000


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--resample", "fast"], "is no rate"),
        (["--resample", "0Hz"], "must be positive"),
    ],
)
def test_bad_arguments_are_refused_with_the_reason(chirp, tmp_path, capsys, args, said):
    assert main(["export", str(chirp), "--to", str(tmp_path / "o"), *args]) == 2
    assert said in capsys.readouterr().err


def test_an_export_never_writes_into_a_folder_of_other_files(chirp, tmp_path, capsys):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep")
    assert main(["export", str(chirp), "--to", str(other)]) == 2
    assert "not empty" in capsys.readouterr().err and not (other / "rig_pressure_cap.csv").exists()
    assert main(["export", str(tmp_path / "nothing"), "--to", str(tmp_path / "o")]) == 2
