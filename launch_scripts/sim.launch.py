"""Planner + simulated rig, and the rig's URDF on robot_description when robot_state_publisher is installed.

    ros2 launch rollflap_ros sim.launch.py [params_file:=<yaml>] [time_mode:=realtime|fast] [namespace:=/rig_a] [record:=true record_file:=run.mcap]

Launch arguments win over the parameter file: they are passed after it, and the file names no node.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, IncludeLaunchDescription
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import EqualsSubstitution, FindExecutable, LaunchConfiguration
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
        DeclareLaunchArgument("record", default_value="false", choices=["true", "false"],
                              description="record the rig's topics and its nodes' parameters (rollflap record)"),
        DeclareLaunchArgument("record_file", default_value="rollflap_run.mcap",
                              description="MCAP file to record to (relative to where ros2 launch runs; must not exist)"),
        # ros2 launch sends SIGINT on Ctrl-C and SIGTERM sigterm_timeout later; the recorder writes out in < 3 s.
        ExecuteProcess(cmd=[FindExecutable(name="rollflap"), "record", "--out", LaunchConfiguration("record_file"),
                            "--namespace", namespace],
                       condition=IfCondition(LaunchConfiguration("record")), name="rollflap_record", output="screen",
                       sigterm_timeout="10"),
        # In fast mode the sim publishes /clock and the planner stamps its answers with that time.
        Node(package="rollflap_ros", executable="planner_node", name="planner", namespace=namespace,
             parameters=[params, {"use_sim_time": EqualsSubstitution(time_mode, "fast")}], output="screen"),
        Node(package="rollflap_ros", executable="sim_node", name="sim", namespace=namespace,
             parameters=[params, {"time_mode": time_mode}], output="screen"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "rig_description.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
    ])
