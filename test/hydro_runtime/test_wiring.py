"""A lockstep graph is checked before it runs: two writers of a control topic, or an input
nobody writes, are refused with the nodes named; injectors, observers, operator topics and
inputs left open on purpose are not."""

from __future__ import annotations

import pytest

from hydro_runtime import messages as m
from hydro_runtime import topics as T
from hydro_runtime.lockstep import LockstepGraph
from hydro_runtime.node import Node
from hydro_runtime.wiring import WiringError


class _Writer(Node):
    SPECS = ()

    def __init__(self, name: str, topic=T.VALVE_COMMAND, injects: bool = False) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.NAME = name
        self.INJECTS = (topic.name,) if injects else ()
        self.topic = topic

    def setup(self, ctx):
        self.pub = ctx.publisher(self.topic)

    def tick(self):
        self.pub.publish(m.joint_state(self.ctx.now_ns(), ["valve_spool"], [0.0]))


class _Reader(Node):
    SPECS = ()

    def __init__(self, name: str, *topics, observer: bool = False) -> None:
        super().__init__({"rate_hz": 1000.0})
        self.NAME = name
        self.OBSERVER = observer
        self.topics = topics or (T.VALVE_COMMAND,)
        self.got = 0
        self.shut = False

    def setup(self, ctx):
        for t in self.topics:
            ctx.subscribe(t, self._on)

    def _on(self, msg):
        self.got += 1

    def tick(self):
        pass

    def shutdown(self):
        self.shut = True


def test_two_writers_of_the_valve_command_are_refused_naming_both():
    reader = _Reader("valve")
    with pytest.raises(WiringError, match=r"/valve/command has 2 writers: servo_a, servo_b"):
        LockstepGraph([reader, _Writer("servo_a"), _Writer("servo_b")])
    assert reader.shut  # what was set up is released


def test_an_input_nobody_writes_is_refused_naming_the_reader_and_topic():
    with pytest.raises(WiringError, match=r"balancer reads /rig/joint_states, which no node"):
        LockstepGraph([_Reader("balancer", T.JOINT_STATES), _Writer("servo")])


def test_injectors_observers_operator_topics_and_open_inputs_pass():
    reader = _Reader("valve", T.VALVE_COMMAND, T.ESTOP, T.ARM)  # operator topics: outside
    g = LockstepGraph([reader, _Writer("servo"), _Writer("fault", injects=True),
                       _Reader("recorder", T.FORCE_REF, observer=True)])  # fmt: skip
    g.run(0.003)
    assert reader.got == 6  # both writers delivered, 3 ticks
    # a valve side alone, on purpose (it must hold its safe state without a servo)
    LockstepGraph([_Reader("valve")], open_inputs=[T.VALVE_COMMAND.name]).run(0.001)
    with pytest.raises(WiringError):
        LockstepGraph([_Reader("valve")])


def test_every_problem_is_named_at_once():
    with pytest.raises(WiringError) as err:
        LockstepGraph([_Reader("servo", T.CAP_PRESSURE), _Writer("a", T.FORCE_REF),
                       _Writer("b", T.FORCE_REF)])  # fmt: skip
    text = str(err.value)
    assert "/servo/force_ref has 2 writers: a, b" in text
    assert "servo reads /rig/pressure/cap" in text
