"""Services on hydro's DDS transport, client and server both hydro's (the real ros2cli
against them: test/ros2): each client gets the answer to its own call, while the node's
loop runs on."""

from __future__ import annotations

import threading
import time

from cyclonedds.domain import DomainParticipant

from hydro_runtime.dds.services import ServiceClient
from hydro_runtime.dds.transport import DdsTransport
from hydro_runtime.messages import typestore
from hydro_runtime.node import Node
from hydro_runtime.services import ESTOP_SERVICE

DOMAIN = 53


class Answers(Node):
    """Offers the e-stop service; counts its calls and its ticks."""

    NAME = "answers"
    SPECS = ()

    def __init__(self) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.calls = 0
        self.ticks = 0

    def setup(self, ctx):
        trigger = typestore().types[ESTOP_SERVICE.response_type]

        def handle(_):
            self.calls += 1
            return trigger(success=True, message=f"call {self.calls}")

        ctx.service(ESTOP_SERVICE, handle)

    def tick(self):
        self.ticks += 1


def test_each_client_gets_the_answer_to_its_own_call():
    node = Answers()
    transport = DdsTransport(node, domain_id=DOMAIN, process_name="test_dds_services")
    server = transport._services[0]
    dp = DomainParticipant(DOMAIN)
    clients = [ServiceClient(dp, "/answers/estop", ESTOP_SERVICE) for _ in range(2)]
    got: list[object] = []

    def calls() -> None:
        end = time.monotonic() + 20
        while not all(c.ready() for c in clients) and time.monotonic() < end:
            time.sleep(0.01)
        request = typestore().types[ESTOP_SERVICE.request_type]()
        for client in (*clients, clients[0]):
            got.append(client.call(request, 10.0))
        transport.stop()

    t = threading.Thread(target=calls)
    t.start()
    transport.spin(30.0)
    t.join()
    # each reply went to both clients' readers; each took only its own
    assert [(r.success, r.message) for r in got] == [
        (True, "call 1"), (True, "call 2"), (True, "call 3")
    ]  # fmt: skip
    assert server.served == 3 and node.calls == 3
    assert node.ticks > 0  # the loop ran throughout
