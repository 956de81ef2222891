<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hydro_model</name>
  <version>0.4.1</version>
  <description>Nominal hydraulic cylinder model of the paper (eqs. 1-7): flows, stiffness, Casimir, input gain.</description>
  <maintainer email="rig@hydro.invalid">hydro rig engineers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
