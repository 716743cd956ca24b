"""The recorder of a rig's launch (included by sim, hil and hardware launch files; on its own beside a running rig).

    ros2 launch rollflap_ros record.launch.py record:=true [record_file:=run.mcap] [namespace:=/rig_a]

With ``record:=true`` it runs ``rollflap record`` on the rig's topics in ``namespace``, with its nodes' parameters;
with ``record:=false`` (the default) it does nothing.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import FindExecutable, LaunchConfiguration


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        DeclareLaunchArgument("record", default_value="false", choices=["true", "false"],
                              description="record the rig's topics and its nodes' parameters (rollflap record)"),
        DeclareLaunchArgument("record_file", default_value="rollflap_run.mcap",
                              description="MCAP file to record to (relative to where ros2 launch runs; must not exist)"),
        # ros2 launch sends SIGINT on Ctrl-C and SIGTERM sigterm_timeout later; the recorder writes out in < 3 s.
        ExecuteProcess(cmd=[FindExecutable(name="rollflap"), "record", "--out", LaunchConfiguration("record_file"),
                            "--namespace", LaunchConfiguration("namespace")],
                       condition=IfCondition(LaunchConfiguration("record")), name="rollflap_record", output="screen",
                       sigterm_timeout="10"),
    ])
