"""The ROS 2 launch files' common part: arguments and the node actions of both graphs.

The launch arguments become parameter dicts that launch_ros passes as a params file after
``params_file`` and ``overlay``; hydro's loader applies files in order, so the arguments
win (``servo:=conventional`` is the servo that runs). The nodes run on rclpy with the same
start-up waits (:mod:`hydro_bringup.graph`) and real-time policy (each node's
``rt_priority`` in the params file) as under ``hydro launch``, and every process on
loopback-only DDS unless the user's environment chose otherwise
(:func:`~hydro_runtime.dds.config.loopback_env`). ``secure:=true keystore:=DIR`` runs every
node with DDS Security enforced in its enclave of DIR (:mod:`hydro_bringup.security`); the
emulated rig, the hardware's stand-in, stays outside on hydro's DDS transport.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.launch_context import LaunchContext
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hydro_runtime.dds.config import domain_id, loopback_env
from hydro_servo.kinds import SERVO_KINDS

from .graph import CONTAINER, CONTAINER_WAIT, CONTROLLERS, VALVE_SIDE_WAIT, waits
from .security import KeystoreError, check_keystore, node_security

__all__ = [
    "check_arguments",
    "common_arguments",
    "controller_nodes",
    "node_action",
    "value",
    "valve_side",
]

#: the paper: control starts at t = 0.1 s
CONTROL_START_S = 0.1

PACKAGES = {
    "plant_sim": "hydro_plant_sim",
    "force_servo": "hydro_servo",
    "balancer": "hydro_pendulum",
    "recorder": "hydro_runtime",
    "can_driver": "hydro_can_driver",
    "rig_emulator": "hydro_can_driver",
    "viewer": "hydro_bringup",
}


def common_arguments(graph: str) -> list[DeclareLaunchArgument]:
    """Arguments of both launch files."""
    share = Path(get_package_share_directory("hydro_bringup"))
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return [
        DeclareLaunchArgument(
            "servo", default_value="proposed", description="force servo", choices=list(SERVO_KINDS)
        ),
        DeclareLaunchArgument(
            "params_file",
            default_value=str(share / "config" / "rig.yaml"),
            description="ROS 2 parameter file for every node",
        ),
        DeclareLaunchArgument(
            "overlay",
            default_value="",
            description="a second params file applied on top (e.g. identified parameters)",
        ),
        DeclareLaunchArgument(
            "record", default_value="true", description="record every topic to an MCAP bag"
        ),
        DeclareLaunchArgument(
            "bag",
            default_value=f"hydro_{graph}_{stamp}",
            description="bag directory the recorder creates (must not exist)",
        ),
        DeclareLaunchArgument(
            "view",
            default_value="false",
            description="serve every topic to Foxglove (ws://127.0.0.1:view_port)",
        ),
        DeclareLaunchArgument(
            "view_port", default_value="8765", description="the Foxglove WebSocket port"
        ),
        DeclareLaunchArgument(
            "container",
            default_value="false",
            description="true: the valve side, servo and balancer in one process (hydro's DDS "
            "transport, in-process delivery between them, every topic still on DDS)",
        ),
        DeclareLaunchArgument(
            "secure",
            default_value="false",
            description="true: DDS Security enforced, every node on rclpy in its enclave of "
            "keystore (hydro keystore init DIR)",
        ),
        DeclareLaunchArgument(
            "keystore",
            default_value=os.environ.get("ROS_SECURITY_KEYSTORE", ""),
            description="secure:=true: the SROS2 keystore (default: ROS_SECURITY_KEYSTORE)",
        ),
        DeclareLaunchArgument(
            "theta0",
            default_value="-16.0",
            description="initial pendulum angle [deg] of the simulated or emulated plant",
        ),
        DeclareLaunchArgument(
            "stats_dir",
            default_value="",
            description="write each node's timing figures and counters to DIR/NAME.json "
            "when it ends (as hydro launch does; empty: none)",
        ),
    ]


def value(context: LaunchContext, name: str) -> str:
    """A launch argument's value."""
    return LaunchConfiguration(name).perform(context)


def _truth(text: str) -> bool:
    if text.lower() in ("true", "1", "yes", "on"):
        return True
    if text.lower() in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"expected true or false, got {text!r}")


class LaunchArgumentError(ValueError):
    """A launch argument no node could run with (raised before any node starts)."""


def check_arguments(
    context: LaunchContext,
    flags: tuple[str, ...] = (),
    numbers: tuple[str, ...] = (),
    ports: tuple[str, ...] = (),
) -> None:
    """Every argument of :func:`common_arguments` (and the graph's own ``flags``, ``numbers``
    and ``ports``) readable, the params files there, the bag not yet there: one error
    naming the argument, before any node starts."""
    problems = []
    for name in ("record", "view", "container", "secure", *flags):
        try:
            _truth(value(context, name))
        except ValueError:
            problems.append(f"{name}:={value(context, name)}: expected true or false")
    for name in ("theta0", *numbers):
        try:
            if not math.isfinite(float(value(context, name))):
                raise ValueError
        except ValueError:
            problems.append(f"{name}:={value(context, name)}: expected a finite number")
    for name in ("view_port", *ports):
        text = value(context, name)
        if not (text.isdigit() and 0 < int(text) < 65536):
            problems.append(f"{name}:={text}: expected a TCP port (1-65535)")
    for name in ("params_file", "overlay"):
        path = value(context, name)
        if (path or name == "params_file") and not Path(path).is_file():
            problems.append(f"{name}:={path}: no such file")
    if not problems and _truth(value(context, "secure")):
        if _truth(value(context, "container")):
            problems.append("secure:=true: the container runs on hydro's DDS transport, "
                            "which has no DDS Security plugins: drop container:=true")  # fmt: skip
        elif not value(context, "keystore"):
            problems.append("secure:=true needs keystore:=DIR (hydro keystore init DIR)")
    bag = value(context, "bag")
    if not problems and _truth(value(context, "record")) and Path(bag).exists():
        problems.append(f"bag:={bag}: exists (the recorder creates it; choose a new name)")
    if problems:
        raise LaunchArgumentError("; ".join(problems))


def _params_files(context: LaunchContext) -> list[Any]:
    """``params_file``, then ``overlay`` if given."""
    overlay = value(context, "overlay")
    return [value(context, "params_file"), *([overlay] if overlay else [])]


def _stats(context: LaunchContext, name: str) -> dict[str, str]:
    """``stats_dir:=DIR``: the node writes its figures to ``DIR/name.json`` (a container:
    one file per node it holds, beside that)."""
    folder = value(context, "stats_dir")
    if not folder:
        return {}
    Path(folder).mkdir(parents=True, exist_ok=True)
    return {"HYDRO_STATS_FILE": str(Path(folder).absolute() / f"{name}.json")}


def node_action(
    context: LaunchContext,
    name: str,
    wait: str,
    params: dict[str, Any],
    record: bool,
    transport: str = "rclpy",
) -> Node:
    """One hydro node on rclpy (``transport``: or hydro's DDS transport, which ros2cli
    sees as well): the params file(s), then ``params`` (which win)."""
    files = _params_files(context)
    env = {
        "HYDRO_TRANSPORT": transport,
        "HYDRO_WAIT": waits(wait, record),
        **_stats(context, name),
        **loopback_env(),
    }
    extra: dict[str, Any] = {}
    if _truth(value(context, "secure")):
        keystore = Path(value(context, "keystore"))
        inside = transport != "dds"  # the emulated rig: outside the secure graph
        if inside:
            try:
                check_keystore(keystore, [name], domain_id())
            except KeystoreError as exc:
                raise LaunchArgumentError(f"secure:=true: {exc}") from exc
        secure_vars, ros_arguments = node_security(keystore, name, inside)
        env.update(secure_vars)
        if ros_arguments:
            extra["ros_arguments"] = ros_arguments
    if name == "recorder":
        env["HYDRO_NICE"] = "10"  # the recorder may lag (deep queues); the control loop may not
        # the rig does not run on unrecorded: the recorder's end (a failure, a kill) ends
        # the launch, every node stopping as on Ctrl-C
        why = "the recorder stopped: the graph does not run unrecorded"
        extra["on_exit"] = [Shutdown(reason=why)]
    return Node(
        package=PACKAGES[name],
        executable=name,
        name=name,
        parameters=[*files, params] if params else files,
        additional_env=env,
        output="screen",
        **extra,
    )


def _controller_params(context: LaunchContext) -> dict[str, dict[str, Any]]:
    """What the launch arguments set on the recorder, balancer and servo."""
    return {
        "recorder": {"bag_path": str(Path(value(context, "bag")).absolute())},
        "balancer": {},
        "force_servo": {"servo": value(context, "servo"), "enable_after_s": CONTROL_START_S},
    }


def controller_nodes(context: LaunchContext) -> tuple[list[Node], dict[str, Any], bool]:
    """Recorder (if ``record``), balancer and servo (not with ``container:=true``: they run
    in the valve side's process, :func:`valve_side`); also the plant-side parameters of the
    pendulum run and whether the graph records."""
    record = _truth(value(context, "record"))
    contain = _truth(value(context, "container"))
    per_node = _controller_params(context)
    nodes = [
        node_action(context, name, wait, per_node[name], record)
        for name, _, wait in CONTROLLERS
        if (record if name == "recorder" else not contain)
    ]
    if _truth(value(context, "view")):  # first: it waits for no one, nobody waits for it
        view = {"port": int(value(context, "view_port"))}
        nodes.insert(0, node_action(context, "viewer", "", view, record))
    plant = {"initial_pendulum_rad": math.radians(float(value(context, "theta0")))}
    return nodes, plant, record


def valve_side(context: LaunchContext, name: str, params: dict[str, Any], record: bool) -> Node:
    """The valve side (``plant_sim`` or ``can_driver``) as a node of its own; with
    ``container:=true`` the :data:`~hydro_bringup.graph.CONTAINER` process that holds it, the
    servo and the balancer (hydro_container, always on hydro's DDS transport). The
    arguments' values for each node go in a params file of sections by node name, after
    ``params_file`` and ``overlay``."""
    import tempfile

    import yaml

    if not _truth(value(context, "container")):
        return node_action(context, name, VALVE_SIDE_WAIT, params, record)
    members = {name: params, **{k: v for k, v in _controller_params(context).items()
                                if k != "recorder"}}  # fmt: skip
    with tempfile.NamedTemporaryFile(
        "w", prefix="hydro_container_", suffix=".yaml", delete=False
    ) as fh:
        yaml.safe_dump({k: {"ros__parameters": v} for k, v in members.items() if v}, fh)
    return Node(
        package="hydro_runtime",
        executable="hydro_container",
        name=CONTAINER,
        arguments=list(members),
        parameters=[*_params_files(context), Path(fh.name)],
        additional_env={
            "HYDRO_TRANSPORT": "dds",
            "HYDRO_WAIT": waits(CONTAINER_WAIT, record),
            **_stats(context, CONTAINER),
            **loopback_env(),
        },
        output="screen",
    )
