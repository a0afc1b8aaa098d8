<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pliant_example_tracker</name>
  <version>0.1.0</version>
  <description>Example third-party tracker backend for Pliant (entry point pliant.drivers.tracker: example_csv): copy it to write your own driver.</description>
  <maintainer email="dev@pliant.invalid">Pliant developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>pliant_drivers</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
