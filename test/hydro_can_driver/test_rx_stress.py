"""The driver's receive path under load: python-can's Notifier thread at the rig's frame rate
(plus garbled frames of ever new kinds) while the node thread ticks, commands and reports."""

from __future__ import annotations

import sys
import threading
import time
import uuid

import can

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_can_driver.codec import FrameCodec
from hydro_runtime import messages as m

from ..conftest import PARAMS


class RealTimeContext:
    """The node contract on the system clocks, recording what the driver publishes."""

    def __init__(self) -> None:
        self.published: dict[str, list] = {}
        self.callbacks: dict[str, list] = {}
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

    def subscribe(self, topic, callback, wake=True):
        self.callbacks.setdefault(topic.name, []).append(callback)

    def log(self, level, text):
        pass


def _device(channel: str, stop: threading.Event, sent: dict[str, int]) -> None:
    """The rig's three frames every millisecond, and a garbled one."""
    codec = FrameCodec()
    bus = can.Bus(interface="virtual", channel=channel)
    ids = {n: codec.frame_id(n) for n in ("ValveActual", "Pressures", "Positions")}
    k = 0
    t0 = time.monotonic_ns()
    while not stop.is_set():
        c = k % 256
        frames = [
            ("ValveActual", {"SpoolActual": 1.0, "Status": 0, "ErrorCode": 0, "Counter": c}),
            (
                "Pressures",
                {"CapPressure": 2e6 + k, "RodPressure": 3e6, "Status": 0, "Counter": c},
            ),
            ("Positions", {"Piston": 0.0, "Joint": 0.1, "Pendulum": -0.2, "Counter": c}),
        ]
        for name, values in frames:
            bus.send(can.Message(arbitration_id=ids[name], data=codec.encode(name, values)))
        # a garbled frame every cycle: wrong lengths of known ids and unknown ids, so the
        # reject counter gains new keys from this thread while the node thread reads it
        name = ("ValveActual", "Pressures", "Positions")[k % 3]
        bus.send(can.Message(arbitration_id=ids[name], data=bytes(1 + k % 4)))  # all too short
        sent["garbled"] += 1
        sent["cycles"] += 1
        k += 1
        due = t0 + k * 1_000_000
        while time.monotonic_ns() < due:
            time.sleep(0.0002)
    bus.shutdown()


def _one_run(duration_s: float = 0.25) -> None:
    channel = f"stress-{uuid.uuid4().hex[:8]}"
    values = load_setup(
        PARAMS,
        {
            "can_driver": {
                "can_interface": "virtual",
                "can_channel": channel,
                "stamp_source": "receive",
                "rx_thread": True,
            }
        },
    ).values["can_driver"]
    drv = NODE_CLASSES["can_driver"](values)
    ctx = RealTimeContext()
    drv.attach(ctx)
    stop = threading.Event()
    sent = {"cycles": 0, "garbled": 0}
    dev = threading.Thread(target=_device, args=(channel, stop, sent))
    dev.start()
    end = time.monotonic() + duration_s
    cmd = m.joint_state(time.time_ns(), ["valve_spool"], [1e-4])
    try:
        while time.monotonic() < end:
            drv.tick()
            cmd = m.joint_state(time.time_ns(), ["valve_spool"], [1e-4])
            drv._on_command(cmd)
            drv._report(m.OK, f"report {time.monotonic_ns()}")  # iterates the reject counter
            drv.summary()
            time.sleep(0.001)
    finally:
        stop.set()
        dev.join()
        # every frame sent is handled before the driver stops (4 a cycle)
        until = time.monotonic() + 5.0
        while drv.stats["frames_rx"] < 4 * sent["cycles"] and time.monotonic() < until:
            time.sleep(0.005)
        drv.shutdown()
    assert drv._notifier is None  # stopped cleanly
    assert drv.stats["frames_rx"] == 4 * sent["cycles"]
    samples = [x for x in ctx.published.get("/rig/pressure/cap", [])]
    assert len(samples) >= 0.95 * sent["cycles"] - 5, (len(samples), sent)
    stamps = [m.stamp_ns(x) for x in samples]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert sum(drv.codec.rejected.values()) == sent["garbled"]
    assert drv.stats["bus_errors"] == 0


def test_notifier_path_under_load_20_times_in_a_row():
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible: races show up
    try:
        for _ in range(20):
            _one_run()
    finally:
        sys.setswitchinterval(old)
