"""The driver lifecycle node, configured and activated once by the launch system (included by hil/hardware launches).

    ros2 launch rollflap_ros driver.launch.py port:=/dev/ttyACM0 backend:=rig calibration_file:=<yaml> \
        [namespace:=/rig_a] [autostart:=false]

With ``autostart:=true`` (the default) the launch configures the driver once, at start, and activates it when that
configure succeeds; nothing else: after a later ``ros2 lifecycle set /driver cleanup`` and ``configure`` the driver
stays ``inactive`` until you activate it. With ``autostart:=false`` the launch leaves the driver ``unconfigured``
(as nav2's lifecycle manager with ``autostart`` false): configure and activate it yourself.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.conditions import IfCondition
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition


def generate_launch_description():
    share = os.path.join(get_package_share_directory("rollflap_ros"), "launch")
    autostart = IfCondition(LaunchConfiguration("autostart"))
    driver = LifecycleNode(
        package="rollflap_ros", executable="driver_node", name="driver", namespace=LaunchConfiguration("namespace"),
        output="screen",
        parameters=[LaunchConfiguration("params_file"), {
            "port": LaunchConfiguration("port"),
            "backend": LaunchConfiguration("backend"),
            "baud": LaunchConfiguration("baud"),
            "calibration_file": LaunchConfiguration("calibration_file"),
        }])

    def change(transition_id):
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(driver), transition_id=transition_id))

    def activate_if_configured(context):
        # The end of the launch's own configure (the first configuring -> anything): activate only if it reached
        # inactive. A failed configure is the operator's to fix; the launch activates nothing later.
        if context.locals.event.goal_state == "inactive":
            return [change(Transition.TRANSITION_ACTIVATE)]
        return [LogInfo(msg=f"driver: configure ended in {context.locals.event.goal_state}, so the launch does not "
                            f"activate it (fix the cause, then `ros2 lifecycle set <driver> configure` and "
                            f"`activate`)")]

    # handle_once: the handler is gone after the first configure ends, so a later cleanup + configure (what the
    # driver's refusal to change stream_rate while configured asks for) leaves the driver inactive.
    activate_after_the_first_configure = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=driver, start_state="configuring", handle_once=True,
        entities=[OpaqueFunction(function=activate_if_configured)]), condition=autostart)
    return LaunchDescription([
        DeclareLaunchArgument("port", description="serial port of the device"),
        DeclareLaunchArgument("backend", default_value="rig", description="rig | maestro | dynamixel"),
        DeclareLaunchArgument("baud", default_value="115200", description="baud rate [bit/s]"),
        DeclareLaunchArgument("calibration_file", description="per-servo calibration YAML"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "rollflap.yaml")),
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        DeclareLaunchArgument("autostart", default_value="true", choices=["true", "false"],
                              description="configure and activate the driver once at launch (false: leave it "
                                          "unconfigured, for ros2 lifecycle set)"),
        activate_after_the_first_configure,
        driver,
        EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(driver),
                                    transition_id=Transition.TRANSITION_CONFIGURE), condition=autostart),
    ])
