<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hdd_ros</name>
  <version>0.1.0</version>
  <description>rclpy glue of the HDD servo graph's nodes: QoS, takes with the publisher's GID, the input waiter, parameter declaration and the node lifecycle.</description>
  <maintainer email="dev@hdd-servo-ros.invalid">hdd-servo-ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hdd_common</exec_depend>
  <exec_depend>hdd_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-greenlet</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
