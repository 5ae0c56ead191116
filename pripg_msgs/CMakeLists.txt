cmake_minimum_required(VERSION 3.16)
project(pripg_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ObservationBatch.msg"
  "msg/ActionBatch.msg"
  "msg/PrivilegedStateBatch.msg"
  "msg/ArenaGeometry.msg"
  "msg/TrainingMetrics.msg"
  "srv/Plan.srv"
  "srv/SimState.srv"
  "srv/PlannerState.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
