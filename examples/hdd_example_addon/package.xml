<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hdd_example_addon</name>
  <version>0.1.0</version>
  <description>An add-on of one's own for the hdd-servo-ros loop, registered through the hdd_servo.compensators entry point: a model-based bias and friction compensator.</description>
  <maintainer email="dev@hdd-servo-ros.invalid">hdd-servo-ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hdd_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
