<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pliant_viz</name>
  <version>0.1.0</version>
  <description>Pliant live view: a bridge node relaying the graph's topics (raw CDR, ros2msg schemas) over the Foxglove WebSocket protocol, and a node drawing each task as visualization_msgs markers.</description>
  <maintainer email="dev@pliant.invalid">Pliant developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>pliant_core</exec_depend>
  <exec_depend>pliant_nodes</exec_depend>
  <exec_depend>pliant_bag</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
