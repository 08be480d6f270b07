# pulsatile_pump_interfaces: the rig's messages and services (rosidl).
# Builds with plain `colcon build` on a ROS 2 Jazzy install, and from the ros-jazzy PyPI wheels
# (the Makefile points CMAKE_PREFIX_PATH/AMENT_PREFIX_PATH at the venv; tools/fix_wheel_cmake.py).
cmake_minimum_required(VERSION 3.16)
project(pulsatile_pump_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/FlowSamples.msg"
  "msg/DutySamples.msg"
  "msg/PeriodStart.msg"
  "msg/DutyTable.msg"
  "msg/PeriodMetrics.msg"
  "msg/ControllerState.msg"
  "srv/Reidentify.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
