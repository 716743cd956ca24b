"""Each user-facing launch file started for real, as `ros2 launch rollflap_ros <file>` starts it.

These need the `launch` and `launch_ros` Python packages, which a ROS 2 distro has and the PyPI wheels do not: on a
plain machine they are skipped (pytest says why). Each test runs the launch file in a child process through
``launch.LaunchService`` (what ``ros2 launch`` calls), checks over DDS that its nodes come up and fly a roll
command, that launch arguments win over the parameter file, and that one Ctrl-C ends everything with status 0 and
no "process has died" or traceback.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time

import pytest

pytest.importorskip("launch", reason="the `launch` package is not installed (there is no PyPI wheel of it); on a "
                                     "ROS 2 distro `colcon test` runs these launch tests")
pytest.importorskip("launch_ros", reason="the `launch_ros` package is not installed (there is no PyPI wheel of it)")

import rclpy  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from rollflap_ros.msg import RollCommand, StrokeResult  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, package_prefix  # noqa: E402
from support import REPO, Collector, spin_until  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LAUNCHER = """
import sys
import launch
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
path, arguments = sys.argv[1], [a.split(":=", 1) for a in sys.argv[2:]]
service = launch.LaunchService()
service.include_launch_description(IncludeLaunchDescription(PythonLaunchDescriptionSource(path),
                                                            launch_arguments=arguments))
sys.exit(service.run())
"""


@pytest.fixture
def launch_file(tmp_path):
    """Start an installed launch file with arguments; Ctrl-C it at the end and check it ended cleanly."""
    started: list[NodeProcess] = []
    script = tmp_path / "launcher.py"
    script.write_text(LAUNCHER)

    def start(name: str, **arguments: str) -> NodeProcess:
        path = package_prefix() / "share" / "rollflap_ros" / "launch" / name
        args = [str(script), str(path), *(f"{k}:={v}" for k, v in arguments.items())]
        process = NodeProcess(args, tmp_path / f"{name}.log", cwd=REPO)
        started.append(process)
        return process

    yield start
    for process in started:
        if process.proc.poll() is None:
            process.proc.send_signal(signal.SIGINT)
            status = process.proc.wait(timeout=30.0)
            output = process.output()
            assert status == 0, output
            assert "has died" not in output and "Traceback" not in output, output


def fly_one(context, namespace: str = "") -> StrokeResult:
    """Publish roll commands in ``namespace`` until one is flown; return its StrokeResult."""
    node = rclpy.create_node("launch_probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    results = Collector()
    node.create_subscription(StrokeResult, f"{namespace}/stroke_result", results, QOS)
    commands = node.create_publisher(RollCommand, f"{namespace}/roll_command", QOS)
    deadline = time.monotonic() + 60.0
    command_id = 0
    while time.monotonic() < deadline:
        command_id += 1
        commands.publish(RollCommand(id=command_id, roll_angle=0.2))
        if spin_until(node, lambda: any(r.command_id == command_id for r in results.messages), timeout=2.0,
                      executor=executor):
            node.destroy_node()
            return next(r for r in results.messages if r.command_id == command_id)
    node.destroy_node()
    raise AssertionError("no roll command was flown")


def parameter(context, node_name: str, name: str):
    node = rclpy.create_node("launch_param_probe", context=context)
    try:
        client = node.create_client(GetParameters, f"{node_name}/get_parameters")
        assert client.wait_for_service(timeout_sec=30.0), node_name
        future = client.call_async(GetParameters.Request(names=[name]))
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        assert spin_until(node, future.done, timeout=20.0, executor=executor)
        return future.result().values[0]
    finally:
        node.destroy_node()


def test_sim_launch_flies_a_command_and_its_time_mode_argument_wins(ros_context, launch_file):
    launched = launch_file("sim.launch.py", time_mode="fast")
    result = fly_one(ros_context)
    assert result.status == "flown", launched.output()
    assert result.flown_roll == pytest.approx(0.2, abs=math.radians(0.05))
    assert parameter(ros_context, "/sim", "time_mode").string_value == "fast"
    assert parameter(ros_context, "/planner", "use_sim_time").bool_value is True


def test_sim_launch_with_record_writes_the_run_to_mcap(ros_context, launch_file, tmp_path):
    from rollflap_ros.recording import read_messages

    out = tmp_path / "run.mcap"
    launched = launch_file("sim.launch.py", record="true", record_file=str(out))
    deadline = time.monotonic() + 60.0  # the recorder is up once it has read the sim's parameters
    while "stored the parameters of /sim" not in launched.output():
        assert time.monotonic() < deadline, launched.output()
        time.sleep(0.1)
    result = fly_one(ros_context)
    launched.proc.send_signal(signal.SIGINT)
    assert launched.proc.wait(timeout=30.0) == 0, launched.output()
    recorded = [m for m in read_messages([out], topics=["/stroke_result"])]
    assert any(m.msg.command_id == result.command_id for m in recorded), launched.output()


def test_sim_launch_in_a_namespace_moves_every_name(ros_context, launch_file):
    launch_file("sim.launch.py", namespace="/rig_a")
    result = fly_one(ros_context, "/rig_a")
    assert result.status == "flown"
    assert parameter(ros_context, "/rig_a/sim", "time_mode").string_value == "realtime"


@pytest.mark.parametrize("backend", ["rig", "maestro", "dynamixel"])
def test_hil_launch_flies_a_command_through_the_driver_and_an_emulated_device(ros_context, launch_file, tmp_path,
                                                                               backend):
    port = str(tmp_path / f"hil-{backend}-tty")
    launched = launch_file("hil.launch.py", backend=backend, port=port)
    result = fly_one(ros_context)
    assert result.status == "flown" and result.servo_model == "hardware", launched.output()
    if backend == "rig":  # the servo-only emulators have no roll encoder
        # The roll came from the emulated rig's encoder through the driver. How exactly a stroke is flown is
        # tests/hil/test_hil_roll.py's question (it flies again a stroke whose stream the host stalled); one stroke
        # here only shows the chain is the right one: the right sign and size.
        assert abs(result.flown_roll - result.predicted_roll) <= 0.25 * abs(result.predicted_roll), result


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v", *os.environ.get("PYTEST_ADDOPTS", "").split()]))
