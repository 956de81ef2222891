"""hydro_bringup: the hydro CLI, experiments, analysis, figures and the ROS 2 launch files."""
