"""Planner + driver on a real serial port (+ the rig's URDF when robot_state_publisher is installed).

    ros2 launch rollflap_ros hardware.launch.py port:=/dev/ttyACM0 backend:=rig \
        calibration_file:=/path/to/your/calibration.yaml [baud:=1000000] [namespace:=/rig_a] [record:=true record_file:=run.mcap] [controller:=true]

Use your own calibration file (see README "Hardware setup"); the package's examples are starting points only.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = os.path.join(get_package_share_directory("rollflap_ros"), "launch")
    params = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    return LaunchDescription([
        DeclareLaunchArgument("port", description="serial port of the device, e.g. /dev/ttyACM0"),
        DeclareLaunchArgument("backend", default_value="rig", description="rig | maestro | dynamixel"),
        DeclareLaunchArgument("baud", default_value="115200", description="baud rate [bit/s]"),
        DeclareLaunchArgument("calibration_file", description="per-servo calibration YAML of your prototype"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "rollflap.yaml")),
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "record.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "controller.launch.py")),
                                 launch_arguments={"namespace": namespace, "params_file": LaunchConfiguration("params_file")}.items()),
        Node(package="rollflap_ros", executable="planner_node", name="planner", namespace=namespace,
             parameters=[params], output="screen"),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(os.path.join(share, "driver.launch.py")),
            launch_arguments={name: LaunchConfiguration(name) for name in
                              ("port", "backend", "baud", "calibration_file", "params_file", "namespace")}.items()),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "rig_description.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
    ])
