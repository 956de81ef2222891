"""Loopback-only DDS for every process unless the user chose another configuration."""

from __future__ import annotations

from hydro_runtime.dds.config import default_config_path, loopback_env


def test_loopback_env_fills_in_only_what_the_user_did_not_set():
    assert loopback_env({}) == {
        "CYCLONEDDS_URI": default_config_path().as_uri(),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }
    assert default_config_path().name == "cyclonedds.xml"
    mine = {"CYCLONEDDS_URI": "file:///etc/hydro/cyclonedds.xml"}
    assert loopback_env(mine) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert loopback_env({**mine, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == {}
