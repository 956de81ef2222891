"""Where the Cyclone DDS configuration comes from: ``CYCLONEDDS_URI``, else ours."""

from __future__ import annotations

import os
from pathlib import Path

from ..config_paths import find_config

__all__ = ["apply_default_config", "default_config_path"]


def default_config_path() -> Path:
    """``config/cyclonedds.xml`` of the repo, or of the installed ``hydro_bringup`` share."""
    return find_config("cyclonedds.xml")


def apply_default_config() -> str:
    """Set ``CYCLONEDDS_URI`` to the loopback-only configuration unless the user set it."""
    uri = os.environ.get("CYCLONEDDS_URI")
    if not uri:
        uri = default_config_path().as_uri()
        os.environ["CYCLONEDDS_URI"] = uri
    return uri
