"""DDS Security without ROS 2: the policy covers every process of the graphs and gives the
valve and the operator's authority only where the design says; a keystore that does not fit
the graph is refused before any node starts; hydro's own DDS transport never joins a graph
that asks for security (its Cyclone DDS has no security plugins). Against real sros2 and
rclpy: test/ros2/test_ros2.py."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from hydro_bringup.cli import main
from hydro_bringup.graph import CONTROLLERS, EMULATOR, RIG_GRAPH, SIM_GRAPH, VIEWER
from hydro_bringup.security import (
    KeystoreError,
    check_keystore,
    default_policy,
    enclave,
    init_keystore,
    node_security,
    policy_enclaves,
    secure_env,
)
from hydro_model import ParamError
from hydro_runtime.dds.config import SecurityUnavailable, participant
from hydro_runtime.entry import transport_choice


def _rules(name: str) -> dict[tuple[str, str], set[str]]:
    """The policy's names of one enclave per (kind, qualifier), e.g. ("publish", "DENY")."""
    root = ET.parse(default_policy()).getroot()
    node = next(e for e in root.iter("enclave") if e.get("path") == enclave(name))
    out: dict[tuple[str, str], set[str]] = {}
    for group in node.iter():
        for kind in ("publish", "subscribe", "request", "reply"):
            if group.get(kind):
                names = {t.text or "" for t in group}
                out.setdefault((kind, group.get(kind, "")), set()).update(names)
    return out


def test_every_process_of_the_graphs_has_its_enclave():
    names = {n for n, *_ in (*SIM_GRAPH, *RIG_GRAPH, *CONTROLLERS, VIEWER)} - {EMULATOR[0]}
    names |= {"experiment", "calibrate", "operator"}
    assert {enclave(n) for n in names} <= set(policy_enclaves(default_policy()))


@pytest.mark.parametrize("name", ["plant_sim", "can_driver", "balancer", "recorder", "viewer"])
def test_only_the_servo_commands_the_valve_and_only_the_operator_arms(name):
    rules = _rules(name)
    published = rules[("publish", "ALLOW")]
    assert not {"/valve/command", "/rig/arm", "/rig/estop_reset", "/*"} & published
    assert "/rig/estop" in published  # a stop is never refused
    assert ("request", "ALLOW") not in rules  # no change_state, estop_reset, set_parameters
    assert rules[("subscribe", "ALLOW")] == {"/*"}
    # Cyclone refuses to create a topic a DENY rule names, even to read it: none anywhere
    assert not any(q == "DENY" for _, q in rules)


def test_the_servo_commands_and_the_operator_arms():
    servo, operator = _rules("force_servo"), _rules("operator")
    assert "/valve/command" in servo[("publish", "ALLOW")]
    assert not {"/rig/arm", "/rig/estop_reset"} & servo[("publish", "ALLOW")]
    assert "/valve/command" not in operator[("publish", "ALLOW")]
    assert {"/rig/arm", "/rig/estop_reset"} <= operator[("publish", "ALLOW")]
    assert operator[("request", "ALLOW")] == {"/*"}


def _fake_keystore(root, names, domain):
    for n in names:
        d = root / "enclaves" / "hydro" / n
        d.mkdir(parents=True)
        (d / "permissions.p7s").write_text("signed")
        (d / "permissions.xml").write_text(f"<dds><domains><id>{domain}</id></domains></dds>")
    return root


def test_a_keystore_that_does_not_fit_the_graph_is_refused_naming_why(tmp_path):
    ks = _fake_keystore(tmp_path / "ks", ["plant_sim", "force_servo"], 23)
    check_keystore(ks, ["plant_sim", "force_servo"], 23)
    with pytest.raises(KeystoreError, match="no enclave /hydro/balancer for node balancer"):
        check_keystore(ks, ["plant_sim", "balancer"], 23)
    with pytest.raises(KeystoreError, match="signed for ROS_DOMAIN_ID 23, the graph runs on 7"):
        check_keystore(ks, ["plant_sim"], 7)
    with pytest.raises(KeystoreError, match="not a keystore"):
        check_keystore(tmp_path, ["plant_sim"], 23)


def test_the_secure_environment_enforces():
    env = secure_env("ks")
    assert env["ROS_SECURITY_ENABLE"] == "true" and env["ROS_SECURITY_STRATEGY"] == "Enforce"
    assert env["ROS_SECURITY_KEYSTORE"].endswith("/ks")
    assert node_security("ks", "force_servo") == (env, ["--enclave", "/hydro/force_servo"])
    # the emulated rig runs outside: security off, so hydro's DDS transport may start
    assert node_security("ks", "rig_emulator", inside=False) == (
        {"ROS_SECURITY_ENABLE": "false"},
        [],
    )


def test_hydros_dds_transport_never_joins_a_secure_graph(monkeypatch):
    monkeypatch.setenv("ROS_SECURITY_ENABLE", "true")
    with pytest.raises(SecurityUnavailable, match="no DDS Security plugins"):
        participant(0)
    monkeypatch.setenv("HYDRO_TRANSPORT", "dds")
    with pytest.raises(ParamError, match="no DDS Security plugins"):
        transport_choice()


@pytest.mark.parametrize(
    ("extra", "said"),
    [
        (["--transport", "dds"], "--secure runs every node on rclpy"),
        (["--transport", "mixed"], "--secure runs every node on rclpy"),
        (["--container"], "the container runs on hydro's DDS transport"),
        ([], "not a keystore"),
    ],
)
def test_launch_secure_refuses_what_cannot_be_secured(tmp_path, capsys, extra, said):
    args = ["launch", "sim", "--secure", str(tmp_path), "--out", str(tmp_path / "run"), *extra]
    assert main(args) == 2
    told = capsys.readouterr()
    assert said in " ".join((told.out + told.err).split())
    assert not (tmp_path / "run" / "bag").exists()  # nothing started


def test_a_policy_without_enclaves_is_refused(tmp_path):
    bad = tmp_path / "policy.xml"
    bad.write_text('<policy version="0.2.0"><enclaves/></policy>')
    with pytest.raises(KeystoreError, match="no enclaves"):
        policy_enclaves(bad)
    bad.write_text("<policy")
    with pytest.raises(KeystoreError, match="not a readable policy file"):
        policy_enclaves(bad)


def test_a_keystore_is_never_made_into_a_folder_of_other_files(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(KeystoreError, match="a folder of other files, not a keystore"):
        init_keystore(tmp_path, default_policy())
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
