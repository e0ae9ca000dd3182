<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tso_node</name>
  <version>0.1.0</version>
  <description>Stage 1: modified 6-bus case, frequency-constrained unit commitment, FR pricing, frequency dynamics, TSO node.</description>
  <maintainer email="maintainers@tsodso.org">tsodso maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tsodso_msgs</exec_depend>
  <exec_depend>tsodso_core</exec_depend>
  <export>
    <build_type>ament_python</build_type>
    <tsodso_scenario module="tso_node.scenario_section"/>
  </export>
</package>
