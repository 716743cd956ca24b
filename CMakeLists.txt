cmake_minimum_required(VERSION 3.16)
project(rollflap_ros NONE)
# C and C++ are needed by the interface generators (typesupport libraries), not by the Python package.
enable_language(C CXX)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter)

# The interface files live in msg_defs/{msg,srv,action}; the folder right above each file gives its kind,
# so they are still exposed as rollflap_ros/msg/X and rollflap_ros/srv/Y.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg_defs/msg/RollCommand.msg"
  "msg_defs/msg/DownstrokeProfile.msg"
  "msg_defs/msg/RollState.msg"
  "msg_defs/msg/StrokeResult.msg"
  "msg_defs/srv/PlanRoll.srv"
  "msg_defs/action/FlyRoll.action"
  DEPENDENCIES std_msgs trajectory_msgs action_msgs
)

# rosidl already installs a Python package named ${PROJECT_NAME} (the generated msg/srv code), so
# ament_python_install_package() would clash with it; the package's own modules go into the same folder.
install(DIRECTORY ${PROJECT_NAME}/
  DESTINATION ${PYTHON_INSTALL_DIR}/${PROJECT_NAME}
  PATTERN "__pycache__" EXCLUDE
  PATTERN "*.pyc" EXCLUDE
)

# Node executables where `ros2 run rollflap_ros <node>` looks for them, and the `rollflap` command.
set(ROLLFLAP_NODES planner_node sim_node driver_node controller_node)
foreach(node ${ROLLFLAP_NODES})
  set(ROLLFLAP_ENTRY_MODULE "${PROJECT_NAME}.${node}")
  configure_file(cmake/entry_point.py.in ${CMAKE_CURRENT_BINARY_DIR}/entry/${node} @ONLY)
  install(PROGRAMS ${CMAKE_CURRENT_BINARY_DIR}/entry/${node} DESTINATION lib/${PROJECT_NAME})
endforeach()
set(ROLLFLAP_ENTRY_MODULE "${PROJECT_NAME}.cli")
configure_file(cmake/entry_point.py.in ${CMAKE_CURRENT_BINARY_DIR}/entry/rollflap @ONLY)
install(PROGRAMS ${CMAKE_CURRENT_BINARY_DIR}/entry/rollflap DESTINATION bin)

# Launch files, parameter files, calibration files and the URDF of the rig.
install(DIRECTORY launch_scripts/
  DESTINATION share/${PROJECT_NAME}/launch
  PATTERN "__pycache__" EXCLUDE
)

# `colcon test`: the whole pytest suite, run from the source tree against the installed package (the tests find the
# executables through the ament index, as `ros2 run` does). Each DDS test claims a ROS_DOMAIN_ID of its own and keeps
# discovery on loopback.
if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(rollflap_ros_pytest tests
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
    ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    TIMEOUT 1800
  )
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
