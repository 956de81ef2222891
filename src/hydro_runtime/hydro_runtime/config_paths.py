"""Where the rig's configuration files are: the repo's ``config/`` or the installed share."""

from __future__ import annotations

from pathlib import Path

__all__ = ["find_config"]


def find_config(name: str) -> Path:
    """``config/NAME`` next to the sources, else ``share/hydro_bringup/config/NAME``."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        for cand in (
            parent / "config" / name,
            parent / "share" / "hydro_bringup" / "config" / name,
        ):
            if cand.is_file():
                return cand
    raise FileNotFoundError(f"config/{name} not found next to the sources or in the share")
