"""The CAN driver's CANopen master, on the ``canopen`` library over a python-can bus.

Bring-up, as a real valve needs it: NMT reset communication for each device, its boot-up
awaited, its device type checked against the profile, every object of its configuration
(:mod:`.devices`) written by SDO and read back (a mismatch or an SDO abort stops bring-up
with the node, the object and both values), then NMT start. Then the cycle's services: the
driver's heartbeat (sent from its tick, so a frozen loop stops it), each device's heartbeat
watched on the node's own monotonic clock, EMCY messages kept with their error codes, and a
device's error history (0x1003) read on a fault, off the control loop.

Frames reach the master through :meth:`CanopenMaster.feed` (its receive thread,
:class:`ReceiveThread`, or the node's tick): an error frame, an extended-id frame and a
remote frame are handed to the caller's ``on_other`` and never to a CANopen service, so an
extended id is never read as a standard one.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import canopen
from canopen.emcy import EmcyError
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from .cia import EMCY_CONTROL_DEVIATION, EMCY_HEARTBEAT, EMCY_RPDO_TIMEOUT, Nmt, heartbeat_id
from .devices import DeviceSetup, SdoWrite
from .pdo import PdoCodec, od_variable

__all__ = ["BringUpError", "CanopenMaster", "DeviceLink", "EmcyEvent", "ReceiveThread"]

#: NMT states a heartbeat reports (CiA 301): the boot-up message, pre-operational
NMT_BOOTUP, NMT_PREOPERATIONAL = 0x00, 0x7F

#: device type (0x1000, low 16 bits) of each role's profile
PROFILES = {"valve": 408, "pressure sensors": 404, "position sensors": 404}


#: what the rig's devices mean by their EMCY codes (CiA 301; the rest: canopen's classes)
EMCY_TEXT = {
    EMCY_HEARTBEAT: "heartbeat lost",
    EMCY_RPDO_TIMEOUT: "setpoint PDO timeout",
    EMCY_CONTROL_DEVIATION: "control deviation",
}


class BringUpError(RuntimeError):
    """Bring-up stopped: the message names the device, its node id, the object and values."""


@dataclass
class EmcyEvent:
    """An emergency message of a device."""

    role: str
    code: int
    register: int
    at_ns: int

    def __str__(self) -> str:
        desc = EMCY_TEXT.get(self.code) or EmcyError(self.code, self.register, b"", 0.0).get_desc()
        return (
            f"{self.role} EMCY 0x{self.code:04X} ({desc or 'device specific'}), error "
            f"register 0x{self.register:02X}"
        )


@dataclass
class DeviceLink:
    """What the master knows of one device on the bus."""

    setup: DeviceSetup
    node: Any  # canopen.RemoteNode
    tpdo: PdoCodec | None = None
    rpdo: PdoCodec | None = None
    heartbeat_ns: int | None = None  # when its last heartbeat came (monotonic)
    nmt_state: int | None = None  # as its heartbeat reported it
    started: bool = False  # NMT start sent at the end of bring-up
    rebooted: bool = False  # a boot-up message after that: its configuration is lost
    start_sent_ns: int | None = None  # the last NMT start (bring-up or a repeat)
    error_history: list[int] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"{self.setup.role} (node {self.setup.node_id})"


def _variable(node: Any, w: SdoWrite) -> ODVariable:
    return od_variable(node.object_dictionary, w.index, w.subindex)


class ReceiveThread(threading.Thread):
    """Frames of a bus to ``feed`` as they arrive, until stopped or an exception (a receive
    error, or one raised while handling a frame), which ends the thread and is kept in
    :attr:`exception` for the node's loop to act on.

    Not python-can's Notifier: its error handler either keeps it reading (it then asks a
    broken bus again at once, a busy loop that at SCHED_FIFO holds a CPU and starves the
    node's own loop) or lets the exception escape the thread.
    """

    def __init__(
        self,
        bus: can.BusABC,
        feed: Callable[[can.Message], None],
        on_error: Callable[[Exception], None],
        timeout_s: float = 0.1,
    ) -> None:
        super().__init__(name=f"receive {bus.channel_info}", daemon=True)
        self.bus, self.feed, self.on_error, self.timeout_s = bus, feed, on_error, timeout_s
        self.exception: Exception | None = None
        self._stopped = threading.Event()

    def run(self) -> None:
        while not self._stopped.is_set():
            try:
                msg = self.bus.recv(self.timeout_s)
                if msg is not None:
                    self.feed(msg)
            except Exception as exc:  # the node's loop decides (safe state, reconnect)
                self.exception = exc
                self.on_error(exc)
                return

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread (waits for it, unless called from it)."""
        self._stopped.set()
        if threading.current_thread() is not self and self.is_alive():
            self.join(timeout_s)


class CanopenMaster:
    """The devices' remote nodes on one bus, and the master's services."""

    def __init__(
        self,
        bus: can.BusABC,
        devices: Sequence[DeviceSetup],
        master_node_id: int,
        clock: Callable[[], int],
        sdo_timeout_s: float = 1.0,
        on_emcy: Callable[[EmcyEvent], None] = lambda _: None,
    ) -> None:
        self.bus = bus
        self.on_emcy = on_emcy
        self.network = canopen.Network(bus)
        self.master_node_id = master_node_id
        self.clock = clock
        self.links: dict[str, DeviceLink] = {}
        self.emcy: list[EmcyEvent] = []
        self._lock = threading.Lock()
        for d in devices:
            od = canopen.import_od(str(d.eds), d.node_id)
            node = canopen.RemoteNode(d.node_id, od)
            node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
            self.network.add_node(node)
            link = DeviceLink(d, node)
            self.links[d.role] = link
            # our own callbacks: the node's clock, not the frame's timestamp
            self.network.subscribe(heartbeat_id(d.node_id), self._heartbeat(link))
            node.emcy.add_callback(self._emcy(d.role))
        self._receiver: ReceiveThread | None = None
        self._heartbeat_data = bytes([0x05])  # operational

    # --- frames --------------------------------------------------------------------------
    def feed(self, frame: can.Message, on_other: Callable[[can.Message], None]) -> None:
        """One received frame: a standard data frame to the CANopen services (and the
        subscribers of its COB-ID), anything else to ``on_other``."""
        if frame.is_error_frame or frame.is_extended_id or frame.is_remote_frame:
            on_other(frame)
            return
        self.network.notify(frame.arbitration_id, frame.data, frame.timestamp)

    def listen(
        self, on_other: Callable[[can.Message], None], on_error: Callable[[Exception], None]
    ) -> None:
        """Receive on a thread of its own from now on (:class:`ReceiveThread`)."""
        self._receiver = ReceiveThread(self.bus, lambda msg: self.feed(msg, on_other), on_error)
        self._receiver.start()

    def stop_listening(self) -> None:
        """End the receive thread (frames are then fed from the tick)."""
        if self._receiver is not None:
            self._receiver.stop()
            self._receiver = None

    @property
    def listening(self) -> bool:
        """A receive thread runs."""
        return self._receiver is not None

    @property
    def receive_error(self) -> BaseException | None:
        """What ended the receive thread, if anything did."""
        return self._receiver.exception if self._receiver is not None else None

    def subscribe(self, cob_id: int, callback: Callable[[int, bytearray, float], None]) -> None:
        """Frames of ``cob_id`` to ``callback(can_id, data, timestamp)``."""
        self.network.subscribe(cob_id, callback)

    def send(self, cob_id: int, data: bytes) -> None:
        """One standard data frame (raises ``can.CanError`` / ``OSError`` on a failed send)."""
        with self._lock:
            self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))

    def send_heartbeat(self) -> None:
        """The driver's heartbeat (the valve's consumer watches it)."""
        self.send(heartbeat_id(self.master_node_id), self._heartbeat_data)

    def nmt(self, command: Nmt, node_id: int = 0) -> None:
        """An NMT command to ``node_id`` (0: every node)."""
        self.send(0x000, bytes([int(command), node_id]))

    def _heartbeat(self, link: DeviceLink) -> Callable[[int, bytearray, float], None]:
        def on_heartbeat(can_id: int, data: bytearray, timestamp: float) -> None:
            del can_id, timestamp
            link.heartbeat_ns = self.clock()
            link.nmt_state = data[0] & 0x7F if data else None
            if link.started and link.nmt_state == NMT_BOOTUP:
                link.rebooted = True

        return on_heartbeat

    def _emcy(self, role: str) -> Callable[[EmcyError], None]:
        def on_emcy(err: EmcyError) -> None:
            event = EmcyEvent(role, err.code, err.register, self.clock())
            self.emcy.append(event)
            self.on_emcy(event)

        return on_emcy

    # --- bring-up ------------------------------------------------------------------------
    def bring_up(self, timeout_s: float, say: Callable[[str], None] = lambda _: None) -> None:
        """Reset, configure, verify and start every device; raises :class:`BringUpError`.
        Needs frames fed meanwhile (a receive thread: :meth:`listen`)."""
        for link in self.links.values():
            self._boot(link, timeout_s)
            say(f"{link.name}: booted, device type checked")
        for link in self.links.values():
            self._configure(link)
            say(f"{link.name}: {len(link.setup.writes)} objects written and read back")
        for link in self.links.values():
            self.nmt(Nmt.START, link.setup.node_id)
            link.started, link.rebooted, link.start_sent_ns = True, False, self.clock()
        say("NMT start: every device operational")

    def restart_preoperational(self, now_ns: int, every_ns: int) -> list[str]:
        """Repeat NMT start, at most once per ``every_ns``, to each started device whose
        heartbeat reports pre-operational (a lost NMT start: its configuration stands); the
        names of those it was sent to. A device that rebooted is not started again: its
        configuration is gone (:attr:`DeviceLink.rebooted`)."""
        sent = []
        for link in self.links.values():
            if not link.started or link.rebooted or link.nmt_state != NMT_PREOPERATIONAL:
                continue
            if link.start_sent_ns is not None and now_ns - link.start_sent_ns < every_ns:
                continue
            self.nmt(Nmt.START, link.setup.node_id)
            link.start_sent_ns = now_ns
            sent.append(link.name)
        return sent

    def _boot(self, link: DeviceLink, timeout_s: float) -> None:
        link.nmt_state, link.started = None, False
        self.nmt(Nmt.RESET_COMMUNICATION, link.setup.node_id)
        end = time.monotonic() + timeout_s
        while link.nmt_state != NMT_BOOTUP:
            if time.monotonic() > end:
                raise BringUpError(
                    f"{link.name}: no boot-up message within {timeout_s:g} s of NMT reset "
                    "communication (is it powered, on this bus, at this node id and bitrate?)"
                )
            time.sleep(0.001)
        want = PROFILES[link.setup.role]
        got = self._upload(link, SdoWrite(0x1000, 0, 0, "device type")) & 0xFFFF
        if got != want:
            raise BringUpError(
                f"{link.name}: device type 0x1000 gives profile CiA {got}, the rig needs "
                f"CiA {want} for the {link.setup.role}"
            )

    def _download(self, link: DeviceLink, w: SdoWrite) -> None:
        try:
            var = _variable(link.node, w)
        except KeyError as exc:
            raise BringUpError(
                f"{link.name}: object {w.where} ({w.why}) is not in its object dictionary "
                f"{link.setup.eds}"
            ) from exc
        try:
            data = var.encode_raw(w.value)
        except ValueError as exc:
            raise BringUpError(
                f"{link.name}: object {w.where} {var.name!r} cannot hold 0x{w.value:X} ({w.why})"
            ) from exc
        try:
            link.node.sdo.download(w.index, w.subindex, data)
        except SdoAbortedError as exc:
            raise BringUpError(
                f"{link.name}: object {w.where} {var.name!r} refused the value "
                f"0x{w.value:X} ({w.why}): SDO abort {exc}"
            ) from exc
        except SdoCommunicationError as exc:
            raise BringUpError(f"{link.name}: no SDO answer writing {w.where}: {exc}") from exc

    def _upload(self, link: DeviceLink, w: SdoWrite) -> int:
        var = _variable(link.node, w)
        try:
            raw = link.node.sdo.upload(w.index, w.subindex)
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise BringUpError(f"{link.name}: reading {w.where} {var.name!r}: {exc}") from exc
        return int(var.decode_raw(raw))

    def _configure(self, link: DeviceLink) -> None:
        final: dict[tuple[int, int], SdoWrite] = {}
        for w in link.setup.writes:
            self._download(link, w)
            final[(w.index, w.subindex)] = w
        for w in final.values():
            got = self._upload(link, w)
            if got != w.value:
                name = _variable(link.node, w).name
                raise BringUpError(
                    f"{link.name}: object {w.where} {name!r} ({w.why}): written "
                    f"0x{w.value:X} ({w.value}), read back 0x{got:X} ({got})"
                )
        od = link.node.object_dictionary
        link.tpdo = PdoCodec.from_words(od, self._mapping(link, 0x1A00))
        if link.setup.rpdo:
            link.rpdo = PdoCodec.from_words(od, self._mapping(link, 0x1600))

    def _mapping(self, link: DeviceLink, index: int) -> list[int]:
        """A PDO mapping as the device holds it (read back)."""
        n = self._upload(link, SdoWrite(index, 0, 0, "mapping count"))
        return [self._upload(link, SdoWrite(index, i, 0, "mapping")) for i in range(1, n + 1)]

    # --- diagnosis -----------------------------------------------------------------------
    def read_error_history(self, role: str, done: Callable[[str, list[int]], None]) -> None:
        """Read ``role``'s pre-defined error field (0x1003) on a thread of its own (SDO
        blocks); ``done(role, codes)`` gets the codes, newest first (empty if unreadable)."""
        link = self.links[role]

        def read() -> None:
            codes: list[int] = []
            try:
                n = link.node.sdo.upload(0x1003, 0)[0]
                for i in range(1, n + 1):
                    codes.append(int.from_bytes(link.node.sdo.upload(0x1003, i), "little"))
            except (SdoAbortedError, SdoCommunicationError, can.CanError, OSError):
                pass
            link.error_history = codes
            done(role, codes)

        threading.Thread(target=read, name=f"0x1003 of {role}", daemon=True).start()

    def silent(self, now_ns: int, timeout_ns: int) -> list[str]:
        """The devices whose heartbeat has not come for ``timeout_ns``."""
        return [
            link.name
            for link in self.links.values()
            if link.heartbeat_ns is None or now_ns - link.heartbeat_ns > timeout_ns
        ]

    def close(self, nodes: Iterable[str] = ()) -> None:
        """Stop receiving (the bus stays the caller's)."""
        del nodes
        self.stop_listening()
