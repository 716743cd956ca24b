"""robot_state_publisher with the rig's URDF (body_roll, right_wing_flap, left_wing_flap), so RViz shows the rig.

    ros2 launch rollflap_ros rig_description.launch.py [namespace:=/rig_a]

Included by sim.launch.py, hil.launch.py and hardware.launch.py. It reads ``joint_states`` in the given namespace
and prefixes the URDF's frames with the namespace (``rig_a/base_link``, ...), so two rigs can share one TF tree.
When robot_state_publisher is not installed (it is not among the ROS 2 wheels on PyPI) it logs that and starts
nothing else.
"""
import os

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _robot_state_publisher(context):
    try:
        get_package_share_directory("robot_state_publisher")
    except PackageNotFoundError:
        return [LogInfo(msg="rig_description: robot_state_publisher is not installed, so no /robot_description "
                            "and no TF of the rig (install ros-<distro>-robot-state-publisher for RViz)")]
    namespace = LaunchConfiguration("namespace").perform(context).strip("/")
    urdf_path = os.path.join(get_package_share_directory("rollflap_ros"), "launch", "rollflap_rig.urdf")
    with open(urdf_path) as urdf:
        description = urdf.read()
    return [Node(package="robot_state_publisher", executable="robot_state_publisher", namespace=namespace,
                 parameters=[{"robot_description": description,
                              "frame_prefix": f"{namespace}/" if namespace else ""}],
                 output="screen")]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of the rig, e.g. /rig_a"),
        OpaqueFunction(function=_robot_state_publisher),
    ])
