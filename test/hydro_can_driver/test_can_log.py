"""CAN logs of the driver's bus (--can-log): every frame both ways, in each format python-can
writes, read back by python-can's readers and decoded with cantools and `hydro can decode`;
counted against the driver's own counters."""

from __future__ import annotations

from collections import Counter

import can
import cantools
import pytest

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_can_driver.can_log import CAN_LOG_SUFFIXES, CanLog
from hydro_can_driver.cia import heartbeat_id, rpdo1_id, sdo_rx_id, sdo_tx_id, tpdo1_id
from hydro_runtime.lockstep import LockstepGraph

from ..conftest import PARAMS
from .test_can import _rig

DEVICES = (1, 2, 3)  # the valve, the pressure and the position sensors (config/rig.yaml)


def _run(path, seconds=0.3, **driver):
    _emu, drv, probe, g = _rig(can_log=str(path), **driver)
    g.run(seconds)
    g.shutdown()
    return drv, probe


@pytest.mark.parametrize("suffix", sorted(CAN_LOG_SUFFIXES))
def test_every_frame_both_ways_reads_back_and_matches_the_drivers_counters(tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    drv, probe = _run(path)
    s = drv.summary()
    frames = list(can.LogReader(str(path)))
    assert s["can_log_error"] == "" and s["can_log"] == str(path)
    assert len(frames) == s["can_log_frames_rx"] + s["can_log_frames_tx"]
    rx = Counter(f.arbitration_id for f in frames if f.is_rx)
    tx = Counter(f.arbitration_id for f in frames if not f.is_rx)
    # the driver's own counters: each TPDO received, each setpoint and heartbeat sent
    assert sum(rx[tpdo1_id(n)] for n in DEVICES) == s["pdos_rx"] == 3 * s["samples"]
    master = heartbeat_id(int(drv.params["master_node_id"]))
    assert tx[rpdo1_id(1)] + tx[master] == s["frames_tx"]
    # what the counters do not see: the bring-up's SDOs (each answered) and NMT commands
    for n in DEVICES:
        assert tx[sdo_rx_id(n)] == rx[sdo_tx_id(n)] >= 10
    nmt = [bytes(f.data) for f in frames if f.arbitration_id == 0 and not f.is_rx]
    assert {bytes([0x01, n]) for n in DEVICES} <= set(nmt)  # start, each device
    assert nmt[-1] == bytes([0x80, 0])  # the driver's stop: every device pre-operational
    # on the graph's clock (lockstep: from 0), in the order the driver handled them
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps) and 0.0 <= stamps[0] and stamps[-1] <= 0.3
    # the pressures the driver published are those the log holds, decoded by the database
    db = cantools.database.load_file(str(PARAMS.parent / "rig.dbc"))
    caps = [db.decode_message(f.arbitration_id, f.data)["CapPressure"] for f in frames
            if f.arbitration_id == tpdo1_id(2)]  # fmt: skip
    assert probe.samples and probe.samples == caps[-len(probe.samples) :]


def test_a_log_that_cannot_be_written_is_reported_and_the_rig_runs_on(tmp_path, monkeypatch):
    def fail(self, msg):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(can.BLFWriter, "on_message_received", fail)
    drv, probe = _run(tmp_path / "run.blf")
    s = drv.summary()
    assert "No space left on device" in s["can_log_error"]
    assert s["armed"] and s["samples"] >= 290 and probe.samples  # the control went on


@pytest.mark.parametrize(
    ("name", "why"),
    [("run.txt2", "the suffix chooses the format"), ("nowhere/run.blf", "no folder")],
)
def test_a_can_log_path_the_driver_cannot_use_stops_it_at_setup(tmp_path, name, why):
    """Before it opens the bus: nothing is sent, nothing left open."""
    values = load_setup(PARAMS, {"can_driver": {"can_interface": "virtual",
                                                "can_log": str(tmp_path / name)}})  # fmt: skip
    drv = NODE_CLASSES["can_driver"](values.values["can_driver"])
    with pytest.raises(RuntimeError, match=why):
        LockstepGraph([drv])
    assert drv.bus is None
    with pytest.raises(ValueError, match=r"\.blf .*\.asc .*\.trc .*\.log"):
        CanLog(tmp_path / "x.mp4")


def test_hydro_can_decode_tells_the_services_and_counts_them(tmp_path, capsys):
    from hydro_bringup.cli import main

    path = tmp_path / "run.asc"
    drv, _probe = _run(path)
    assert main(["can", "decode", str(path)]) == 0
    got = capsys.readouterr()
    out = got.out
    lines = [ln for ln in out.splitlines() if " 0x" in ln and ("Rx" in ln or "Tx" in ln)]
    total = drv.summary()["can_log_frames_rx"] + drv.summary()["can_log_frames_tx"]
    assert len(lines) == total
    assert any("reset communication node 1" in ln for ln in lines)
    assert any("heartbeat" in ln and "boot-up" in ln for ln in lines)
    assert any("SDO request" in ln and "write 0x" in ln for ln in lines)
    assert any("SDO response" in ln and "read 0x1000:00 = 0x" in ln for ln in lines)
    assert any("valve ACTIVE" in ln and "SpoolActual=" in ln for ln in lines)
    assert any("CapPressure=" in ln and " Pa " in ln for ln in lines)
    assert "enter preoperational all nodes" in lines[-1]
    assert f"{total} frames" in got.err  # the table, on stderr: the lines pipe on
    # one service only, and a summary without the frames
    assert main(["can", "decode", str(path), "--service", "NMT"]) == 0
    nmt = [ln for ln in capsys.readouterr().out.splitlines() if " 0x000 " in ln]
    assert nmt and all("NMT" in ln for ln in nmt) and len(nmt) < 20
    assert main(["can", "decode", str(path), "--summary"]) == 0
    assert " 0x181 " not in capsys.readouterr().out
    assert main(["can", "decode", str(tmp_path / "missing.blf")]) == 2
