"""The rig on ROS 2: CAN driver on the valve and sensors, force servo, balancer, recorder.

    ros2 launch hydro_bringup rig.launch.py can_interface:=socketcan can_channel:=can0
    ros2 launch hydro_bringup rig.launch.py emulate:=true      # the emulated rig, no hardware

Arguments (`--show-args`): servo, params_file, overlay, record, bag, view, view_port, container,
secure, keystore, theta0, stats_dir, can_interface, can_channel, emulate, arm, can_port,
latch_file, jitter_us.
The valve starts disabled; it is enabled once every device is alive, the pressures are in
their window and the operator arms it (`hydro arm`, or arm:=true; the emulated rig arms
itself). They win over the params files. With emulate:=true the emulated rig serves its CAN
bus over loopback TCP (socketcand protocol) and the driver, started once the emulated devices
serve their bus, connects with python-can's socketcand client, as under `hydro launch rig
--emulate`. Without it, a latched safe state survives a restart of the driver in latch_file.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessIO

from hydro_bringup.graph import EMULATOR
from hydro_bringup.ros_launch import (
    check_arguments,
    common_arguments,
    controller_nodes,
    node_action,
    value,
    valve_side,
)
from hydro_runtime.config_paths import rig_latch_file


def _nodes(context):
    # a wrong argument stops the launch before any node starts
    check_arguments(context, flags=("emulate", "arm"), numbers=("jitter_us",), ports=("can_port",))
    nodes, plant, record = controller_nodes(context)
    if value(context, "emulate").lower() in ("true", "1", "yes", "on"):
        bus = {"can_channel": "vcan0", "can_port": int(value(context, "can_port"))}
        driver = {**bus, "can_interface": "socketcand", "arm_on_start": True}
        emulator = {
            **bus,
            **plant,
            "can_interface": "socketcand_server",
            "jitter_us": float(value(context, "jitter_us")),
            "wait_for_driver_s": 60.0,
        }
        # the emulated rig stands in for the hardware, not for a ROS node: it runs on hydro's
        # DDS transport (under rclpy its 1 kHz clock jittered by 28-33 ms p99 on a 2-core
        # machine and the pendulum fell; on DDS 0.5 ms, balanced: docs/ros2.md)
        emu = node_action(context, EMULATOR[0], EMULATOR[2], emulator, record, transport="dds")
        # the driver brings the devices up at its start: it starts once they are on the bus
        driver_action = valve_side(context, "can_driver", driver, record)
        started: list[bool] = []

        def on_output(event):
            if not started and b"serving the CAN bus" in event.text:
                started.append(True)
                return [driver_action]
            return None

        handler = OnProcessIO(target_action=emu, on_stdout=on_output, on_stderr=on_output)
        return [emu, RegisterEventHandler(handler), *nodes]
    else:
        driver = {
            "can_interface": value(context, "can_interface"),
            "can_channel": value(context, "can_channel"),
            "arm_on_start": value(context, "arm").lower() in ("true", "1", "yes", "on"),
            "latch_file": value(context, "latch_file"),
        }
    return [*nodes, valve_side(context, "can_driver", driver, record)]


def generate_launch_description():
    return LaunchDescription(
        [
            *common_arguments("rig"),
            DeclareLaunchArgument(
                "can_interface",
                default_value="socketcan",
                description="python-can interface of the rig's bus (socketcan, socketcand, ...)",
            ),
            DeclareLaunchArgument(
                "can_channel", default_value="can0", description="python-can channel"
            ),
            DeclareLaunchArgument(
                "emulate",
                default_value="false",
                description="true: run against the emulated rig (CAN over loopback TCP)",
            ),
            DeclareLaunchArgument(
                "arm",
                default_value="false",
                description="enable the valve once the arming checks pass (else `hydro arm`)",
            ),
            DeclareLaunchArgument(
                "can_port", default_value="29536", description="emulate: the bus's TCP port"
            ),
            DeclareLaunchArgument(
                "latch_file",
                default_value=str(rig_latch_file()),
                description="the real rig: a latched safe state survives a restart of the "
                "driver in this file ('': in memory only)",
            ),
            DeclareLaunchArgument(
                "jitter_us",
                default_value="50.0",
                description="emulate: random delay of each cycle's sensor frames [us]",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
