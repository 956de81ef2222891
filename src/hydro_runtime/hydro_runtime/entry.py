"""Console-script entry of every node: ROS 2 arguments, parameters, transport choice.

``plant_sim --ros-args --params-file config/rig.yaml -r __node:=plant_sim -p seed:=3``
behaves the same with and without ROS: under ROS 2 (``import rclpy`` works and
``HYDRO_TRANSPORT`` is not ``dds``) the node runs on rclpy; otherwise on the Cyclone DDS
transport with ROS 2's DDS mapping.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydro_model.paramspec import ParamError

from .node import Node
from .params_file import load_params_file, parse_value

__all__ = ["RosArgs", "parse_ros_args", "parse_wait_spec", "run_node"]


@dataclass
class RosArgs:
    """What ``--ros-args`` carried."""

    params_files: list[Path] = field(default_factory=list)
    node_name: str | None = None
    namespace: str = ""
    remaps: dict[str, str] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    other: list[str] = field(default_factory=list)


def parse_ros_args(argv: Sequence[str]) -> RosArgs:
    """Parse ``--ros-args ... [--]``: ``--params-file F``, ``-r a:=b``, ``-p k:=v``."""
    out = RosArgs()
    args = list(argv)
    i = 0
    in_ros = False
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--" and in_ros:
            in_ros = False
        elif in_ros and a == "--params-file":
            i += 1
            out.params_files.append(Path(args[i]))
        elif in_ros and a in ("-r", "--remap"):
            i += 1
            src, _, dst = args[i].partition(":=")
            if src == "__node":
                out.node_name = dst
            elif src == "__ns":
                out.namespace = dst
            else:
                out.remaps[src] = dst
        elif in_ros and a in ("-p", "--param"):
            i += 1
            key, _, value = args[i].partition(":=")
            out.params[key] = parse_value(value)
        elif in_ros:
            pass  # other ROS arguments (--log-level, -e ...) do not concern hydro
        else:
            out.other.append(a)
        i += 1
    return out


def _load_params(cls: type[Node], ros: RosArgs) -> dict[str, Any]:
    files = ros.params_files
    if not files:
        from_env = os.environ.get("HYDRO_PARAMS")
        if from_env:
            files = [Path(from_env)]
        else:
            here = Path(__file__).resolve()
            for parent in here.parents:
                for cand in (
                    parent / "config" / "rig.yaml",
                    parent / "share" / "hydro_bringup" / "config" / "rig.yaml",
                ):
                    if cand.is_file() and not files:
                        files = [cand]
    if not files:
        raise ParamError("no parameter file: pass --ros-args --params-file FILE")
    name = ros.node_name or cls.NAME
    merged: dict[str, Any] = {}
    for path in files:
        pf = load_params_file(path)
        values = {
            **pf.sections.get("/**", {}),
            **pf.sections.get(name, {}),
            **pf.sections.get(cls.NAME, {}),
        }
        merged.update(values)
    merged.update(ros.params)
    from hydro_model.paramspec import validate_values

    names = {s.name for s in cls.SPECS}
    return validate_values(
        {k: v for k, v in merged.items() if k in names},
        cls.SPECS,
        f"{', '.join(map(str, files))} [{name}]",
    )


def parse_wait_spec(text: str) -> dict[str, int]:
    """``"w:/a=3;r:/b=1"`` -> ``{"w:/a": 3, "r:/b": 1}`` (peers to wait for before spinning)."""
    out: dict[str, int] = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        key, _, n = part.partition("=")
        out[key] = int(n)
    return out


def run_node(cls: type[Node], argv: Sequence[str] | None = None) -> int:
    """Run ``cls`` as a process; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv if a != "--ros-args"):
        print(
            f"usage: {cls.NAME} [--ros-args --params-file FILE -r __node:=NAME "
            f"-p KEY:=VALUE]\n\n{(cls.__doc__ or '').strip()}\n\nparameters:"
        )
        for s in cls.SPECS:
            print(f"  {s.name:32s} {s.allowed():40s} {s.doc}")
        return 0
    ros = parse_ros_args(argv)
    if os.environ.get("HYDRO_TRANSPORT", "auto") != "dds":
        try:
            import rclpy  # noqa: F401
        except ImportError:
            pass
        else:
            from .rclpy_transport import run_rclpy

            return run_rclpy(cls, argv)
    try:
        params = _load_params(cls, ros)
        node = cls(params)
    except (ParamError, ValueError) as exc:
        print(f"{ros.node_name or cls.NAME}: {exc}", file=sys.stderr)
        return 2
    from .dds.transport import DdsTransport

    transport = DdsTransport(
        node, int(os.environ.get("ROS_DOMAIN_ID", "0")), ros.remaps, ros.node_name
    )
    wanted = parse_wait_spec(os.environ.get("HYDRO_WAIT", ""))
    if wanted:
        timeout = float(os.environ.get("HYDRO_PEER_TIMEOUT_S", "20"))
        if not transport.wait_for_peers(wanted, timeout):
            print(
                f"{cls.NAME}: peers not matched within {timeout:g} s: wanted {wanted}, "
                f"have {transport.matched()}",
                file=sys.stderr,
            )
            return 3
    print(f"{cls.NAME}: ready", flush=True)
    run_for = os.environ.get("HYDRO_DURATION_S")
    profile_dir = os.environ.get("HYDRO_PROFILE_DIR")
    if profile_dir:  # developer aid: cProfile of the node's loop
        import cProfile

        prof = cProfile.Profile()
        prof.runcall(transport.spin, float(run_for) if run_for else None)
        prof.dump_stats(str(Path(profile_dir) / f"{cls.NAME}.prof"))
    else:
        transport.spin(float(run_for) if run_for else None)
    stats_file = os.environ.get("HYDRO_STATS_FILE")
    if stats_file:
        Path(stats_file).write_text(
            json.dumps({"node": cls.NAME, **transport.stats.summary(), **node.summary()}, indent=2)
        )
    return 0
