<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tsodso_core</name>
  <version>0.1.0</version>
  <description>Shared pure helpers of tsodso: scenario schema, run folders, EV fleet forecast.</description>
  <maintainer email="maintainers@tsodso.org">tsodso maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
