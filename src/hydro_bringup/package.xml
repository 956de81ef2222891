<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hydro_bringup</name>
  <version>0.4.1</version>
  <description>Launch files, the hydro CLI, experiments, analysis and plots.</description>
  <maintainer email="rig@hydro.invalid">hydro rig engineers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>
  <exec_depend>hydro_model</exec_depend>
  <exec_depend>hydro_runtime</exec_depend>
  <exec_depend>hydro_plant_sim</exec_depend>
  <exec_depend>hydro_servo</exec_depend>
  <exec_depend>hydro_pendulum</exec_depend>
  <exec_depend>hydro_can_driver</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <!-- from PyPI, not rosdep: rich (pinned in requirements.txt) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
