"""Every hydro node class, found through the ``hydro.nodes`` entry points of the packages.

Each package declares its nodes in its ``setup.py``; this lets any process (a console
script, the CLI) check a whole parameter file against every node without importing the node
packages from here.
"""

from __future__ import annotations

from functools import cache
from importlib.metadata import entry_points

from hydro_model.paramspec import ParamSpec

from .node import Node

__all__ = ["GROUP", "node_classes", "node_specs"]

GROUP = "hydro.nodes"


@cache
def node_classes() -> dict[str, type[Node]]:
    """``NAME -> class`` of every installed hydro node."""
    out: dict[str, type[Node]] = {}
    for ep in entry_points(group=GROUP):
        cls = ep.load()
        if ep.name != cls.NAME:
            raise RuntimeError(f"entry point {ep.name} = {ep.value} is node '{cls.NAME}'")
        out[cls.NAME] = cls
    return dict(sorted(out.items()))


def node_specs() -> dict[str, tuple[ParamSpec, ...]]:
    """``NAME -> SPECS`` of every installed hydro node."""
    return {name: cls.SPECS for name, cls in node_classes().items()}
