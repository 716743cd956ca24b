"""Hardware in the loop without hardware: planner + driver against an emulated device on a pty.

    ros2 launch rollflap_ros hil.launch.py [backend:=rig|maestro|dynamixel] [namespace:=/rig_a] [autostart:=false] \
        [record:=true [record_file:=run.mcap]] [controller:=true]

The launch file starts `rollflap emulate --backend <backend> --port <port>` (the emulated rig runs the same roll
model as the sim), then the driver on that port with the package's example calibration for the backend. The
planner plans within that calibration's speed limit (its ``max_speed`` as the planner's ``max_wing_speed``): 60
rad/s for the rig, 8 for maestro, 5 for dynamixel, so the slow servo backends need longer strokes
(``stroke_duration:=1.0``) for a roll the planner can reach.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, ExecuteProcess, IncludeLaunchDescription, OpaqueFunction,
                            RegisterEventHandler)
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessIO
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import EqualsSubstitution, FindExecutable, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node

MODEL_ARGUMENTS = {"c_star": "1.0", "i_star": "0.0", "u_star": "0.0", "stroke_duration": "0.1"}


def _calibration_file(share):
    # calibration/<backend>.yaml: a list of substitutions is concatenated (Jazzy's PathJoinSubstitution takes no
    # nested lists).
    return [PathJoinSubstitution([share, "calibration", LaunchConfiguration("backend")]), ".yaml"]


def _planner(context, share, model):
    # The planner plans within the speed limit the driver enforces: the max_speed of the calibration file the
    # driver loads, read by the same loader.
    from rollflap_ros.hardware.calibration import load_calibration

    backend = LaunchConfiguration("backend").perform(context)
    calibration = load_calibration(os.path.join(share, "calibration", f"{backend}.yaml"))
    max_speed = min(joint.max_speed for joint in calibration.joints)
    return [Node(package="rollflap_ros", executable="planner_node", name="planner",
                 namespace=LaunchConfiguration("namespace"),
                 parameters=[LaunchConfiguration("params_file"), model, {"max_wing_speed": float(max_speed)}],
                 output="screen")]


def generate_launch_description():
    share = os.path.join(get_package_share_directory("rollflap_ros"), "launch")
    params = LaunchConfiguration("params_file")
    backend = LaunchConfiguration("backend")
    port = LaunchConfiguration("port")
    namespace = LaunchConfiguration("namespace")
    # The emulated rig runs the roll model: it must fly the model the planner plans with, so both get the same
    # values. The servo-only emulators (maestro, dynamixel) take no model.
    model = {name: LaunchConfiguration(name) for name in MODEL_ARGUMENTS}
    emulate = [FindExecutable(name="rollflap"), "emulate", "--backend", backend, "--", "--port", port]
    is_rig = EqualsSubstitution(backend, "rig")
    emulators = [
        ExecuteProcess(cmd=emulate + ["--c-star", model["c_star"], "--i-star", model["i_star"],
                                      "--u-star", model["u_star"], "--stroke-duration", model["stroke_duration"]],
                       output="screen", condition=IfCondition(is_rig)),
        ExecuteProcess(cmd=emulate, output="screen", condition=UnlessCondition(is_rig)),
    ]
    driver = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(share, "driver.launch.py")),
        launch_arguments={
            "port": port, "backend": backend, "baud": "1000000", "params_file": params, "namespace": namespace,
            "calibration_file": _calibration_file(share), "autostart": LaunchConfiguration("autostart"),
        }.items())
    started = []

    def when_serving(event):
        if not started and b"serving on" in event.text:
            started.append(driver)
            return [driver]
        return None

    return LaunchDescription([
        DeclareLaunchArgument("backend", default_value="rig", choices=["rig", "maestro", "dynamixel"],
                              description="rig | maestro | dynamixel"),
        DeclareLaunchArgument("port", default_value="/tmp/rollflap_ros-hil-tty",
                              description="path of the emulator's pty symlink"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "rollflap.yaml")),
        DeclareLaunchArgument("namespace", default_value="", description="ROS namespace of this rig, e.g. /rig_a"),
        DeclareLaunchArgument("autostart", default_value="true", choices=["true", "false"],
                              description="configure and activate the driver once it starts (false: leave it "
                                          "unconfigured, for ros2 lifecycle set)"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "record.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "controller.launch.py")),
                                 launch_arguments={"namespace": namespace, "params_file": params}.items()),
        *(DeclareLaunchArgument(name, default_value=default,
                                description=f"model parameter {name} of the planner and the emulated rig")
          for name, default in MODEL_ARGUMENTS.items()),
        *emulators,
        OpaqueFunction(function=_planner, args=[share, model]),
        # The driver starts once the emulator says its pty is there (however long a loaded machine takes).
        *(RegisterEventHandler(OnProcessIO(target_action=emulator, on_stdout=when_serving)) for emulator in emulators),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(os.path.join(share, "rig_description.launch.py")),
                                 launch_arguments={"namespace": namespace}.items()),
    ])
