<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hdd_lockstep</name>
  <version>0.1.0</version>
  <description>The lockstep protocol of the HDD servo graph: master, reactive and recorder sides, pairing and run identity.</description>
  <maintainer email="dev@hdd-servo-ros.invalid">hdd-servo-ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hdd_common</exec_depend>
  <exec_depend>hdd_ros</exec_depend>
  <exec_depend>hdd_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
