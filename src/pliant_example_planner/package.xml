<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pliant_example_planner</name>
  <version>0.1.0</version>
  <description>Example third-party shape planner for Pliant (entry point pliant.shape_planners: even_arc): copy it to write your own planner.</description>
  <maintainer email="dev@pliant.invalid">Pliant developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>pliant_core</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
