"""The CANopen master's receive thread (hydro_can_driver.master.ReceiveThread)."""

from __future__ import annotations

import time

import can

from hydro_can_driver.master import ReceiveThread


class _BrokenBus(can.BusABC):
    """Two frames, then every receive fails, as a bus whose peer went away."""

    def __init__(self) -> None:
        self.channel_info = "broken"
        self.reads = 0
        self.frames = [can.Message(arbitration_id=0x181 + i, is_extended_id=False) for i in (0, 1)]
        super().__init__(channel="broken")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self.reads += 1
        if self.frames:
            return self.frames.pop(0), False
        raise can.CanOperationError("the peer closed the connection")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise NotImplementedError


def test_a_receive_error_ends_the_thread_once_and_is_kept():
    """python-can's Notifier with an error handler that returns True asks the broken bus
    again at once, forever (a busy loop); the receive thread stops at the first error,
    keeps it for the node's loop and reports it once."""
    bus = _BrokenBus()
    fed: list[int] = []
    errors: list[Exception] = []
    rx = ReceiveThread(bus, lambda m: fed.append(m.arbitration_id), errors.append)
    rx.start()
    rx.join(5.0)
    time.sleep(0.05)
    assert not rx.is_alive()
    assert fed == [0x181, 0x182]
    assert len(errors) == 1 and rx.exception is errors[0]
    assert bus.reads == 3  # no read after the failed one
    bus.shutdown()


def test_an_error_while_handling_a_frame_ends_the_thread_too():
    """A frame whose handling raises: kept, as a receive error is (the node goes safe and
    reopens the bus), not swallowed."""
    bus = _BrokenBus()
    errors: list[Exception] = []

    def feed(msg: can.Message) -> None:
        raise ValueError(f"bad frame 0x{msg.arbitration_id:X}")

    rx = ReceiveThread(bus, feed, errors.append)
    rx.start()
    rx.join(5.0)
    assert not rx.is_alive() and isinstance(rx.exception, ValueError) and bus.reads == 1
    bus.shutdown()


def test_stop_ends_a_waiting_thread_and_may_be_called_from_it():
    """stop() from another thread joins it; from the thread itself it only flags."""
    bus = can.Bus(interface="virtual", channel="rx-stop-test")
    rx = ReceiveThread(bus, lambda m: rx.stop(), lambda e: None, timeout_s=0.01)
    rx.start()
    sender = can.Bus(interface="virtual", channel="rx-stop-test")
    sender.send(can.Message(arbitration_id=0x1, is_extended_id=False))
    rx.join(5.0)
    assert not rx.is_alive() and rx.exception is None  # stopped by its own feed
    rx2 = ReceiveThread(bus, lambda m: None, lambda e: None, timeout_s=0.01)
    rx2.start()
    rx2.stop()
    assert not rx2.is_alive()
    sender.shutdown()
    bus.shutdown()
