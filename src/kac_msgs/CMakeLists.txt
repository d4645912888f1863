cmake_minimum_required(VERSION 3.16)
project(kac_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TunnelState.msg"
  "msg/JetFanCommand.msg"
  "msg/CrawlerState.msg"
  "msg/MotorCommand.msg"
  "msg/LearnerStatus.msg"
  "msg/GymState.msg"
  "msg/GymCommand.msg"
  "srv/ResetEpisode.srv"
  "srv/SaveState.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
