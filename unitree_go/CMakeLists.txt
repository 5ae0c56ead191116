cmake_minimum_required(VERSION 3.16)
project(unitree_go)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# The robot-state types the deploy node reads, with unitree_ros2's field lists (DDS type names
# unitree_go::msg::dds_::SportModeState_ etc., as the Go2 publishes them on rt/sportmodestate);
# SportModeState ends with unitree_sdk2's path_point[10] (see its .msg).
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TimeSpec.msg"
  "msg/IMUState.msg"
  "msg/PathPoint.msg"
  "msg/SportModeState.msg"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
