"""The closed-loop roll controller of a rig's launch (included by sim, hil and hardware launch files).

    ros2 launch rollflap_ros controller.launch.py controller:=true [namespace:=/rig_a] [params_file:=<yaml>]

With ``controller:=true`` it starts ``controller_node`` (node name ``roll_controller``, serving the FlyRoll action
``fly_roll``) in ``namespace``; with ``controller:=false`` (the default) nothing. The controller needs a continuous
rig: the driver always is, the sim with ``trial_from_rest`` false (its default).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = os.path.join(get_package_share_directory("rollflap_ros"), "launch")
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "rollflap.yaml"),
                              description="parameter file (its model parameters are the controller's start estimates)"),
        DeclareLaunchArgument("controller", default_value="false", choices=["true", "false"],
                              description="start roll_controller (the FlyRoll action server)"),
        Node(package="rollflap_ros", executable="controller_node", name="roll_controller",
             namespace=LaunchConfiguration("namespace"), parameters=[LaunchConfiguration("params_file")],
             condition=IfCondition(LaunchConfiguration("controller")), output="screen"),
    ])
