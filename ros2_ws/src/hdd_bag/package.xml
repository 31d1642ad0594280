<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hdd_bag</name>
  <version>0.1.0</version>
  <description>Recording, bag format and replay of the HDD servo graph: the recorder node, rosbag2-compatible MCAP bags, bag info/recover, replay and the Foxglove live view.</description>
  <maintainer email="dev@hdd-servo-ros.invalid">hdd-servo-ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hdd_common</exec_depend>
  <exec_depend>hdd_bringup</exec_depend>
  <exec_depend>hdd_nn</exec_depend>          <!-- replay's drive runs its nn_node -->
  <!-- the plant models and controller kinds the bag code resolves by name through the
       hdd_common registry (entry points hdd_servo.plants, hdd_servo.controllers) -->
  <exec_depend>hdd_plant</exec_depend>
  <exec_depend>hdd_controller</exec_depend>
  <exec_depend>hdd_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- bag code (hdd_bag): rosdep keys where rosdep has one; the pip names (pinned in
       requirements.txt) otherwise. -->
  <exec_depend>python3-yaml</exec_depend>          <!-- PyYAML: metadata.yaml, rosbag2 record -->
  <exec_depend>python3-ruamel.yaml</exec_depend>   <!-- ruamel.yaml: writes metadata.yaml -->
  <exec_depend>python3-zstandard</exec_depend>     <!-- zstandard: zstd chunks (mcap writer) -->
  <exec_depend>python3-lz4</exec_depend>           <!-- lz4: rosbags' MCAP reader imports it -->
  <!-- No rosdep keys: pip install rosbags==0.11.9 (writer QoS, AnyReader),
       mcap==1.6.0 (writer, readers), mcap-ros2-support==0.6.0 (decoder),
       foxglove-sdk==0.30.3 (the live view's WebSocket server: foxglove_view). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-websockets</test_depend>  <!-- the Foxglove client of the tests -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
