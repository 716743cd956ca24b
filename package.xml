<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rollflap_ros</name>
  <version>0.1.0</version>
  <description>
    Roll control of a flapping-wing prototype on a single-DOF roll rig: a planner node that turns a requested body
    roll angle into an asymmetric wing down-stroke (quasi-steady blade-element roll model), a simulated rig, and a
    serial hardware driver (Pololu Maestro, Dynamixel Protocol 2.0, rig microcontroller link).
  </description>
  <maintainer email="maintainers@rollflap.invalid">rollflap_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>ament_cmake_python</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>trajectory_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rollflap record and its reader: the mcap Python packages come from pip (PyPI). rosdep's key
       mcap-ros2-support (rosdistro rosdep/python.yaml) is a pip key on every platform and pulls in `mcap` as its own
       dependency; rosdistro has no key for `mcap` alone and no apt key for either (ros-jazzy-mcap-vendor is the C++
       library). On Ubuntu 24.04 (PEP 668) rosdep installs pip keys only when pip may break system packages:
       `PIP_BREAK_SYSTEM_PACKAGES=1 rosdep install ...` or /etc/pip.conf (README, Quickstart on a ROS 2 distro). -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>ament_cmake_pytest</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
