"""ROS 2 services on hydro's DDS transport, in rmw_cyclonedds's wire format.

rmw_cyclonedds carries a service ``/NODE/NAME`` of type ``pkg/srv/Srv`` on two topics:
requests on ``rq/NODE/NAMERequest`` (``pkg::srv::dds_::Srv_Request_``), replies on
``rr/NODE/NAMEReply`` (``..._Response_``). Each sample is the message in plain CDR with a
16-byte header before it: the client's id (uint64) and the request's sequence number
(int64); a reply echoes both, and a client takes only the replies with its id
(:class:`ServiceClient`: ``hydro estop --reset``). The server's
reader and writer carry ``serviceid=ID;`` in their USER_DATA (a client waits until it has
matched both); a client's carry ``clientid=ID;``, and a reply waits (at most 100 ms, as
rmw_cyclonedds's) until the writer has matched that client's reply reader, off the node's
loop: the loop retries it each round.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from cyclonedds._clayer import ddspy_take
from cyclonedds.core import InstanceState, Policy, Qos, SampleState, ViewState
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic as DdsTopic

from ..messages import deserialize, serialize
from ..services import Service
from .idl import idl_service_type

__all__ = ["REPLY_WAIT_NS", "ServiceClient", "ServiceServer", "request_header", "service_topics"]

#: a reply waits this long at most for the client's reply reader to match [ns]
REPLY_WAIT_NS = 100_000_000
_HEADER = 16
_ANY = SampleState.Any | ViewState.Any | InstanceState.Any
_U64 = (1 << 64) - 1


def service_topics(full_name: str) -> tuple[str, str]:
    """The request and reply topics of the service ``full_name`` (``/can_driver/get_state``)."""
    return f"rq{full_name}Request", f"rr{full_name}Reply"


def request_header(data: bytes) -> tuple[bytes, bytes]:
    """A sample's (16-byte header, plain CDR of the message with its encapsulation header)."""
    if len(data) < 4 + _HEADER:
        raise ValueError(f"a service sample of {len(data)} bytes has no request header")
    return data[4 : 4 + _HEADER], data[:4] + data[4 + _HEADER :]


def _qos(userdata: bytes) -> Qos:
    """rmw's services QoS: reliable, volatile, the last 10 (and XCDR1)."""
    return Qos(
        Policy.Reliability.Reliable(100_000_000),
        Policy.History.KeepLast(10),
        Policy.Durability.Volatile,
        Policy.DataRepresentation(use_cdrv0_representation=True),
        Policy.Userdata(userdata),
    )


def _userdata(entity: Any, key: str) -> str | None:
    """``key``'s value in an endpoint's USER_DATA (``k=v;k2=v2;``)."""
    qos = entity.qos
    if Policy.Userdata not in qos:
        return None
    for item in bytes(qos[Policy.Userdata].data).decode(errors="replace").split(";"):
        k, _, v = item.partition("=")
        if k == key:
            return v
    return None


class ServiceServer:
    """One service of a node: takes requests, calls ``handler``, writes the replies."""

    def __init__(
        self,
        dp: DomainParticipant,
        full_name: str,
        service: Service,
        handler: Callable[[Any], Any],
        log: Callable[[str, str], None],
    ) -> None:
        self.service = service
        self.full_name = full_name
        self._handler = handler
        self._log = log
        rq, rr = service_topics(full_name)
        qos = _qos(f"serviceid={os.urandom(8).hex()};".encode())
        self.reader = DataReader(dp, DdsTopic(dp, rq, idl_service_type(service.request_type)), qos)
        self.writer = DataWriter(dp, DdsTopic(dp, rr, idl_service_type(service.response_type)), qos)
        #: replies waiting for their client's reply reader: (deadline [ns], request writer
        #: handle, bytes)
        self._waiting: list[tuple[int, int, bytes]] = []
        self.served = 0
        self.malformed = 0

    def take(self, mask: int) -> int:
        """Serve every waiting request (and retry the replies still waiting); the requests
        taken."""
        samples = ddspy_take(self.reader._ref, mask, 16)
        n = 0
        if not isinstance(samples, int):
            for data, info in samples:
                if not info.valid_data:
                    continue
                n += 1
                self._serve(bytes(data), int(info.publication_handle) & _U64)
        if self._waiting:
            self._send_waiting()
        return n

    def _serve(self, data: bytes, client_writer: int) -> None:
        try:
            header, body = request_header(data)
            request = deserialize(body, self.service.request_type)
        except Exception as exc:  # any decode failure: not a request of this service
            self.malformed += 1
            self._log("warn", f"{self.full_name}: a request that does not decode ({exc})")
            return
        response = self._handler(request)
        enc = serialize(response, self.service.response_type)
        self.served += 1
        self._waiting.append(
            (time.monotonic_ns() + REPLY_WAIT_NS, client_writer, enc[:4] + header + enc[4:])
        )
        self._send_waiting()

    def _client_matched(self, client_writer: int) -> bool | None:
        """Whether the reply writer has matched the reply reader of the client whose request
        writer is ``client_writer`` (None: that client is gone; True also for a client
        without an id, as rmw_cyclonedds assumes)."""
        try:
            handles = {h & _U64: h for h in self.reader.get_matched_publications()}
            if client_writer not in handles:
                return None
            client = self.reader.get_matched_publication_data(handles[client_writer])
            cid = _userdata(client, "clientid")
            if cid is None:
                return True
            for h in self.writer.get_matched_subscriptions():
                if _userdata(self.writer.get_matched_subscription_data(h), "clientid") == cid:
                    return True
        except (IndexError, RuntimeError, AttributeError):  # a peer (un)matched meanwhile
            return False
        return False

    def _send_waiting(self) -> None:
        from .transport import write_cdr

        now = time.monotonic_ns()
        still = []
        for deadline, client, data in self._waiting:
            matched = self._client_matched(client)
            if matched:
                write_cdr(self.writer, data)
            elif matched is None:
                continue  # the client left: nobody to answer
            elif now < deadline:
                still.append((deadline, client, data))
            else:
                self._log("warn", f"{self.full_name}: the client's reply reader never matched")
        self._waiting = still


class ServiceClient:
    """A client of the service ``full_name`` (as rclpy's on rmw_cyclonedds)."""

    def __init__(self, dp: DomainParticipant, full_name: str, service: Service) -> None:
        self.service = service
        self.full_name = full_name
        cid = os.urandom(8)
        qos = _qos(f"clientid={cid.hex()};".encode())
        rq, rr = service_topics(full_name)
        self.writer = DataWriter(dp, DdsTopic(dp, rq, idl_service_type(service.request_type)), qos)
        self.reader = DataReader(dp, DdsTopic(dp, rr, idl_service_type(service.response_type)), qos)
        self._id = cid
        self._seq = 0

    def ready(self) -> bool:
        """The service's request reader and reply writer are both matched."""
        return bool(
            self.writer.get_publication_matched_status().current_count
            and self.reader.get_subscription_matched_status().current_count
        )

    def send(self, request: Any) -> bytes:
        """Send ``request``; returns its header (the sample identity its response echoes)."""
        from .transport import write_cdr

        self._seq += 1
        header = self._id + self._seq.to_bytes(8, "little", signed=True)
        enc = serialize(request, self.service.request_type)
        write_cdr(self.writer, enc[:4] + header + enc[4:])
        return header

    def response(self, header: bytes) -> Any | None:
        """The response to the request ``header`` if it has come (None: not yet)."""
        samples = ddspy_take(self.reader._ref, _ANY, 16)
        if not isinstance(samples, int):
            for data, info in samples:
                if not info.valid_data:
                    continue
                got, body = request_header(bytes(data))
                if got == header:
                    return deserialize(body, self.service.response_type)
        return None

    def call(self, request: Any, timeout_s: float) -> Any | None:
        """Send ``request`` and wait up to ``timeout_s`` for its response (None: none)."""
        header = self.send(request)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            response = self.response(header)
            if response is not None:
                return response
            time.sleep(0.002)
        return None
