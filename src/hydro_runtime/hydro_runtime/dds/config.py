"""Where the Cyclone DDS configuration comes from: ``CYCLONEDDS_URI``, else ours."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["apply_default_config", "default_config_path"]


def default_config_path() -> Path:
    """``config/cyclonedds.xml`` of the repo, or of the installed ``hydro_bringup`` share."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        for cand in (
            parent / "config" / "cyclonedds.xml",
            parent / "share" / "hydro_bringup" / "config" / "cyclonedds.xml",
        ):
            if cand.is_file():
                return cand
    raise FileNotFoundError("config/cyclonedds.xml not found; set CYCLONEDDS_URI")


def apply_default_config() -> str:
    """Set ``CYCLONEDDS_URI`` to the loopback-only configuration unless the user set it."""
    uri = os.environ.get("CYCLONEDDS_URI")
    if not uri:
        uri = default_config_path().as_uri()
        os.environ["CYCLONEDDS_URI"] = uri
    return uri
