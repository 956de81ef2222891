"""The driver's receive path under load: python-can's Notifier thread at the rig's frame rate
(the emulated devices on a thread of their own, plus a garbled PDO and an extended-id frame
a cycle) while the node thread ticks, commands and reports."""

from __future__ import annotations

import sys
import threading
import time
import uuid

import can
import pytest

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_runtime import messages as m

from ..conftest import PARAMS


class RealTimeContext:
    """The node contract on the system clocks, recording what a node publishes."""

    def __init__(self) -> None:
        self.published: dict[str, list] = {}
        self.lock = threading.Lock()

    def now_ns(self) -> int:
        return time.time_ns()

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()

    def publisher(self, topic):
        ctx = self

        class Pub:
            def publish(self, msg):
                with ctx.lock:
                    ctx.published.setdefault(topic.name, []).append(msg)

        return Pub()

    def subscribe(self, topic, callback, wake=True, on_malformed=None):
        pass

    def service(self, service, handler):
        pass

    def log(self, level, text):
        pass


def _devices(emu, channel: str, stop: threading.Event, sent: dict) -> None:
    """The emulated rig's cycle every millisecond, and two frames the driver must reject."""
    bus = can.Bus(interface="virtual", channel=channel)
    k = 0
    t0 = time.monotonic_ns()
    while not stop.is_set():
        emu.tick()
        # a pressure PDO of the wrong length, and an extended-id frame with the position
        # PDO's id (never to be read as one): the reject counter gains keys meanwhile
        bus.send(can.Message(arbitration_id=0x182, data=bytes(1 + k % 4), is_extended_id=False))
        sent["lengths"].add(1 + k % 4)
        bus.send(can.Message(arbitration_id=0x183, data=bytes(8), is_extended_id=True))
        sent["garbled"] += 2
        sent["cycles"] += 1
        k += 1
        due = t0 + k * 1_000_000
        while time.monotonic_ns() < due:
            time.sleep(0.0002)
    bus.shutdown()


SETPOINT_TIMEOUT_S = 1.0


def _one_run(duration_s: float = 0.25) -> None:
    channel = f"stress-{uuid.uuid4().hex[:8]}"
    bus = {"can_interface": "virtual", "can_channel": channel}
    values = load_setup(
        PARAMS,
        {
            "rig_emulator": {**bus, "lock_piston": True},
            # the test's loops, not 1 kHz real-time ones, send the setpoints and the
            # heartbeats (threads switched every microsecond): the deadlines are the longest
            # the parameters allow; what is tested is the receive thread against the node's
            "can_driver": {
                **bus,
                "rx_thread": True,
                "arm_on_start": True,
                "setpoint_timeout_s": SETPOINT_TIMEOUT_S,
                "heartbeat_timeout_s": 5.0,
            },
        },
    ).values
    emu = NODE_CLASSES["rig_emulator"](values["rig_emulator"])
    emu.attach(RealTimeContext())  # it answers the bring-up on its thread until it ticks
    drv = NODE_CLASSES["can_driver"](values["can_driver"])
    ctx = RealTimeContext()
    drv.attach(ctx)  # bring-up
    stop = threading.Event()
    sent: dict = {"cycles": 0, "garbled": 0, "lengths": set()}
    dev = threading.Thread(target=_devices, args=(emu, channel, stop, sent))
    dev.start()
    # the run lasts duration_s after arming (a loaded machine takes longer to get there)
    end, give_up = time.monotonic() + duration_s, time.monotonic() + 10.0
    last, gap_s = time.monotonic(), 0.0
    try:
        while time.monotonic() < end or (not drv.was_armed and time.monotonic() < give_up):
            if not drv.was_armed:
                end = time.monotonic() + duration_s
            now = time.monotonic()
            gap_s, last = max(gap_s, now - last), now
            drv.tick()
            drv._on_command(m.joint_state(time.time_ns(), ["valve_spool"], [1e-5]))
            drv._report(m.OK, f"report {time.monotonic_ns()}")  # iterates the reject counter
            drv.summary()
            time.sleep(0.001)
    finally:
        stop.set()
        dev.join()
        # every frame the devices sent is handled before the driver stops (3 PDOs a cycle
        # and the heartbeats), the garbled ones too
        until = time.monotonic() + 5.0
        while time.monotonic() < until and sum(drv.rejected.values()) < sent["garbled"]:
            time.sleep(0.005)
        drv.shutdown()
        emu.shutdown()
    assert not drv.master.listening  # stopped cleanly
    samples = ctx.published.get("/rig/pressure/cap", [])
    # a sample of every cycle in which both sensors sent their PDO (a device sends on its
    # event timer: a tick that catches up after a late one sends none, so how many of the
    # cycles had one depends on the machine); enough of them to exercise the receive thread
    pdos = min(dev.tpdo_tx for dev in emu.sensors)
    assert pdos >= 20 and len(samples) >= 0.95 * pdos - 5, (len(samples), pdos, sent)
    stamps = [m.stamp_ns(x) for x in samples]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert sum(drv.rejected.values()) == sent["garbled"]
    assert set(drv.rejected) == {"extended-id frame"} | {
        f"pressure sensors TPDO1: {n} bytes, not 8" for n in sent["lengths"]
    }
    assert drv.stats["bus_errors"] == 0
    if not drv.was_armed and gap_s >= SETPOINT_TIMEOUT_S:
        # the test's loop stalled past the valve's deadline: the valve's fault is right
        pytest.skip(
            f"the test's loop stalled {gap_s:.3f} s, past the valve's setpoint deadline "
            f"({SETPOINT_TIMEOUT_S} s): {drv.guard.latched}"
        )
    assert drv.was_armed, (drv.arm_refused, drv.guard.latched, drv.target, drv._status, gap_s)


def test_notifier_path_under_load_20_times_in_a_row():
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible: races show up
    try:
        for _ in range(20):
            _one_run()
    finally:
        sys.setswitchinterval(old)
