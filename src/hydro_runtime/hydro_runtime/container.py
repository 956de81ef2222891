"""``hydro_container NODE [NODE ...] --ros-args ...``: several hydro nodes in one process.

As a ROS 2 component container: one DDS participant, one real-time loop, and the nodes'
messages to each other handed over in the process (no CDR, no DDS on the control path),
while every topic is still published on DDS for the recorder, the viewer and ros2cli.
Each node keeps its ``NAME`` and its params-file section; ``-r __node:=NAME`` names the
process (its log lines, its stats file), ``-p KEY:=VALUE`` applies to every node that has
the parameter. The container always runs on hydro's DDS transport (rclpy has no in-process
delivery); ``ros2 node list`` still shows each node. List the valve side (the clock) first.

    hydro_container plant_sim force_servo balancer --ros-args --params-file config/rig.yaml
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import replace

from hydro_model.paramspec import ParamError

from .entry import parse_ros_args, resolve_params, serve_dds
from .node import Node
from .params_file import node_fqn
from .registry import node_classes

__all__ = ["main", "run_container"]

USAGE = (
    "usage: hydro_container NODE [NODE ...] [--ros-args --params-file FILE ... -r __node:=NAME "
    "-p KEY:=VALUE ...]\n\nRun several hydro nodes in one process (in-process delivery "
    "between them, every topic still on DDS).\nNodes: {nodes}"
)


def run_container(argv: Sequence[str]) -> int:
    """Run the nodes named in ``argv`` in this process; returns the exit code (2: bad
    arguments or parameters)."""
    argv = list(argv)
    known = node_classes()
    if not argv or any(a in ("-h", "--help") for a in argv if a != "--ros-args"):
        print(USAGE.format(nodes=", ".join(known)))
        return 0 if argv else 2
    try:
        ros = parse_ros_args(argv)
        names = ros.other
        if not names:
            raise ParamError("name at least one node")
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ParamError(f"unknown node(s) {unknown}; installed: {', '.join(known)}")
        if len(set(names)) != len(names):
            raise ParamError(f"each node once: {names}")
        # -p KEY:=VALUE goes to the nodes that have KEY; a key none of them has is an error
        specs = {name: {sp.name for sp in known[name].SPECS} for name in names}
        stray = sorted(k for k in ros.params if not any(k in sp for sp in specs.values()))
        if stray:
            raise ParamError(f"-p: no node of {names} has parameter(s) {stray}")
        nodes: list[Node] = []
        for name in names:
            cls = known[name]
            own = replace(ros, params={k: v for k, v in ros.params.items() if k in specs[name]})
            nodes.append(cls(resolve_params(cls, own, node_fqn(name, ros.namespace))))
    except (ParamError, ValueError, FileNotFoundError) as exc:
        print(f"hydro_container: {exc}", file=sys.stderr)
        return 2
    return serve_dds(nodes, ros, ros.node_name or "container")


def main() -> None:
    """Console script ``hydro_container``."""
    sys.exit(run_container(sys.argv[1:]))
