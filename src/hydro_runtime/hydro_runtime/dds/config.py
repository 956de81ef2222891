"""Where the Cyclone DDS configuration comes from: ``CYCLONEDDS_URI``, else ours.

Every process of a graph, on hydro's DDS transport and on rclpy (rmw_cyclonedds_cpp), gets
the loopback-only configuration unless the user chose another: ``CYCLONEDDS_URI`` from
config/cyclonedds.xml and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (rmw_cyclonedds_cpp
then adds its own loopback fragment before the file's, which wins where both speak).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from ..config_paths import find_config

__all__ = ["apply_default_config", "default_config_path", "loopback_env"]


def default_config_path() -> Path:
    """``config/cyclonedds.xml`` of the repo, or of the installed ``hydro_bringup`` share."""
    return find_config("cyclonedds.xml")


def loopback_env(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The variables that make a process loopback-only, those ``environ`` (default: this
    process's) does not set already."""
    env = os.environ if environ is None else environ
    out = {}
    if not env.get("CYCLONEDDS_URI"):
        out["CYCLONEDDS_URI"] = default_config_path().as_uri()
    if not env.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return out


def apply_default_config() -> str:
    """Make this process loopback-only (:func:`loopback_env`) unless the user chose another
    configuration; returns ``CYCLONEDDS_URI``."""
    os.environ.update(loopback_env())
    return os.environ["CYCLONEDDS_URI"]
