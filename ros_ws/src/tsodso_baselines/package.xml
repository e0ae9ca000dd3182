<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tsodso_baselines</name>
  <version>0.1.0</version>
  <description>Model-based baselines of the evaluation: the perfect-foresight oracle and ADMM distributed control over the day's EVs and feeder.</description>
  <maintainer email="maintainers@tsodso.org">tsodso maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>tsodso_core</exec_depend>
  <exec_depend>dso_node</exec_depend>
  <exec_depend>ev_agents</exec_depend>
  <exec_depend>tsodso_env</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
