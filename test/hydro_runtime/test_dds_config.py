"""Loopback-only DDS for every process unless the user chose another configuration."""

from __future__ import annotations

from hydro_runtime.dds.config import default_config_path, loopback_env, network_exposure


def test_loopback_env_fills_in_only_what_the_user_did_not_set():
    assert loopback_env({}) == {
        "CYCLONEDDS_URI": default_config_path().as_uri(),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }
    assert default_config_path().name == "cyclonedds.xml"
    mine = {"CYCLONEDDS_URI": "file:///etc/hydro/cyclonedds.xml"}
    assert loopback_env(mine) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert loopback_env({**mine, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == {}
    # SUBNET without a configuration of the user's is what sourcing ROS 2 sets by itself
    # (ros_environment's hook): loopback all the same
    assert loopback_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == loopback_env({})
    assert loopback_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}) == {
        "CYCLONEDDS_URI": default_config_path().as_uri()
    }


def _xml(general: str = "", discovery: str = "") -> str:
    return (
        "<CycloneDDS><Domain><General>" + general + "</General><Discovery>" + discovery
        + "</Discovery></Domain></CycloneDDS>"
    )  # fmt: skip


LO = "<Interfaces><NetworkInterface name='lo'/></Interfaces>"


def test_network_exposure_reads_the_configuration_the_process_uses(tmp_path):
    ours = {"CYCLONEDDS_URI": default_config_path().as_uri()}
    assert network_exposure(ours) == ""
    assert network_exposure({"CYCLONEDDS_URI": _xml(LO)}) == ""
    eth0 = _xml("<Interfaces><NetworkInterface name='eth0'/></Interfaces>")
    assert network_exposure({"CYCLONEDDS_URI": eth0}).endswith("uses interface eth0")
    peer = _xml(LO, "<Peers><Peer address='192.168.0.7'/></Peers>")
    assert network_exposure({"CYCLONEDDS_URI": peer}).endswith("discovers peer 192.168.0.7")
    multicast = _xml(LO + "<AllowMulticast>spdp</AllowMulticast>")
    assert network_exposure({"CYCLONEDDS_URI": multicast}).endswith("allows multicast")
    assert "picks one itself" in network_exposure({"CYCLONEDDS_URI": _xml()})
    assert "picks a network interface" in network_exposure({})
    assert network_exposure({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}) == ""
    f = tmp_path / "dds.xml"
    f.write_text(_xml("<Interfaces><NetworkInterface address='10.0.0.2'/></Interfaces>"))
    assert network_exposure({"CYCLONEDDS_URI": f.as_uri()}).endswith("uses interface 10.0.0.2")
    assert "unreadable" in network_exposure({"CYCLONEDDS_URI": str(tmp_path / "none.xml")})
    secured = {"ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce"}
    assert network_exposure({**secured, "CYCLONEDDS_URI": f.as_uri()}) == ""
    # rcl enables security only for exactly "true": "True" leaves the graph open
    not_secured = {**secured, "ROS_SECURITY_ENABLE": "True", "CYCLONEDDS_URI": f.as_uri()}
    assert network_exposure(not_secured).endswith("uses interface 10.0.0.2")
