"""CAN driver end to end against frames: emulated rig, faults, DBC validation, bus errors."""

from __future__ import annotations

import uuid

import can
import pytest

from hydro_bringup.experiments.runs import run_pendulum
from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_can_driver.codec import FrameCodec
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS


def _channel():
    return f"test-{uuid.uuid4().hex[:8]}"


def _nodes(channel, lock=True, **driver):
    bus = {"can_interface": "virtual", "can_channel": channel}
    s = load_setup(
        PARAMS,
        {
            "rig_emulator": {**bus, "lock_piston": lock},
            "can_driver": {
                **bus,
                "stamp_source": "receive",
                "rx_thread": False,
                "arm_on_start": True,
                **driver,
            },
        },
    )
    return (
        NODE_CLASSES["rig_emulator"](s.values["rig_emulator"]),
        NODE_CLASSES["can_driver"](s.values["can_driver"]),
    )


class Probe(Node):
    """Commands the valve every tick, sniffs the bus, keeps diagnostics and samples."""

    NAME = "probe"
    SPECS = ()

    def __init__(self, channel, command=3e-4):
        super().__init__({"rate_hz": 1000.0})
        self.sniffer = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        self.command = command
        self.frames = []  # (sim time ns, frame)
        self.diag = []
        self.samples = []

    def setup(self, ctx):
        self._pub = ctx.publisher(T.VALVE_COMMAND)
        ctx.subscribe(
            T.DIAGNOSTICS,
            lambda msg: self.diag.extend((self.ctx.now_ns(), s.message) for s in msg.status),
        )
        ctx.subscribe(T.CAP_PRESSURE, lambda msg: self.samples.append(msg.fluid_pressure))

    def shutdown(self):
        self.sniffer.shutdown()

    def tick(self):
        while (f := self.sniffer.recv(timeout=0.0)) is not None:
            self.frames.append((self.ctx.now_ns(), f))
        if self.command is not None:
            self._pub.publish(m.joint_state(self.ctx.now_ns(), ["valve_spool"], [self.command]))


def test_codec_roundtrip_and_validation():
    c = FrameCodec()
    data = c.encode(
        "Pressures", {"CapPressure": 2.9e6, "RodPressure": 3.7e6, "Status": 0, "Counter": 7}
    )
    dec = c.decode(c.frame_id("Pressures"), data)
    assert dec.values["CapPressure"] == 2.9e6 and dec.values["Counter"] == 7
    assert c.decode(c.frame_id("Pressures"), data[:5]) is None
    assert c.decode(c.frame_id("Pressures"), b"\xff" * 8) is None  # 16.7 MPa > 10 MPa
    assert c.decode(0x7AB, b"\x00") is None
    reasons = " | ".join(c.rejected)
    assert "wrong length 5" in reasons and "CapPressure" in reasons and "unknown id" in reasons
    sp = c.decode(c.frame_id("ValveSetpoint"), c.encode_setpoint(0.5e-3, 1e-3, 3))
    assert sp.values["Setpoint"] == pytest.approx(50.0, abs=0.01)  # CiA 408: 8192 counts


def test_pendulum_balanced_through_the_can_path(tmp_path):
    r = run_pendulum(tmp_path / "can", via_can=True)
    s = r.summary
    assert s["balanced"] is True and s["settle_time_s"] <= 2.0
    assert s["samples"] == 10_000 and s["rejected_frames"] == {}
    assert s["frames_rx"] == 30_000
    # in lockstep every cycle's setpoint is the command of the sample before, on time
    assert s["emulator_cycles_without_new_setpoint"] == 0
    assert s["emulator_cycles_with_several_setpoints"] == 0


def test_silent_sensor_gives_safe_setpoint_within_5ms_and_names_it():
    ch = _channel()
    emu, drv = _nodes(ch)
    probe = Probe(ch)
    g = LockstepGraph([emu, drv, probe])
    g.run(0.2)
    setpoint_id = drv.codec.frame_id("ValveSetpoint")
    live = [f for t, f in probe.frames if f.arbitration_id == setpoint_id]
    assert drv.codec.decode(setpoint_id, live[-1].data).values["Setpoint"] > 20  # 3e-4 m = 30 %
    t_stop = g.t_ns
    emu.silence = {"Pressures"}
    g.run(0.02)
    safe = [
        t
        for t, f in probe.frames
        if t > t_stop
        and f.arbitration_id == setpoint_id
        and drv.codec.decode(setpoint_id, f.data).values["Setpoint"] == 0.0
    ]
    assert safe and safe[0] - t_stop <= 5_000_000
    assert any("pressure sensors" in text and t > t_stop for t, text in probe.diag)
    g.shutdown()


def test_bad_frames_are_counted_and_never_published():
    ch = _channel()
    _, drv = _nodes(ch)
    probe = Probe(ch, command=None)
    g = LockstepGraph([drv, probe])
    inject = can.Bus(interface="virtual", channel=ch)
    c = drv.codec

    def sample(k, pressures=None):
        inject.send(
            can.Message(
                arbitration_id=c.frame_id("Pressures"),
                is_extended_id=False,
                data=pressures
                or c.encode(
                    "Pressures",
                    {"CapPressure": 1e6 + k, "RodPressure": 2e6, "Status": 0, "Counter": k},
                ),
            )
        )
        inject.send(
            can.Message(
                arbitration_id=c.frame_id("Positions"),
                is_extended_id=False,
                data=c.encode(
                    "Positions", {"Piston": 0.0, "Joint": 0.0, "Pendulum": 0.0, "Counter": k}
                ),
            )
        )

    sample(1)
    g.run(0.001)
    good = c.encode(
        "Pressures", {"CapPressure": 1e6, "RodPressure": 2e6, "Status": 0, "Counter": 2}
    )
    sample(2, good[:6])  # wrong length
    g.run(0.001)
    sample(3, b"\xff\xff\xff" + good[3:7] + b"\x03")  # cap pressure out of range
    g.run(0.001)
    assert probe.samples == [1e6 + 1]
    assert sum(drv.codec.rejected.values()) == 2
    inject.shutdown()
    g.shutdown()


def test_bus_error_safe_state_retry_no_crash(monkeypatch):
    ch = _channel()
    emu, drv = _nodes(ch)
    probe = Probe(ch)
    g = LockstepGraph([emu, drv, probe])
    g.run(0.05)
    real_send = drv.bus.send
    calls = {"n": 0}

    def failing(msg, timeout=None):
        calls["n"] += 1
        raise can.CanOperationError("transmit buffer full (injected)")

    monkeypatch.setattr(drv.bus, "send", failing)
    g.run(0.01)
    assert calls["n"] >= 1 and drv.stats["bus_errors"] >= 1
    assert any("bus error" in text for _, text in probe.diag)
    del real_send
    g.run(0.6)  # reconnect_period_s = 0.5: the driver reopens the bus ...
    assert drv.stats["reconnects"] >= 1
    setpoint_id = drv.codec.frame_id("ValveSetpoint")

    def last_setpoint():
        recent = [
            f
            for t, f in probe.frames
            if t > g.t_ns - 20_000_000 and f.arbitration_id == setpoint_id
        ]
        assert recent
        return drv.codec.decode(setpoint_id, recent[-1].data).values

    # ... but the reopened bus stays safe (valve disabled) until a deliberate reset
    sp = last_setpoint()
    assert sp["Enable"] == 0.0 and sp["Setpoint"] == 0.0
    assert "reset needed" in drv.guard.latched
    assert any("reset needed" in text for _, text in probe.diag)
    drv._on_reset(m.empty_msg())
    g.run(0.05)
    sp = last_setpoint()
    assert sp["Enable"] == 1.0 and sp["Setpoint"] > 20
    g.shutdown()


class Arm(Node):
    """Publishes /rig/arm at the given times."""

    NAME = "arm"
    SPECS = ()

    def __init__(self, times):
        super().__init__({"rate_hz": 1000.0})
        self.times = set(times)

    def setup(self, ctx):
        self._pub = ctx.publisher(T.ARM)

    def tick(self):
        if self.ctx.now_ns() in self.times:
            self._pub.publish(m.empty_msg())


def _setpoints(probe, drv, since_ns=0):
    sid = drv.codec.frame_id("ValveSetpoint")
    return [
        drv.codec.decode(sid, f.data).values
        for t, f in probe.frames
        if f.arbitration_id == sid and t >= since_ns
    ]


def test_valve_disabled_until_armed_with_pressures_in_the_window():
    ch = _channel()
    emu, drv = _nodes(ch, arm_on_start=False)
    probe = Probe(ch)
    g = LockstepGraph([emu, drv, probe, Arm([100_000_000])])
    g.run(0.1)
    before = _setpoints(probe, drv)
    assert before and all(sp["Enable"] == 0 and sp["Setpoint"] == 0 for sp in before)
    assert any("waiting for `hydro arm`" in text for _, text in probe.diag)
    g.run(0.05)
    after = _setpoints(probe, drv, 102_000_000)
    assert drv.armed and all(sp["Enable"] == 1 for sp in after)
    assert after[-1]["Setpoint"] > 20  # the probe's 3e-4 m command = 30 %
    drv.shutdown()  # every exit path: a last, disabled setpoint
    g.run(0.001)
    assert _setpoints(probe, drv)[-1]["Enable"] == 0
    assert any("valve disabled at its safe setpoint" in text for _, text in probe.diag)
    g.shutdown()


def test_arming_refused_with_pressures_outside_the_window():
    ch = _channel()
    emu, drv = _nodes(ch, arm_on_start=False, arm_pressure_window_pa=[8.0e6, 9.0e6])
    probe = Probe(ch)
    g = LockstepGraph([emu, drv, probe, Arm([50_000_000])])
    g.run(0.1)
    assert not drv.armed and "outside [8e+06, 9e+06] Pa" in drv.arm_refused
    assert all(sp["Enable"] == 0 for sp in _setpoints(probe, drv))
    assert any("arming: pressures" in text for _, text in probe.diag)
    g.shutdown()
