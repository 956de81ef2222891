"""SIL graph on ROS 2: simulated plant, force servo, balancer and the bag recorder.

    ros2 launch hydro_bringup sim.launch.py servo:=conventional record:=true bag:=runs/sim1

Arguments (`ros2 launch hydro_bringup sim.launch.py --show-args`): servo, params_file,
overlay, record, bag, view, view_port, container, secure, keystore, theta0, stats_dir. They
win over the params files. `secure:=true keystore:=DIR` runs every node with DDS Security in
its enclave of DIR (`hydro keystore init DIR`).
"""

from launch import LaunchDescription
from launch.actions import OpaqueFunction

from hydro_bringup.ros_launch import check_arguments, common_arguments, controller_nodes, valve_side


def _nodes(context):
    check_arguments(context)  # a wrong argument stops the launch before any node starts
    nodes, plant, record = controller_nodes(context)
    return [*nodes, valve_side(context, "plant_sim", plant, record)]


def generate_launch_description():
    return LaunchDescription([*common_arguments("sim"), OpaqueFunction(function=_nodes)])
