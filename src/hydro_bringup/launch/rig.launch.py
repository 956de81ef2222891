"""The rig: CAN driver on the real valve and sensors, force servo, balancer, recorder.

    ros2 launch hydro_bringup rig.launch.py servo:=proposed can_interface:=socketcan \
        can_channel:=can0
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = Path(get_package_share_directory("hydro_bringup"))
    params = LaunchConfiguration("params_file")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "servo",
                default_value="proposed",
                description="force servo: proposed or conventional",
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value=str(share / "config" / "rig.yaml"),
                description="ROS 2 parameter file for every node",
            ),
            DeclareLaunchArgument(
                "record",
                default_value="true",
                description="record the control topics to an MCAP bag",
            ),
            DeclareLaunchArgument(
                "bag_path",
                default_value="hydro_rig_bag",
                description="bag directory (must not exist)",
            ),
            DeclareLaunchArgument(
                "can_interface",
                default_value="socketcan",
                description="python-can interface (socketcan, virtual, ...)",
            ),
            DeclareLaunchArgument(
                "can_channel", default_value="can0", description="python-can channel"
            ),
            Node(
                package="hydro_can_driver",
                executable="can_driver",
                name="can_driver",
                parameters=[
                    params,
                    {
                        "can_interface": LaunchConfiguration("can_interface"),
                        "can_channel": LaunchConfiguration("can_channel"),
                    },
                ],
            ),
            Node(
                package="hydro_pendulum",
                executable="balancer",
                name="balancer",
                parameters=[params],
            ),
            Node(
                package="hydro_servo",
                executable="force_servo",
                name="force_servo",
                parameters=[params, {"servo": LaunchConfiguration("servo")}],
            ),
            Node(
                package="hydro_runtime",
                executable="recorder",
                name="recorder",
                parameters=[
                    params,
                    {"bag_path": LaunchConfiguration("bag_path"), "writer_process": False},
                ],
                condition=IfCondition(LaunchConfiguration("record")),
            ),
        ]
    )
