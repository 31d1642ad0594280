cmake_minimum_required(VERSION 3.8)
project(hdd_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

set(msg_files
  "msg/Control.msg"
  "msg/ControllerDescription.msg"
  "msg/Measurement.msg"
  "msg/NnDescription.msg"
  "msg/NnState.msg"
  "msg/PlantDescription.msg"
  "msg/PlantTruth.msg"
  "msg/RecorderAck.msg"
  "msg/RunEnd.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES builtin_interfaces std_msgs
)

# The .msg text (what rosbag2 stores as a schema and rosbags registers) in share/<pkg>/msg.
# rosidl_generate_interfaces installs it there as well; stated here because tools rely on it.
install(DIRECTORY msg
  DESTINATION share/${PROJECT_NAME}
  FILES_MATCHING PATTERN "*.msg"
)

ament_export_dependencies(rosidl_default_runtime)

ament_package()
