<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lapg_trainer</name>
  <version>0.1.0</version>
  <description>Learning: PPO math, the LAPG lazy-aggregation rule, DPPO/PPO baselines, the trainer node.</description>
  <maintainer email="maintainers@tsodso.org">tsodso maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>tsodso_msgs</exec_depend>
  <exec_depend>tsodso_core</exec_depend>
  <exec_depend>dso_node</exec_depend>
  <exec_depend>tso_node</exec_depend>
  <exec_depend>ev_agents</exec_depend>
  <exec_depend>tsodso_env</exec_depend>
  <exec_depend>tsodso_baselines</exec_depend>
  <export>
    <build_type>ament_python</build_type>
    <tsodso_scenario module="lapg_trainer.scenario_section"/>
  </export>
</package>
