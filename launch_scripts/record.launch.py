"""The recorder of a rig's launch (included by sim, hil and hardware launch files; on its own beside a running rig).

    ros2 launch rollflap_ros record.launch.py record:=true [record_file:=run.mcap] [namespace:=/rig_a]

With ``record:=true`` it runs ``rollflap record`` on the rig's topics in ``namespace``, with its nodes' parameters;
with ``record:=false`` (the default) it does nothing. Without ``record_file`` each run writes a new file in the
folder ``ros2 launch`` runs in, named after the date and time (``rollflap_YYYY_MM_DD-HH_MM_SS.mcap``, as ``ros2 bag
record`` names a bag); a ``record_file`` that exists is refused (the recorder never overwrites). A recorder that
fails (ends with a non-zero status: the file exists or cannot be written) ends the whole launch, saying why: a run
asked to be recorded never goes on unrecorded.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, ExecuteProcess, GroupAction, LogInfo, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import EqualsSubstitution, FindExecutable, LaunchConfiguration, NotEqualsSubstitution


def _end_the_launch_if_it_failed(event, context):  # noqa: ARG001 - OnProcessExit's on_exit signature
    if event.returncode == 0:
        return None
    reason = (f"the recorder failed (rollflap record exited with status {event.returncode}; its message is above), "
              f"so this run is not being recorded: ending the launch")
    return [LogInfo(msg=f"[record] {reason}"), EmitEvent(event=Shutdown(reason=reason))]


def generate_launch_description():
    record_file = LaunchConfiguration("record_file")
    command = [FindExecutable(name="rollflap"), "record", "--namespace", LaunchConfiguration("namespace")]
    # ros2 launch sends SIGINT on Ctrl-C and SIGTERM sigterm_timeout later; the recorder writes out in < 3 s.
    recorders = [
        ExecuteProcess(cmd=command + ["--out", record_file],
                       condition=IfCondition(NotEqualsSubstitution(record_file, "")),
                       name="rollflap_record", output="screen", sigterm_timeout="10"),
        # No file named: `rollflap record` names a new one after the date and time.
        ExecuteProcess(cmd=command, condition=IfCondition(EqualsSubstitution(record_file, "")),
                       name="rollflap_record", output="screen", sigterm_timeout="10"),
    ]
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        DeclareLaunchArgument("record", default_value="false", choices=["true", "false"],
                              description="record the rig's topics and its nodes' parameters (rollflap record)"),
        DeclareLaunchArgument("record_file", default_value="",
                              description="MCAP file to record to (relative to where ros2 launch runs; must not "
                                          "exist); empty: a new rollflap_YYYY_MM_DD-HH_MM_SS.mcap there"),
        *(RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=_end_the_launch_if_it_failed))
          for recorder in recorders),
        GroupAction(recorders, condition=IfCondition(LaunchConfiguration("record"))),
    ])
