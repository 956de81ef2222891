"""``hydro replay`` never onto a live rig: the rig's topics stay back unless named, and a
replay is refused while a valve-side node is on the domain (real Cyclone DDS, loopback)."""

from __future__ import annotations

import pytest
import yaml

from hydro_bringup.experiments.runs import run_step
from hydro_runtime import topics as T
from hydro_runtime.dds.replay import LiveRigError, replay


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return run_step(tmp_path_factory.mktemp("rec") / "run", duration_s=0.2).bag


def _counts(bag):
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    return {
        e["topic_metadata"]["name"]: int(e["message_count"])
        for e in meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    }


def test_a_replay_keeps_the_rigs_topics_back_unless_they_are_named(bag):
    counts = _counts(bag)
    res = replay(bag, rate=50.0, domain_id=91, live_check_s=0.2)
    held = {T.CAP_PRESSURE.name, T.VALVE_COMMAND.name, T.FORCE_REF.name, T.DIAGNOSTICS.name}
    assert held <= set(res.held) and T.PARAMETERS.name not in res.held
    assert set(res.held) == {n for n in counts if T.replay_held(n)}
    assert res.sent == sum(n for name, n in counts.items() if name not in res.held) > 0
    named = replay(bag, rate=50.0, topics=[T.CAP_PRESSURE.name], domain_id=91, live_check_s=0.2)
    assert named.held == () and named.sent == counts[T.CAP_PRESSURE.name]


def test_a_replay_is_refused_while_a_valve_side_node_is_on_the_domain(bag):
    from cyclonedds.domain import DomainParticipant

    from hydro_runtime.dds.config import apply_default_config
    from hydro_runtime.dds.transport import dds_reader

    apply_default_config()
    t = T.VALVE_COMMAND
    valve_side = dds_reader(DomainParticipant(92), t)
    with pytest.raises(LiveRigError, match="a valve-side node is on domain 92"):
        replay(bag, rate=50.0, topics=[t.name], domain_id=92, live_check_s=10.0)
    assert valve_side.take(N=100) == []  # nothing reached it
