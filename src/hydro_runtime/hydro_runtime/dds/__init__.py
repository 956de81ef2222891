"""Cyclone DDS transport speaking ROS 2's DDS mapping (rmw_cyclonedds_cpp conventions)."""
