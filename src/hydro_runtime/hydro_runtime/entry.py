"""Console-script entry of every node: ROS 2 arguments, parameters, transport choice.

``plant_sim --ros-args --params-file config/rig.yaml -r __node:=plant_sim -p seed:=3``
behaves the same on both transports: the parameters are resolved by one loader
(:class:`~hydro_runtime.params_file.ParamStack`) from the same arguments. Under ROS 2
(``import rclpy`` works and ``HYDRO_TRANSPORT`` is not ``dds``) the node runs on rclpy;
otherwise on the Cyclone DDS transport with ROS 2's DDS mapping.

Environment: ``HYDRO_TRANSPORT`` (``auto``, ``dds``, ``rclpy``), ``HYDRO_PARAMS`` (the params
file when none is given), ``HYDRO_WAIT`` (peers to match before spinning),
``HYDRO_DURATION_S`` (stop after this long), ``HYDRO_STATS_FILE`` (write timing figures).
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
from .params_file import ParamStack, node_fqn, parse_value

__all__ = [
    "RosArgs",
    "parse_ros_args",
    "parse_wait_spec",
    "resolve_params",
    "run_node",
    "transport_choice",
    "write_stats",
]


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
        elif in_ros and a in ("--params-file", "-r", "--remap", "-p", "--param"):
            if i + 1 >= len(args):
                raise ParamError(f"--ros-args: {a} needs a value")
            i += 1
            value = args[i]
            if a == "--params-file":
                out.params_files.append(Path(value))
            elif a in ("-r", "--remap"):
                src, _, dst = value.partition(":=")
                if src == "__node":
                    out.node_name = dst
                elif src == "__ns":
                    out.namespace = dst
                else:
                    out.remaps[src] = dst
            else:
                key, sep, text = value.partition(":=")
                if not sep or not key:
                    raise ParamError(f"--ros-args -p {value!r}: expected KEY:=VALUE")
                out.params[key] = parse_value(text)
        elif in_ros:
            pass  # other ROS arguments (--log-level, -e ...) do not concern hydro
        else:
            out.other.append(a)
        i += 1
    return out


def _default_params_files() -> list[Path]:
    from_env = os.environ.get("HYDRO_PARAMS")
    if from_env:
        return [Path(from_env)]
    from .config_paths import find_config

    return [find_config("rig.yaml")]


def resolve_params(cls: type[Node], ros: RosArgs, fqn: str | None = None) -> dict[str, Any]:
    """The node's validated parameters from the ROS arguments (the one loader's rules).

    ``fqn``: the node's fully qualified name as the middleware resolved it (default: from
    ``-r __node:=`` / ``-r __ns:=``). The whole file is checked against every installed
    node, so a misspelt key in ``/**`` is an error on every path.
    """
    files = ros.params_files or _default_params_files()
    stack = ParamStack.load(files)
    fqn = fqn or node_fqn(ros.node_name or cls.NAME, ros.namespace)
    try:
        from .registry import node_specs

        known = node_specs()
    except Exception:  # a broken sibling package must not hide this node's own errors
        known = {}
    stack.check_sections({**known, cls.NAME: cls.SPECS}, own=fqn)
    extra = (*cls.PARAM_SECTIONS, cls.NAME)
    return stack.for_node(fqn, cls.SPECS, extra, ros.params)


def parse_wait_spec(text: str) -> dict[str, int]:
    """``"w:/a=3;r:/b=1"`` -> ``{"w:/a": 3, "r:/b": 1}`` (peers to wait for before spinning)."""
    out: dict[str, int] = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        key, _, n = part.partition("=")
        out[key] = int(n)
    return out


def transport_choice() -> str:
    """``rclpy`` or ``dds``, from ``HYDRO_TRANSPORT`` and whether rclpy imports; only
    ``rclpy`` where DDS Security is asked for (``ROS_SECURITY_ENABLE=true``)."""
    from .dds.config import NO_SECURITY, security_requested

    want = os.environ.get("HYDRO_TRANSPORT", "auto")
    if want not in ("auto", "dds", "rclpy"):
        raise ParamError(f"HYDRO_TRANSPORT={want!r}: expected auto, dds or rclpy")
    secure = security_requested()
    if want == "dds":
        if secure:
            raise ParamError(NO_SECURITY)
        return "dds"
    try:
        import rclpy  # noqa: F401
    except ImportError as exc:
        if want == "rclpy" or secure:
            raise ParamError(
                f"{'DDS Security' if secure else 'HYDRO_TRANSPORT=rclpy'} needs rclpy, which "
                f"does not import ({exc}); source /opt/ros/jazzy/setup.bash"
            ) from exc
        return "dds"
    return "rclpy"


def write_stats(name: str, stats: dict[str, Any], node: Node, beside: bool = False) -> None:
    """Write the loop's and the node's figures to ``HYDRO_STATS_FILE`` (if set); ``beside``
    (a node of a container): to ``NAME.json`` in that file's folder."""
    stats_file = os.environ.get("HYDRO_STATS_FILE")
    if stats_file:
        path = Path(stats_file).with_name(f"{name}.json") if beside else Path(stats_file)
        path.write_text(json.dumps({"node": name, **stats, **node.summary()}, indent=2))


def _print_help(cls: type[Node]) -> None:
    print(
        f"usage: {cls.NAME} [--ros-args --params-file FILE ... -r __node:=NAME "
        f"-p KEY:=VALUE ...]\n\n{(cls.__doc__ or '').strip()}\n\n"
        "Parameters (files in order, later files win; -p last):"
    )
    for s in cls.SPECS:
        default = "" if s.default is None else f" (default {s.default!r})"
        print(f"  {s.name:32s} {s.allowed():40s} {s.doc}{default}")


def _trace_heap(path: Path, warmup_s: float = 60.0) -> None:
    """Start tracemalloc; ``warmup_s`` later take a baseline snapshot, and at exit write
    the 25 source lines whose allocations grew most since then to ``path``."""
    import atexit
    import threading
    import tracemalloc

    tracemalloc.start(8)
    base: list[Any] = []
    threading.Timer(warmup_s, lambda: base.append(tracemalloc.take_snapshot())).start()

    def report() -> None:
        if not base:
            return
        stats = tracemalloc.take_snapshot().compare_to(base[0], "lineno")
        lines = [f"growth since {warmup_s:g} s after ready (tracemalloc, Python heap only)"]
        lines += [str(st) for st in stats[:25]]
        path.write_text("\n".join(lines) + "\n")

    atexit.register(report)


def run_node(cls: type[Node], argv: Sequence[str] | None = None) -> int:
    """Run ``cls`` as a process; returns the exit code (2: bad parameters)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in argv if a != "--ros-args"):
        _print_help(cls)
        return 0
    try:
        ros = parse_ros_args(argv)
        transport = transport_choice()
    except ParamError as exc:
        print(f"{cls.NAME}: {exc}", file=sys.stderr)
        return 2
    try:
        if transport == "rclpy":
            from .rclpy_transport import run_rclpy

            return run_rclpy(cls, ros, argv)
        return _run_dds(cls, ros)
    except KeyboardInterrupt:  # Ctrl-C before the loop's own handler is in place
        print(f"{ros.node_name or cls.NAME}: interrupted while starting", file=sys.stderr)
        return 130


def _run_dds(cls: type[Node], ros: RosArgs) -> int:
    name = ros.node_name or cls.NAME
    try:
        node = cls(resolve_params(cls, ros))
    except (ParamError, ValueError, FileNotFoundError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    return serve_dds([node], ros, name, node_name=name)


def serve_dds(nodes: Sequence[Node], ros: RosArgs, name: str, node_name: str | None = None) -> int:
    """Run ``nodes`` in this process on the DDS transport (one node, or a container) until
    the duration is up or a signal stops them; ``name`` names the process in messages."""
    from .dds.config import domain_id
    from .dds.transport import DdsTransport

    try:
        transport = DdsTransport(
            nodes,
            domain_id(),
            ros.remaps,
            node_name,
            ros.namespace,
            process_name=name,
        )
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"{name}: cannot start: {exc}", file=sys.stderr)
        for node in nodes:
            node.shutdown()
        return 1
    # the full collection before the loop (tens of ms, more on a busy machine) while no
    # peer waits for this process yet: once matched, the graph's clock may start at once
    transport.settle()
    wanted = parse_wait_spec(os.environ.get("HYDRO_WAIT", ""))
    if wanted:
        timeout = float(os.environ.get("HYDRO_PEER_TIMEOUT_S", "20"))
        if not transport.wait_for_peers(wanted, timeout):
            print(
                f"{name}: peers not matched within {timeout:g} s: wanted {wanted}, "
                f"have {transport.matched()}",
                file=sys.stderr,
            )
            for node in nodes:
                node.shutdown()
            return 3
    print(f"{name}: ready", flush=True)
    run_for = os.environ.get("HYDRO_DURATION_S")
    trace_dir = os.environ.get("HYDRO_TRACEMALLOC_DIR")
    if trace_dir:  # developer aid: where the node's Python heap grows
        _trace_heap(Path(trace_dir) / f"{name}.tracemalloc.txt")
    profile_dir = os.environ.get("HYDRO_PROFILE_DIR")
    if profile_dir:  # developer aid: cProfile of the node's loop
        import cProfile

        prof = cProfile.Profile()
        prof.runcall(transport.spin, float(run_for) if run_for else None)
        prof.dump_stats(str(Path(profile_dir) / f"{name}.prof"))
    else:
        transport.spin(float(run_for) if run_for else None)
    for mb in transport.members:
        write_stats(mb.name, mb.stats.summary(), mb.node, len(nodes) > 1)
    return 0
