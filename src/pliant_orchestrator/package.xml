<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pliant_orchestrator</name>
  <version>0.1.0</version>
  <description>Pliant orchestrator: scenario file to node processes, readiness, logs, metrics, clean shutdown; the `pliant` command line.</description>
  <maintainer email="dev@pliant.invalid">Pliant developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>pliant_core</exec_depend>
  <exec_depend>pliant_nodes</exec_depend>
  <exec_depend>pliant_bag</exec_depend>
  <exec_depend>pliant_viz</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
