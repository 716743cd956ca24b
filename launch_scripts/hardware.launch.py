"""Planner + driver on a real serial port (+ the rig's URDF when robot_state_publisher is installed).

    ros2 launch rollflap_ros hardware.launch.py port:=/dev/ttyACM0 backend:=rig \
        calibration_file:=/path/to/your/calibration.yaml [baud:=1000000] [namespace:=/rig_a] [autostart:=false] \
        [record:=true [record_file:=run.mcap]] [controller:=true]

Use your own calibration file (see README "Hardware setup"); the package's examples are starting points only. The
planner plans within the wing speed limit the driver enforces: its ``max_wing_speed`` is the calibration file's
``max_speed`` (the smaller of the two servos'), whatever the parameter file says.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _planner(context):
    # The one source of the speed limit: the calibration file the driver loads, read by the same loader.
    from rollflap_ros.hardware.calibration import load_calibration

    calibration = load_calibration(LaunchConfiguration("calibration_file").perform(context))
    max_speed = min(joint.max_speed for joint in calibration.joints)
    return [Node(package="rollflap_ros", executable="planner_node", name="planner",
                 namespace=LaunchConfiguration("namespace"),
                 parameters=[LaunchConfiguration("params_file"), {"max_wing_speed": float(max_speed)}],
                 output="screen")]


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
        DeclareLaunchArgument("autostart", default_value="true", choices=["true", "false"],
                              description="configure and activate the driver once at launch (false: leave it "
                                          "unconfigured, for ros2 lifecycle set)"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "record.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "controller.launch.py")),
                                 launch_arguments={"namespace": namespace, "params_file": params}.items()),
        OpaqueFunction(function=_planner),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(os.path.join(share, "driver.launch.py")),
            launch_arguments={name: LaunchConfiguration(name) for name in
                              ("port", "backend", "baud", "calibration_file", "params_file", "namespace",
                               "autostart")}.items()),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "rig_description.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
    ])
