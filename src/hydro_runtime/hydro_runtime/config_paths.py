"""Where the rig's configuration files are: the repo's ``config/`` or ``hydro_bringup``'s share;
and where the real rig keeps its state (:func:`rig_latch_file`).

Looked up in this order: ``config/NAME`` beside the sources (a checkout, an editable or a
``--symlink-install`` build), the ``hydro_bringup`` share found through ament_index (every
colcon layout: isolated, ``--merge-install``), and ``share/hydro_bringup/config`` under an
ancestor of this file (a pip install into a venv).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["find_config", "rig_latch_file"]

_SHARE = Path("share") / "hydro_bringup" / "config"


def _ament_share() -> list[Path]:
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        # no ament_index_python: read AMENT_PREFIX_PATH as it would
        return [Path(p) / _SHARE for p in os.environ.get("AMENT_PREFIX_PATH", "").split(":") if p]
    try:
        return [Path(get_package_share_directory("hydro_bringup")) / "config"]
    except PackageNotFoundError:
        return []


def _checkout(here: Path) -> Path | None:
    """The repository root if this file is its ``src/hydro_runtime/hydro_runtime/`` (a
    checkout, an editable or a symlink install), else None: an installed copy never takes
    an unrelated ``config/`` of some ancestor directory."""
    if len(here.parents) < 4:
        return None
    repo = here.parents[3]
    return repo if (repo / "src" / "hydro_runtime" / "hydro_runtime") == here.parent else None


def find_config(name: str) -> Path:
    """The path of ``config/NAME``; FileNotFoundError lists where it was looked for."""
    here = Path(__file__).resolve()
    tried: list[Path] = []
    repo = _checkout(here)
    if repo is not None:
        cand = repo / "config" / name
        tried.append(cand)
        if cand.is_file():
            return cand
    for share in _ament_share():
        tried.append(share / name)
        if (share / name).is_file():
            return share / name
    for parent in here.parents:
        cand = parent / _SHARE / name
        if cand.is_file():
            return cand
    raise FileNotFoundError(
        f"config/{name} not found: not beside the sources, not in the hydro_bringup share "
        f"(ament_index, AMENT_PREFIX_PATH) nor under {here.parents[-1]}; looked at "
        f"{', '.join(str(t) for t in tried[:3])}, ..."
    )


def rig_latch_file() -> Path:
    """Where the real rig's CAN driver keeps a latch across restarts unless its
    ``latch_file`` says otherwise: ``$XDG_STATE_HOME/hydro/can_driver.latch``."""
    state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state) / "hydro" / "can_driver.latch"
