"""Planner + simulated rig, and the rig's URDF on robot_description when robot_state_publisher is installed.

    ros2 launch rollflap_ros sim.launch.py [params_file:=<yaml>] [time_mode:=realtime|fast] [namespace:=/rig_a] [record:=true record_file:=run.mcap] [controller:=true] [trial_from_rest:=true]

The sim is continuous, as a real rig is (``trial_from_rest`` false); ``trial_from_rest:=true`` makes every stroke a
trial from rest, as the paper's trials. ``controller:=true`` also starts roll_controller (the FlyRoll action), which
needs the continuous sim.

Launch arguments win over the parameter file: they are passed after it, and the file names no node.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import EqualsSubstitution, LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = os.path.join(get_package_share_directory("rollflap_ros"), "launch")
    params = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    time_mode = LaunchConfiguration("time_mode")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "rollflap.yaml"),
                              description="parameter file of the planner and the sim"),
        DeclareLaunchArgument("time_mode", default_value="realtime", choices=["realtime", "fast"],
                              description="realtime | fast (the sim publishes /clock; the planner uses it)"),
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        DeclareLaunchArgument("controller", default_value="false", choices=["true", "false"],
                              description="start roll_controller (FlyRoll); it needs trial_from_rest false"),
        DeclareLaunchArgument("trial_from_rest", default_value="false", choices=["true", "false"],
                              description="false: continuous, as a real rig; true: every stroke a trial from rest"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "record.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "controller.launch.py")),
                                 launch_arguments={"namespace": namespace, "params_file": params}.items()),
        # In fast mode the sim publishes /clock and the planner stamps its answers with that time.
        Node(package="rollflap_ros", executable="planner_node", name="planner", namespace=namespace,
             parameters=[params, {"use_sim_time": EqualsSubstitution(time_mode, "fast")}], output="screen"),
        Node(package="rollflap_ros", executable="sim_node", name="sim", namespace=namespace,
             parameters=[params, {"time_mode": time_mode,
                                  "trial_from_rest": LaunchConfiguration("trial_from_rest")}],
             output="screen"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "rig_description.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
    ])
