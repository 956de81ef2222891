"""A sample off the wire that does not decode: counted, logged, the valve side safe, and the
process goes on (real Cyclone DDS, an outside participant writing raw bytes).

Cyclone validates CDR on write and on receive (lengths, string terminators), so what
reaches a reader is well-formed CDR; what it does not check is a string's UTF-8. A writer
that puts Latin-1 or garbage into a name (a C++ node, a misconfigured tool) sends a sample
that is valid CDR and not a valid ROS message: that is the malformed sample here."""

from __future__ import annotations

import threading
import time

import pytest
from cyclonedds._clayer import ddspy_write
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic as DdsTopic

from hydro_bringup.setups import NODE_CLASSES, load_setup
from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.cdr import encoder_for
from hydro_runtime.dds.idl import dds_topic_name, idl_type
from hydro_runtime.dds.transport import DdsTransport, dds_qos

from ..conftest import PARAMS

#: real-time graphs: run one at a time, after the rest (Makefile)
pytestmark = pytest.mark.realtime

DOMAIN = 48


def _writer(peer: DomainParticipant, topic: T.Topic) -> DataWriter:
    return DataWriter(
        peer,
        DdsTopic(peer, dds_topic_name(topic.name), idl_type(topic.msgtype)),
        dds_qos(topic.qos, topic.msgtype),
    )


def _not_utf8(data: bytes, text: bytes) -> bytes:
    i = data.index(text)
    return data[:i] + b"\xff" * len(text) + data[i + len(text) :]


@pytest.mark.parametrize("field", [b"valve_spool", b"servo"])
def test_a_malformed_command_is_counted_and_makes_the_valve_safe(field, capsys):
    setup = load_setup(PARAMS)
    plant = NODE_CLASSES["plant_sim"](setup.values["plant_sim"])
    transport = DdsTransport([plant], domain_id=DOMAIN, process_name="test_malformed")
    peer = DomainParticipant(DOMAIN)
    w = _writer(peer, T.VALVE_COMMAND)
    assert transport.wait_for_peers({"r:/valve/command": 1}, 10)
    encode = encoder_for(T.VALVE_COMMAND.msgtype)
    applied: list[tuple[str, float]] = []
    real = plant.guard.output

    def spy(*args):
        u = real(*args)
        applied.append((phase[0], u))
        return u

    plant.guard.output = spy
    phase = ["good"]

    def outside() -> None:
        time.sleep(0.15)
        for _ in range(20):  # valid commands, fresh stamps: the plant follows them
            data = encode(m.joint_state(time.time_ns(), ["valve_spool"], [2e-4]))
            ddspy_write(w._ref, data + b"\0" * (-len(data) % 4))
            time.sleep(0.002)
        phase[0] = "bad"
        data = encode(m.joint_state(time.time_ns(), ["valve_spool"], [2e-4], "servo"))
        assert ddspy_write(w._ref, _not_utf8(data + b"\0" * (-len(data) % 4), field)) == 0
        time.sleep(0.05)
        phase[0] = "after"

    t = threading.Thread(target=outside)
    t.start()
    transport.spin(0.8)  # the process survives the sample (room for a slow machine after it)
    t.join()
    member = transport.members[0]
    assert member.stats.malformed == {T.VALVE_COMMAND.name: 1}
    assert plant.malformed == 1
    assert "malformed sample on /valve/command" in capsys.readouterr().out
    # before the bad sample the plant had the servo's command; after it, the safe spool
    safe = plant.params["safe_spool_m"]
    assert any(u == pytest.approx(2e-4) for ph, u in applied if ph == "good")
    after = [u for ph, u in applied if ph == "after"]
    assert after and all(u == safe for u in after)
    assert "malformed command sample" in plant.guard.reason
