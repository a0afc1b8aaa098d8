<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pliant_bag</name>
  <version>0.1.0</version>
  <description>Pliant bag tools on rosbags: recorder and player nodes (raw bytes, recorded QoS and timing), info, export, conversion and recovery of rosbag2 bags (MCAP and sqlite3), and their command line (python -m pliant_bag).</description>
  <maintainer email="dev@pliant.invalid">Pliant developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>pliant_core</exec_depend>
  <exec_depend>pliant_nodes</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
