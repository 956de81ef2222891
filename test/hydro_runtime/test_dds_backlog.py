"""A backlog after a stall is dropped undecoded: a subscription with ``max_age_s`` gets
only the samples written within that age when the node takes them (real Cyclone DDS, an
outside participant writing). The servo's inputs subscribe so: after a freeze of its
process it resumes on the newest sample instead of working through the queue."""

from __future__ import annotations

import time

import pytest
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic as DdsTopic

from hydro_runtime import messages as m
from hydro_runtime.cdr import encoder_for
from hydro_runtime.dds.idl import dds_topic_name, idl_type
from hydro_runtime.dds.transport import DdsTransport, dds_qos, write_cdr
from hydro_runtime.node import Node
from hydro_runtime.topics import Qos, Topic

pytestmark = pytest.mark.realtime

DOMAIN = 49
FP = "sensor_msgs/msg/FluidPressure"
AGED = Topic("/test/backlog/aged", FP, Qos(True, 100))
ALL = Topic("/test/backlog/all", FP, Qos(True, 100))


class Taker(Node):
    """Keeps every value it gets on each topic."""

    NAME = "taker"
    SPECS = ()

    def __init__(self) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.got: dict[str, list[float]] = {AGED.name: [], ALL.name: []}

    def setup(self, ctx):
        for topic, age in ((AGED, 2.0), (ALL, None)):
            ctx.subscribe(topic, lambda msg, n=topic.name: self.got[n].append(msg.fluid_pressure),
                          max_age_s=age)  # fmt: skip

    def tick(self):
        pass


def test_samples_older_than_max_age_are_dropped_and_counted_fresh_ones_delivered():
    node = Taker()
    transport = DdsTransport([node], domain_id=DOMAIN, process_name="test_backlog")
    peer = DomainParticipant(DOMAIN)
    writers = {
        t.name: DataWriter(
            peer, DdsTopic(peer, dds_topic_name(t.name), idl_type(FP)), dds_qos(t.qos, FP)
        )
        for t in (AGED, ALL)
    }
    assert transport.wait_for_peers({f"r:{AGED.name}": 1, f"r:{ALL.name}": 1}, 10)
    encode = encoder_for(FP)

    def write(values: range) -> None:
        for v in values:
            for w in writers.values():
                write_cdr(w, encode(m.fluid_pressure(time.time_ns(), "p", float(v))))

    write(range(30))  # the node is stalled: 30 samples queue
    time.sleep(3.0)  # older than 2 s by now (fresh ones come well within it)
    transport._drain()
    assert node.got[AGED.name] == [] and node.got[ALL.name] == [float(v) for v in range(30)]
    assert transport.members[0].stats.too_old == {AGED.name: 30}
    write(range(30, 33))  # fresh: delivered
    until = time.monotonic() + 5.0
    while time.monotonic() < until and len(node.got[AGED.name]) < 3:
        transport._drain()
    assert node.got[AGED.name] == [30.0, 31.0, 32.0]
    assert transport.members[0].stats.summary()["samples_too_old"] == {AGED.name: 30}
