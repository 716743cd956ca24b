"""The driver lifecycle node, configured and activated by the launch system (included by hil/hardware launches).

    ros2 launch rollflap_ros driver.launch.py port:=/dev/ttyACM0 backend:=rig calibration_file:=<yaml> [namespace:=/rig_a]
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition


def generate_launch_description():
    share = os.path.join(get_package_share_directory("rollflap_ros"), "launch")
    driver = LifecycleNode(
        package="rollflap_ros", executable="driver_node", name="driver", namespace=LaunchConfiguration("namespace"), output="screen",
        parameters=[LaunchConfiguration("params_file"), {
            "port": LaunchConfiguration("port"),
            "backend": LaunchConfiguration("backend"),
            "baud": LaunchConfiguration("baud"),
            "calibration_file": LaunchConfiguration("calibration_file"),
        }])
    configure = EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(driver),
                                            transition_id=Transition.TRANSITION_CONFIGURE))
    # Only configuring -> inactive: a later manual deactivate (active -> inactive) must stay deactivated.
    activate_when_configured = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=driver, start_state="configuring", goal_state="inactive",
        entities=[EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(driver),
                                              transition_id=Transition.TRANSITION_ACTIVATE))]))
    return LaunchDescription([
        DeclareLaunchArgument("port", description="serial port of the device"),
        DeclareLaunchArgument("backend", default_value="rig", description="rig | maestro | dynamixel"),
        DeclareLaunchArgument("baud", default_value="115200", description="baud rate [bit/s]"),
        DeclareLaunchArgument("calibration_file", description="per-servo calibration YAML"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "rollflap.yaml")),
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        activate_when_configured,
        driver,
        configure,
    ])
