cmake_minimum_required(VERSION 3.16)
project(pack_interfaces)

# A plain rosidl interface package: `colcon build` in a Jazzy workspace builds it as is.
# (scripts/setup.sh builds it from the PyPI wheels with the same file.)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SceneItem.msg"
  "msg/SceneState.msg"
  "msg/PlacementCandidate.msg"
  "msg/PlacementResult.msg"
  "msg/AffordancePrediction.msg"
  "msg/PackedItem.msg"
  "msg/OrderResult.msg"
  "srv/Present.srv"
  "srv/Place.srv"
  "srv/Reset.srv"
  "action/PackOrder.action"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
