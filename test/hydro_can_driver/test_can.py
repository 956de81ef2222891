"""The CANopen path end to end in lockstep: the CAN driver (the master) against the emulated
rig's devices on python-can's virtual bus, watched by a listener on that bus."""

from __future__ import annotations

import os
import signal
import uuid

import can
import pytest

from hydro_bringup.experiments.runs import run_pendulum
from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_can_driver.cia import (
    EMCY_HEARTBEAT,
    EMCY_RPDO_TIMEOUT,
    SPOOL_FULL_SCALE,
    ValveState,
    state_of,
)
from hydro_can_driver.master import BringUpError
from hydro_can_driver.pdo import PdoCodec, mapping_words
from hydro_model import ParamError
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node

from ..conftest import PARAMS

MS = 1_000_000


def _channel():
    return f"test-{uuid.uuid4().hex[:8]}"


class Probe(Node):
    """Commands the valve every tick (``command`` [m], None: never), keeps diagnostics and
    the samples it saw, and reads the bus through its own listener."""

    NAME = "probe"
    SPECS = ()

    def __init__(self, sniffer, command=2e-5):
        super().__init__({"rate_hz": 1000.0})
        self.sniffer = sniffer
        self.command = command
        self.frames = []  # (sim time ns, frame)
        self.diag = []
        self.samples = []
        self.stamp_offset_ns = 0  # a command's stamp off its sample's (future stamps)

    def setup(self, ctx):
        self._pub = ctx.publisher(T.VALVE_COMMAND)
        self._estop = ctx.publisher(T.ESTOP)
        self._reset = ctx.publisher(T.ESTOP_RESET)
        self._arm = ctx.publisher(T.ARM)
        ctx.subscribe(
            T.DIAGNOSTICS,
            lambda msg: self.diag.extend((self.ctx.now_ns(), s.message) for s in msg.status),
        )
        ctx.subscribe(T.CAP_PRESSURE, lambda msg: self.samples.append(msg.fluid_pressure))

    def shutdown(self):
        self.sniffer.shutdown()

    def drain(self):
        while (f := self.sniffer.recv(timeout=0.0)) is not None:
            self.frames.append((self.ctx.now_ns(), f))

    def tick(self):
        self.drain()
        if self.command is not None:
            t = self.ctx.now_ns() + self.stamp_offset_ns
            self._pub.publish(m.joint_state(t, ["valve_spool"], [self.command]))

    def texts(self, since_ns=0):
        return [text for t, text in self.diag if t >= since_ns]


def _rig(lock=True, command=2e-5, extra_nodes=(), emulator=None, **driver):
    """Emulated rig, driver and probe on a fresh virtual bus; the listener joins first, so
    it sees the bring-up too."""
    ch = _channel()
    bus = {"can_interface": "virtual", "can_channel": ch}
    s = load_setup(
        PARAMS,
        {
            "rig_emulator": {**bus, "lock_piston": lock, **(emulator or {})},
            "can_driver": {**bus, "rx_thread": False, "arm_on_start": True, **driver},
        },
    )
    sniffer = can.Bus(interface="virtual", channel=ch)
    emu = NODE_CLASSES["rig_emulator"](s.values["rig_emulator"])
    drv = NODE_CLASSES["can_driver"](s.values["can_driver"])
    probe = Probe(sniffer, command)
    graph = LockstepGraph([emu, drv, probe, *extra_nodes])
    return emu, drv, probe, graph


def _setpoints(probe, since_ns=0, valve=1):
    """(time, control word, setpoint counts) of every setpoint PDO the listener saw."""
    return [
        (
            t,
            int.from_bytes(f.data[0:2], "little"),
            int.from_bytes(f.data[2:4], "little", signed=True),
        )
        for t, f in probe.frames
        if f.arbitration_id == 0x200 + valve and t >= since_ns
    ]


def _valve_states(probe, since_ns=0, valve=1):
    """(time, DSM state) of every valve TPDO the listener saw."""
    return [
        (t, state_of(int.from_bytes(f.data[0:2], "little")))
        for t, f in probe.frames
        if f.arbitration_id == 0x180 + valve and t >= since_ns
    ]


def test_pdo_codecs_come_from_the_eds_mappings():
    import canopen

    from hydro_can_driver.devices import default_eds

    od = canopen.import_od(str(default_eds("valve")), 1)
    tpdo = PdoCodec.from_words(od, mapping_words(od, 0x1A00))
    assert [(o.index, o.fmt) for o in tpdo.objects] == [(0x6041, "H"), (0x6301, "h")]
    assert tpdo.decode(tpdo.encode(0x000F, -8192)) == (0x000F, -8192)
    with pytest.raises(ValueError, match="no such object"):
        PdoCodec.from_words(od, [0x70000010])
    with pytest.raises(ValueError, match="16 bit"):
        PdoCodec.from_words(od, [0x63000008])  # the setpoint is 16 bit, not 8
    with pytest.raises(ValueError, match="not PDO-mappable"):
        PdoCodec.from_words(od, [0x10170010])


def test_a_bus_listener_sees_bootup_sdo_configuration_nmt_start_active_and_1khz_pdos():
    _emu, drv, probe, g = _rig()
    g.run(0.5)
    frames = [f for _, f in probe.frames]
    ids = [f.arbitration_id for f in frames]
    # boot-up (heartbeat state 0) of every device after the driver's reset communication
    resets = [bytes(f.data) for f in frames if f.arbitration_id == 0x000 and f.data[0] == 0x82]
    assert sorted(resets) == [bytes([0x82, n]) for n in (1, 2, 3)]
    boots = {f.arbitration_id for f in frames if 0x700 < f.arbitration_id < 0x780 and
             f.data[0] == 0x00}  # fmt: skip
    assert boots == {0x701, 0x702, 0x703}
    # SDO configuration: requests and answers on each device's channels, before NMT start
    start = next(i for i, f in enumerate(frames) if f.arbitration_id == 0 and f.data[0] == 0x01)
    for node in (1, 2, 3):
        assert ids[:start].count(0x600 + node) == ids[:start].count(0x580 + node) >= 10
    assert {bytes(f.data) for f in frames if f.arbitration_id == 0 and f.data[0] == 0x01} == {
        bytes([0x01, n]) for n in (1, 2, 3)
    }
    # the state machine walked to ACTIVE through the control word, seen in the status word
    words = [w for _, w, _ in _setpoints(probe)]
    assert words[: words.index(0x7)] == sorted(words[: words.index(0x7)])  # D, D H, D H M
    states = [s for _, s in _valve_states(probe)]
    assert ValveState.ACTIVE in states and drv.armed
    assert states.index(ValveState.HOLD) < states.index(ValveState.ACTIVE)
    # 1 kHz PDOs: each device's TPDO every cycle, the setpoint PDO once a cycle
    for cob in (0x181, 0x182, 0x183, 0x201):
        assert abs(ids.count(cob) - 500) <= 2, hex(cob)
    # and the driver's heartbeat every 10 ms, which the valve watches
    assert abs(ids.count(0x764) - 50) <= 2
    g.shutdown()


def test_the_committed_dbc_is_the_one_the_configuration_generates(tmp_path):
    from hydro_can_driver.dbc import main as dbc_main

    out = PARAMS.parent / "rig.dbc"
    generated = tmp_path / "rig.dbc"
    assert dbc_main(["--params", str(PARAMS), "--out", str(generated)]) == 0
    assert generated.read_text() == out.read_text(), (
        "run: python -m hydro_can_driver.dbc --out config/rig.dbc"
    )


def test_cantools_decodes_the_wire_as_the_driver_publishes_it():
    """Real PDOs off the bus, decoded by cantools with config/rig.dbc, against the samples
    and commands the driver handled: the database and the driver agree on layout and
    scale."""
    import cantools

    db = cantools.database.load_file(str(PARAMS.parent / "rig.dbc"))
    _emu, drv, probe, g = _rig(command=3e-5)
    g.run(0.3)
    g.shutdown()
    frames = [f for _, f in probe.frames]

    def decoded(name):
        frame_id = db.get_message_by_name(name).frame_id
        return [db.decode_message(frame_id, f.data) for f in frames if f.arbitration_id == frame_id]

    caps = [p["CapPressure"] for p in decoded("PressureSensorsTpdo1")]
    # every published cap pressure is one that went over the wire, in order
    assert probe.samples and probe.samples == caps[-len(probe.samples) :]
    active = [s for s in decoded("ValveRpdo1") if s["ControlWord"] == 0x7]
    assert active, "the valve never went ACTIVE"
    expected_pct = 100.0 * 3e-5 / drv.limit_m
    assert active[-1]["SpoolSetpoint"] == pytest.approx(expected_pct, abs=100.0 / SPOOL_FULL_SCALE)
    spool = decoded("ValveTpdo1")[-1]
    assert spool["SpoolActual"] == pytest.approx(100.0 * drv._spool_m / drv.limit_m, abs=0.01)


def test_pendulum_balanced_through_the_canopen_path(tmp_path):
    r = run_pendulum(tmp_path / "can", via_can=True)
    s = r.summary
    assert s["balanced"] is True and s["settle_time_s"] <= 2.0
    assert s["samples"] == 10_000 and s["rejected_frames"] == {}
    assert s["armed"] is True and s["emulator_valve_state"] == "ACTIVE"
    # in lockstep every cycle's setpoint is the command of the sample before, on time
    assert s["emulator_cycles_without_new_setpoint"] == 0
    assert s["emulator_cycles_with_several_setpoints"] == 0


def test_a_configuration_the_valve_does_not_take_stops_bringup_naming_it():
    # a consumer heartbeat time under the valve's 2 ms minimum: stored as 2 ms, read back
    with pytest.raises(BringUpError) as err:
        _rig(heartbeat_timeout_s=0.001)
    text = str(err.value)
    assert "valve (node 1): object 0x1016:01 'Consumer heartbeat time 1'" in text
    assert "written 0x640001" in text and "read back 0x640002" in text
    # a value the valve refuses (SDO abort), an object its dictionary does not have
    with pytest.raises(BringUpError, match=r"0x1400:05 .*refused the value 0xFDE8"):
        _rig(valve_extra_sdo=["0x1400:5=65000"])  # a deadline over its 60 s maximum
    with pytest.raises(BringUpError, match=r"0x1400:05 .*cannot hold 0x11170"):
        _rig(valve_extra_sdo=["0x1400:5=70000"])  # more than its 16 bit
    with pytest.raises(BringUpError, match=r"0x2999:00 .*not in its object dictionary"):
        _rig(valve_extra_sdo=["0x2999:0=1"])


def test_a_device_that_never_boots_stops_bringup_naming_it():
    ch = _channel()
    driver = {"can_interface": "virtual", "can_channel": ch, "rx_thread": False}
    s = load_setup(PARAMS, {"can_driver": {**driver, "bootup_timeout_s": 0.2}})
    drv = NODE_CLASSES["can_driver"](s.values["can_driver"])
    with pytest.raises(BringUpError, match=r"valve \(node 1\): no boot-up message within 0.2 s"):
        LockstepGraph([drv])


def test_silent_sensor_gives_safe_setpoint_within_5ms_and_names_it():
    emu, _drv, probe, g = _rig()
    g.run(0.2)
    assert _setpoints(probe)[-1][2] == round(2e-5 / 1e-3 * SPOOL_FULL_SCALE)
    t_stop = g.t_ns
    emu.inject("pressure sensors silent")
    g.run(0.02)
    safe = [t for t, _, counts in _setpoints(probe, t_stop) if counts == 0]
    assert safe and safe[0] - t_stop <= 5 * MS
    assert any("pressure sensors" in text for text in probe.texts(t_stop))
    emu.clear("pressure sensors silent")
    g.run(0.02)  # silence is transient: back without a reset
    assert _setpoints(probe)[-1][2] > 0
    g.shutdown()


def test_the_valve_goes_fail_safe_by_itself_when_the_setpoints_stop():
    """The driver's loop stops (here: it is taken out of the graph), its last setpoint PDO
    stays: the valve's own deadline (setpoint_timeout_s, 5 ms) trips it to FAULT_DISABLED,
    its fail-safe spool, with an EMCY; whatever the PC does."""
    ch = _channel()
    bus = {"can_interface": "virtual", "can_channel": ch}
    driver = {**bus, "rx_thread": False, "arm_on_start": True}
    s = load_setup(PARAMS, {"rig_emulator": {**bus, "lock_piston": True}, "can_driver": driver})
    emu = NODE_CLASSES["rig_emulator"](s.values["rig_emulator"])
    drv = NODE_CLASSES["can_driver"](s.values["can_driver"])
    sniffer = can.Bus(interface="virtual", channel=ch)
    probe = Probe(sniffer)
    g = LockstepGraph([emu, drv, probe])
    g.run(0.1)
    assert emu.valve.state == ValveState.ACTIVE
    g.nodes.remove(drv)  # the driver is gone
    t_gone = g.t_ns
    ticks = [n.tick for n in g.nodes]
    for _ in range(20):
        g.t_ns = g.ticks * g.tick_ns
        for tick in ticks:
            tick()
        g.ticks += 1
    faulted = [t for t, st in _valve_states(probe, t_gone) if st == ValveState.FAULT_DISABLED]
    assert faulted and faulted[0] - t_gone <= 7 * MS  # the 5 ms deadline + a cycle or two
    emcy = [f for _, f in probe.frames if f.arbitration_id == 0x81]
    assert int.from_bytes(emcy[-1].data[:2], "little") == EMCY_RPDO_TIMEOUT
    assert emu.valve.spool_setpoint() == emu.valve.get(0x2840)  # the fail-safe position
    assert emu.valve.get(0x1003, 1) == EMCY_RPDO_TIMEOUT  # in its error history
    for node in (emu, drv, probe):
        node.shutdown()


def test_a_lost_driver_heartbeat_trips_the_valve_and_the_driver_reports_it():
    _emu, drv, probe, g = _rig()
    g.run(0.1)
    drv.master.send_heartbeat = lambda: None  # the heartbeat stops, the setpoints go on
    t0 = g.t_ns
    g.run(0.1)
    last_beat = max(t for t, f in probe.frames if f.arbitration_id == 0x764)
    states = _valve_states(probe, t0)
    faulted = [t for t, st in states if st == ValveState.FAULT_DISABLED]
    # the valve's consumer time is 50 ms (heartbeat_timeout_s), checked once a cycle
    assert faulted and 50 * MS < faulted[0] - last_beat <= 52 * MS
    codes = [int.from_bytes(f.data[:2], "little") for t, f in probe.frames
             if f.arbitration_id == 0x81 and t >= t0]  # fmt: skip
    assert EMCY_HEARTBEAT in codes
    assert "valve EMCY 0x8130 (heartbeat lost)" in drv.guard.latched and not drv.armed
    assert [w for _, w, _ in _setpoints(probe, faulted[0] + 2 * MS)] == [0x1] * len(
        _setpoints(probe, faulted[0] + 2 * MS)
    )  # the driver left ACTIVE: DISABLED only
    g.shutdown()


def test_catch_up_ticks_after_a_stall_of_the_emulator_do_not_trip_the_valve(monkeypatch):
    """Ticks run back to back (a stall's backlog): the schedule advances 10 ms, the clock
    does not, no setpoint could have come; then the driver really stops sending."""
    emu, drv, _probe, g = _rig()
    g.run(0.1)
    assert drv.armed and emu.valve.state == ValveState.ACTIVE
    stood = g.t_ns
    monkeypatch.setattr(emu.ctx, "monotonic_ns", lambda: stood)
    for _ in range(10):
        g.t_ns += MS
        emu.tick()
    assert emu.valve.state == ValveState.ACTIVE and not emu.valve.faults
    monkeypatch.setattr(emu.ctx, "monotonic_ns", lambda: g.t_ns)
    for _ in range(10):  # the driver silent for 10 ms on the clock: the valve's deadline
        g.t_ns += MS
        emu.tick()
    assert emu.valve.state == ValveState.FAULT_DISABLED
    g.shutdown()


@pytest.mark.parametrize("allowed", [False, True])
def test_on_a_graph_open_to_the_network_unsecured_the_driver_refuses_to_arm(monkeypatch, allowed):
    """A transport on a network (as DDS and rclpy are) whose configuration names a real
    network card: arming is refused with the reason, unless arm_on_exposed_network."""
    from hydro_runtime import lockstep

    monkeypatch.setattr(lockstep._Ctx, "on_network", True, raising=False)
    xml = "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name='eth0'/>"
    monkeypatch.setenv("CYCLONEDDS_URI", xml + "</Interfaces></General></Domain></CycloneDDS>")
    monkeypatch.delenv("ROS_SECURITY_ENABLE", raising=False)
    _emu, drv, _probe, g = _rig(arm_on_exposed_network=allowed)
    g.run(0.1)  # arm_on_start: it armed, or it waits
    assert drv.exposure.endswith("uses interface eth0")
    assert drv.armed == allowed
    if not allowed:  # the operator's request is refused, with the reason
        assert not drv.request_arm()
        g.run(0.05)
        assert not drv.armed
        assert drv.arm_refused.startswith("DDS is open to the network without DDS Security")
        assert "arm_on_exposed_network" in drv.arm_refused
    g.shutdown()


def test_a_driver_whose_bus_went_away_says_so_at_its_stop():
    """Not "stopped without a bus": it had one, and says what became of it."""
    _emu, drv, _probe, g = _rig()
    g.run(0.1)
    drv._fail(  # as python-can's socketcand client words it: its traceback appended
        "receive failed: connection reset  Traceback (most recent call last):\n  File ..."
    )
    g.shutdown()
    from hydro_can_driver.node import _reason

    only_traceback = "Traceback (most recent call last):\n  File x"  # no words before it
    assert _reason(only_traceback) == "Traceback (most recent call last):"
    said = [text for _, node, _, text in g.logs if node == "can_driver" and "stopped" in text]
    assert said[-1] == (
        "stopped after the bus went away (receive failed: connection reset): the valve's own "
        "watchdogs hold it safe"
    )


@pytest.fixture
def sigusr1():
    """SIGUSR1's handler as it was, after the test."""
    before = signal.getsignal(signal.SIGUSR1)
    yield
    signal.signal(signal.SIGUSR1, before)


def test_sigusr1_injects_the_configured_device_fault_at_the_next_cycle(sigusr1):
    emu, drv, _probe, g = _rig(emulator={"fault_on_sigusr1": "bus-off"})
    g.run(0.1)
    assert drv.armed and not emu.faults
    os.kill(os.getpid(), signal.SIGUSR1)  # its handler runs before the next line
    g.run(0.002)
    assert emu.faults == {"bus-off"}
    assert drv.stats["bus_off"] >= 1 and drv.guard.latched.startswith("bus-off")
    assert not drv.armed
    g.shutdown()


def test_without_a_fault_to_inject_sigusr1_is_left_alone(sigusr1):
    signal.signal(signal.SIGUSR1, signal.SIG_IGN)
    emu, _drv, _probe, g = _rig()
    assert signal.getsignal(signal.SIGUSR1) == signal.SIG_IGN
    with pytest.raises(ValueError, match="unknown device fault 'valve on fire'"):
        emu.inject("valve on fire")
    g.shutdown()


def test_after_a_valve_fault_a_reset_clears_it_and_a_new_arm_restarts():
    emu, drv, probe, g = _rig()
    g.run(0.1)
    emu.inject("valve EMCY")
    g.run(0.01)
    assert emu.valve.state == ValveState.FAULT_DISABLED and not drv.armed
    assert "EMCY 0x5530" in drv.guard.latched
    probe._reset.publish(m.empty_msg())  # refused while the fault's cause is there
    g.run(0.01)
    assert emu.valve.state == ValveState.FAULT_DISABLED
    emu.clear("valve EMCY")
    probe._reset.publish(m.empty_msg())
    g.run(0.01)
    assert not drv.guard.latched and emu.valve.state == ValveState.DISABLED
    assert not drv.armed  # a reset leaves the valve disarmed
    t_arm = g.t_ns
    probe._arm.publish(m.empty_msg())
    g.run(0.02)
    assert drv.armed and emu.valve.state == ValveState.ACTIVE
    assert _setpoints(probe, t_arm)[-1][2] > 0
    g.shutdown()


def test_valve_disabled_until_armed_with_pressures_in_the_window():
    _emu, drv, probe, g = _rig(arm_on_start=False)
    g.run(0.1)
    before = _setpoints(probe)
    assert before and all(w == 0x1 and counts == 0 for _, w, counts in before)
    assert any("waiting for `hydro arm`" in text for text in probe.texts())
    t_arm = g.t_ns
    probe._arm.publish(m.empty_msg())
    g.run(0.05)
    assert drv.armed and _setpoints(probe, t_arm + 10 * MS)[-1][1] == 0x7
    answers = [t for t in probe.texts(t_arm) if t.startswith(("granted", "armed", "refused"))]
    assert answers == ["granted: the valve steps DISABLED -> HOLD -> ACTIVE", T.ARMED]
    drv.shutdown()  # every exit path: a last, disabled setpoint PDO, devices pre-operational
    probe.drain()
    assert _setpoints(probe)[-1][1] == 0x1
    assert probe.frames[-1][1].arbitration_id == 0 and probe.frames[-1][1].data[0] == 0x80
    g.shutdown()


def test_an_arm_request_refused_is_not_kept_pending():
    _emu, drv, probe, g = _rig(arm_on_start=False, arm_pressure_window_pa=[8.0e6, 9.0e6])
    g.run(0.05)
    probe._arm.publish(m.empty_msg())
    g.run(0.05)
    assert not drv.armed and "outside [8e+06, 9e+06] Pa" in drv.arm_refused
    # the answer `hydro arm` waits for
    assert any(t.startswith("refused: pressures") and "outside [8e+06" in t for t in probe.texts())
    drv.params["arm_pressure_window_pa"] = [1e5, 9e6]  # the checks would pass now
    g.run(0.05)
    assert not drv.armed  # one-shot: no new request, no arming
    assert all(w == 0x1 for _, w, _ in _setpoints(probe))
    g.shutdown()


def test_a_lost_nmt_start_is_repeated_and_a_rebooted_device_latches(monkeypatch):
    from hydro_can_driver.emulated import EmulatedValve

    dropped = []
    deliver = EmulatedValve._on_nmt

    def lossy(self, can_id, data, timestamp):  # the valve misses the first NMT start
        if data[0] == 0x01 and not dropped:
            dropped.append(bytes(data))
            return
        deliver(self, can_id, data, timestamp)

    monkeypatch.setattr(EmulatedValve, "_on_nmt", lossy)
    emu, drv, probe, g = _rig()
    g.run(0.2)
    assert dropped == [bytes([0x01, 1])]
    starts = [t for t, f in probe.frames if f.arbitration_id == 0 and bytes(f.data) == b"\x01\x01"]
    assert len(starts) == 2 and drv.stats["nmt_restarts"] == 1  # repeated once, on its heartbeat
    assert emu.valve.operational and drv.armed and not drv.guard.latched
    # a power glitch: the valve boots again and lost its SDO configuration; no NMT start
    # for it, the driver latches naming it
    probe.sniffer.send(can.Message(arbitration_id=0, data=[0x82, 1], is_extended_id=False))
    g.run(0.1)
    assert "valve (node 1)" in drv.guard.latched and "rebooted" in drv.guard.latched
    assert not drv.armed and not emu.valve.operational and drv.stats["nmt_restarts"] == 1
    g.shutdown()


def test_a_latch_outlives_the_driver_and_arm_on_start_never_arms_past_it(tmp_path):
    latch = tmp_path / "state" / "can_driver.latch"
    _emu, drv, probe, g = _rig(latch_file=str(latch))
    g.run(0.1)
    assert drv.armed and not latch.exists()
    probe._estop.publish(m.bool_msg(True))
    g.run(0.01)
    assert "e-stop latched" in latch.read_text()
    g.shutdown()  # it goes down latched (a kill: the file was written when it latched)
    emu, drv, probe, g = _rig(latch_file=str(latch))  # restarted, with arm_on_start
    g.run(0.1)
    assert not drv.armed and drv.guard.latched.startswith("e-stop latched")
    assert "latched before a restart" in drv.guard.latched
    assert all(w == 0x1 for _, w, _ in _setpoints(probe))  # the valve never left DISABLED
    assert any("latched before a restart" in text for text in probe.texts())
    probe._reset.publish(m.empty_msg())  # the deliberate reset releases it, disarmed
    g.run(0.01)
    assert not drv.guard.latched and not latch.exists() and not drv.armed
    probe._arm.publish(m.empty_msg())  # a new arm, with its checks
    g.run(0.05)
    assert drv.armed and emu.valve.state == ValveState.ACTIVE
    g.shutdown()
    # the SIL plant's valve side keeps it the same way
    from hydro_runtime.lockstep import LockstepGraph as Graph

    latch.write_text('{"latched": "bus-off: reset needed"}\n')
    plant = NODE_CLASSES["plant_sim"](
        load_setup(PARAMS, {"plant_sim": {"latch_file": str(latch)}}).values["plant_sim"]
    )
    Graph([plant], open_inputs=[T.VALVE_COMMAND.name]).run(0.002)  # no servo: it holds safe
    assert plant.guard.latched == "bus-off: reset needed (latched before a restart)"


def test_a_reset_is_refused_while_its_cause_is_still_reported():
    emu, drv, probe, g = _rig()
    g.run(0.1)
    emu.inject("position sensors silent")  # its PDOs and its heartbeat stop
    g.run(0.1)
    assert "heartbeat lost: position sensors (node 3)" in drv.guard.latched and not drv.armed
    t_reset = g.t_ns
    probe._reset.publish(m.empty_msg())
    g.run(0.01)
    assert "heartbeat lost" in drv.guard.latched  # refused, saying why
    assert any(t.startswith("reset refused: heartbeat still lost: position sensors")
               for t in probe.texts(t_reset))  # fmt: skip
    emu.clear("position sensors silent")  # back
    g.run(0.05)
    probe._reset.publish(m.empty_msg())
    g.run(0.01)
    assert not drv.guard.latched and not drv.armed  # released, disarmed
    g.shutdown()


def _srv(name: str, **fields):
    from hydro_runtime.messages import typestore

    return typestore().types[name](**fields)


def _transition(label: str):
    return _srv(
        "lifecycle_msgs/srv/ChangeState_Request",
        transition=_srv("lifecycle_msgs/msg/Transition", id=0, label=label),
    )


def test_the_lifecycle_services_arm_and_disarm_with_the_arm_checks():
    """ros2 lifecycle's calls, in lockstep: inactive until activate; activate is an arm
    request (refused with the reason, never pending); deactivate disarms; shutdown for good."""
    _emu, drv, probe, g = _rig(arm_on_start=False, arm_pressure_window_pa=[8.0e6, 9.0e6])
    g.run(0.05)

    def state() -> str:
        return g.call("/can_driver/get_state", None).current_state.label

    def offered() -> list[str]:
        got = g.call("/can_driver/get_available_transitions", None).available_transitions
        return [d.transition.label for d in got]

    assert state() == "inactive" and offered() == ["activate", "shutdown"]
    # a transition of another state is refused, as rclcpp refuses it
    assert g.call("/can_driver/change_state", _transition("deactivate")).success is False
    assert g.call("/can_driver/change_state", _transition("activate")).success is False
    assert any("activate refused: pressures" in t for _, n, lv, t in g.logs if lv == "warn")
    drv.params["arm_pressure_window_pa"] = [1e5, 9e6]  # the checks would pass now
    g.run(0.05)
    assert state() == "inactive" and not drv.armed  # the refusal was not kept pending
    assert g.call("/can_driver/change_state", _transition("activate")).success is True
    assert state() == "activating"
    g.run(0.02)
    assert state() == "active" and drv.armed and offered() == ["deactivate", "shutdown"]
    assert g.call("/can_driver/change_state", _transition("configure")).success is False
    assert g.call("/can_driver/change_state", _transition("deactivate")).success is True
    g.run(0.01)
    assert state() == "inactive" and not drv.armed
    assert _setpoints(probe, g.t_ns - 5 * MS)[-1][1] == 0x1  # disabled on the bus
    assert g.call("/can_driver/change_state", _transition("shutdown")).success is True
    assert state() == "finalized" and offered() == []
    assert "shut down" in drv.arm_blocker()
    states = g.call("/can_driver/get_available_states", None).available_states
    assert [s.id for s in states][:4] == [1, 2, 3, 4]
    g.shutdown()


def test_the_estop_service_latches_and_its_reset_leaves_the_valve_disarmed():
    emu, drv, probe, g = _rig()
    g.run(0.1)
    assert drv.armed
    said = g.call("/can_driver/estop", None)
    assert said.success and "e-stop: the estop service was called" in said.message
    g.run(0.01)
    assert not drv.armed and emu.valve.state in (ValveState.DISABLED, ValveState.HOLD)
    probe._estop.publish(m.bool_msg(True))  # a second source, held
    g.run(0.01)
    refused = g.call("/can_driver/estop_reset", None)
    assert not refused.success and "e-stop" in refused.message
    probe._estop.publish(m.bool_msg(False))
    g.run(0.01)
    released = g.call("/can_driver/estop_reset", None)
    assert released.success and "disarmed (activate to arm)" in released.message
    g.run(0.05)
    assert not drv.guard.latched and not drv.armed  # a reset never re-arms
    assert g.call("/can_driver/get_state", None).current_state.label == "inactive"
    g.shutdown()


def test_envelope_limits_tune_live_and_a_window_that_is_not_one_is_refused():
    """``ros2 param set`` on the envelope (Node.retune, as both transports call it): a
    window that is not [low, high] is refused and changes nothing; a pressure window the
    rig's pressures now lie outside latches at the next cycle; so does an oscillation
    amplitude the sensors' noise crosses (the detector takes its new limits)."""
    _emu, drv, probe, g = _rig()
    g.run(0.1)
    assert drv.armed
    window = drv.params["envelope_pressure_pa"]
    why = drv.retune({"envelope_pressure_pa": [3.0e6, 2.0e6]})
    assert "must be [low, high] with low < high" in why
    assert drv.params["envelope_pressure_pa"] == window
    assert "read-only" in drv.retune({"valve_node_id": 5})

    def swing(seconds):  # the spool back and forth every 10 ms: the force swings ~+-40 N
        for i in range(round(seconds / 0.01)):
            probe.command = 2e-5 if i % 2 else -2e-5
            g.run(0.01)

    swing(2.0)
    assert not drv.guard.latched  # within the shipped 800 N
    assert drv.retune({"oscillation_force_n": 20.0}) == ""
    assert drv.params["oscillation_force_n"] == 20.0
    swing(2.0)
    assert "a sustained oscillation" in drv.guard.latched, drv.guard.latched
    g.shutdown()

    _emu, drv, probe, g = _rig()
    g.run(0.1)
    assert drv.armed
    assert drv.retune({"envelope_pressure_pa": [1.0e5, 2.0e5]}) == ""
    t = g.t_ns
    g.run(0.005)
    assert "envelope: pressures" in drv.guard.latched and not drv.armed
    assert any("envelope: pressures" in text for text in probe.texts(t))
    g.shutdown()


def test_a_pressure_window_that_is_not_one_stops_the_driver_at_its_start():
    s = load_setup(PARAMS, {"can_driver": {"envelope_pressure_pa": [2.0e5, 3.0e6, 7.0e6]}})
    with pytest.raises(ParamError, match="envelope_pressure_pa' must be \\[low, high\\]"):
        NODE_CLASSES["can_driver"](s.values["can_driver"])
