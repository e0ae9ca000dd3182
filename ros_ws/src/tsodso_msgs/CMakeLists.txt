cmake_minimum_required(VERSION 3.16)
project(tsodso_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/DayAheadSchedule.msg"
  "msg/GridState.msg"
  "msg/EvDispatch.msg"
  "msg/PolicyParameters.msg"
  "msg/LapgReport.msg"
  "msg/ReserveOffer.msg"
  "msg/RunAnnouncement.msg"
  "srv/SolveDayAhead.srv"
  "srv/SimulateContingency.srv"
  "srv/LoadPolicy.srv"
  "srv/UploadInnovation.srv"
  "srv/RunDay.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
