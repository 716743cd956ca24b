"""Each user-facing launch file started for real, as `ros2 launch rollflap_ros <file>` starts it.

These need the `launch` and `launch_ros` Python packages, which a ROS 2 distro has and the PyPI wheels do not: on a
plain machine they are skipped (pytest says why). Each test runs the launch file in a child process through
``launch.LaunchService`` (what ``ros2 launch`` calls), checks over DDS that its nodes come up and fly a roll
command, that launch arguments win over the parameter file, and that one Ctrl-C ends everything with status 0 and
no "process has died" or traceback; that the driver is activated once, at launch, and not after a later configure
(``autostart``); that the planner plans within the calibration's speed limit; that a recording gets a new name each
run and a failing recorder ends the launch; and that launch reads each file's arguments as the static test does.
"""
from __future__ import annotations

import importlib.util
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("launch", reason="the `launch` package is not installed (there is no PyPI wheel of it); on a "
                                     "ROS 2 distro `colcon test` runs these launch tests")
pytest.importorskip("launch_ros", reason="the `launch_ros` package is not installed (there is no PyPI wheel of it)")

import rclpy  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from rollflap_ros.msg import RollCommand, StrokeResult  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, package_prefix  # noqa: E402
from support import REPO, Collector, spin_until, wait_for_match  # noqa: E402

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

    def start(name: str, _cwd: Path = REPO, **arguments: str) -> NodeProcess:
        path = package_prefix() / "share" / "rollflap_ros" / "launch" / name
        args = [str(script), str(path), *(f"{k}:={v}" for k, v in arguments.items())]
        process = NodeProcess(args, tmp_path / f"{name}-{len(started)}.log", cwd=_cwd)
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


def fly_one(context, namespace: str = "", stroke_duration: float = 0.0) -> StrokeResult:
    """Publish roll commands in ``namespace`` until one is answered with a result; return its StrokeResult.

    Once its publisher has matched the planner, a command is sent every 2 s until any of them is flown: the planner's
    first answers may go out before its profile writer matched the rig's reader (not visible from here) or before the
    launch activated the driver (refused), and a 1 s stroke queued behind another takes longer than 2 s to answer, so
    the first one flown counts."""
    node = rclpy.create_node("launch_probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    results = Collector()
    node.create_subscription(StrokeResult, f"{namespace}/stroke_result", results, QOS)
    commands = node.create_publisher(RollCommand, f"{namespace}/roll_command", QOS)
    try:
        assert wait_for_match(node, commands, subscriber=f"{namespace}/planner", timeout=60.0), "no planner"
        deadline = time.monotonic() + 60.0
        sent: set[int] = set()

        def flown(result) -> bool:  # a command sent before the launch activated the driver is refused: the next one
            return result.command_id in sent and result.status == "flown"
        while time.monotonic() < deadline:
            sent.add(len(sent) + 1)
            commands.publish(RollCommand(id=len(sent), roll_angle=0.2, stroke_duration=stroke_duration))
            if spin_until(node, lambda: any(flown(r) for r in results.messages), timeout=2.0, executor=executor):
                return next(r for r in results.messages if flown(r))
        raise AssertionError(f"no roll command was flown: {[(r.command_id, r.status, r.reason) for r in results.messages]}")
    finally:
        executor.remove_node(node)
        node.destroy_node()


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
    # Trials from rest, so that the flown roll is the prediction's to 0.05 deg whichever command fly_one's is: in the
    # continuous default, a command flown before it (its result lost to discovery) leaves the wings at its end pose,
    # and their way back rolls the body (0.1934 rad flown for 0.2 in such a run).
    launched = launch_file("sim.launch.py", time_mode="fast", trial_from_rest="true")
    result = fly_one(ros_context)
    assert result.status == "flown", launched.output()
    assert result.flown_roll == pytest.approx(0.2, abs=math.radians(0.05))
    assert parameter(ros_context, "/sim", "time_mode").string_value == "fast"
    assert parameter(ros_context, "/sim", "trial_from_rest").bool_value is True
    assert parameter(ros_context, "/planner", "use_sim_time").bool_value is True


def test_sim_launch_runs_the_sim_continuous_by_default(ros_context, launch_file):
    launch_file("sim.launch.py", time_mode="fast")
    assert parameter(ros_context, "/sim", "trial_from_rest").bool_value is False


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


# The example calibrations' max_speed [rad/s], which the planner must plan within (calibration/<backend>.yaml).
MAX_SPEED = {"rig": 60.0, "maestro": 8.0, "dynamixel": 5.0}


@pytest.mark.parametrize("backend", ["rig", "maestro", "dynamixel"])
def test_hil_launch_flies_a_command_through_the_driver_and_an_emulated_device(ros_context, launch_file, tmp_path,
                                                                               backend):
    port = str(tmp_path / f"hil-{backend}-tty")
    # The slow servos reach no roll in the default 0.1 s stroke within their speed limit.
    durations = {} if backend == "rig" else {"stroke_duration": "1.0"}
    launched = launch_file("hil.launch.py", backend=backend, port=port, **durations)
    result = fly_one(ros_context)
    assert result.status == "flown" and result.servo_model == "hardware", launched.output()
    # Planned within the speed limit the driver enforces, so the driver rate-limited nothing.
    assert parameter(ros_context, "/planner", "max_wing_speed").double_value == MAX_SPEED[backend]
    assert result.setpoints_rate_limited == 0, result
    if backend == "rig":  # the servo-only emulators have no roll encoder
        # The roll came from the emulated rig's encoder through the driver. How exactly a stroke is flown is
        # tests/hil/test_hil_roll.py's question (it flies again a stroke whose stream the host stalled); one stroke
        # here only shows the chain is the right one: the right sign and size.
        assert abs(result.flown_roll - result.predicted_roll) <= 0.25 * abs(result.predicted_roll), result


@pytest.mark.parametrize("backend", ["maestro", "dynamixel"])
def test_hil_launch_servo_backend_default_stroke_is_refused_not_rate_limited(ros_context, launch_file, tmp_path,
                                                                             backend):
    launched = launch_file("hil.launch.py", backend=backend, port=str(tmp_path / f"hil-{backend}-tty"))
    node = rclpy.create_node("launch_plan_probe", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    answers = Collector()
    from rollflap_ros.msg import DownstrokeProfile

    node.create_subscription(DownstrokeProfile, "/downstroke_profile", answers, QOS)
    commands = node.create_publisher(RollCommand, "/roll_command", QOS)
    try:
        assert spin_until(node, lambda: (commands.publish(RollCommand(id=7, roll_angle=0.2)) or
                                         any(a.command_id == 7 for a in answers.messages)),
                          timeout=60.0, executor=executor), launched.output()
        answer = next(a for a in answers.messages if a.command_id == 7)
        assert not answer.feasible and "max_wing_speed" in answer.reason, answer
    finally:
        node.destroy_node()
    # Ended only once the launch has had its answer from the driver (launch_ros 0.26's LifecycleNode raises when
    # the launch ends while it still waits for the driver's change_state service).
    driver = Lifecycle(ros_context, "/driver")
    try:
        assert driver.wait_for("active"), launched.output()
    finally:
        driver.close()


def emulator(tmp_path: Path, backend: str) -> tuple[subprocess.Popen, str]:
    """`rollflap emulate --backend B` on a pty link in tmp_path (what hil.launch.py starts), for the driver's and
    the hardware launch files; the caller ends it with SIGINT."""
    port = str(tmp_path / f"{backend}-tty")
    log = tmp_path / f"emulate-{backend}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([str(package_prefix() / "bin" / "rollflap"), "emulate", "--backend", backend, "--",
                                 "--port", port], stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60.0
    while "serving on" not in log.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.1)
    return proc, port


@pytest.fixture
def emulated(tmp_path):
    started = []

    def start(backend: str) -> str:
        proc, port = emulator(tmp_path, backend)
        started.append(proc)
        return port

    yield start
    for proc in started:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20.0) == 0


class Lifecycle:
    """``ros2 lifecycle get/set`` of one node from the test."""

    def __init__(self, context, node_name: str) -> None:
        self.node = rclpy.create_node("launch_lifecycle_probe", context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.get_client = self.node.create_client(GetState, f"{node_name}/get_state")
        self.set_client = self.node.create_client(ChangeState, f"{node_name}/change_state")
        assert self.get_client.wait_for_service(timeout_sec=60.0), node_name

    def _call(self, client, request):
        future = client.call_async(request)
        assert spin_until(self.node, future.done, timeout=30.0, executor=self.executor)
        return future.result()

    def get(self) -> str:
        return self._call(self.get_client, GetState.Request()).current_state.label

    def set(self, transition_id: int) -> bool:
        return self._call(self.set_client, ChangeState.Request(transition=Transition(id=transition_id))).success

    def wait_for(self, label: str, timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.get() == label:
                return True
            time.sleep(0.2)
        return False

    def close(self) -> None:
        self.node.destroy_node()


def test_driver_launch_activates_once_at_launch_and_not_after_a_later_configure(ros_context, launch_file, emulated):
    port = emulated("rig")
    calibration = package_prefix() / "share" / "rollflap_ros" / "launch" / "calibration" / "rig.yaml"
    launched = launch_file("driver.launch.py", port=port, backend="rig", baud="1000000",
                           calibration_file=str(calibration))
    driver = Lifecycle(ros_context, "/driver")
    try:
        assert driver.wait_for("active"), launched.output()
        # What the driver's refusal to change stream_rate while configured asks for: cleanup, then configure.
        for transition in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP,
                           Transition.TRANSITION_CONFIGURE):
            assert driver.set(transition), (transition, launched.output())
        time.sleep(3.0)  # an activate from the launch would have come by now
        assert driver.get() == "inactive", launched.output()
        assert driver.set(Transition.TRANSITION_ACTIVATE), launched.output()  # the operator's word
        assert driver.get() == "active"
    finally:
        driver.close()


def test_driver_launch_with_autostart_false_leaves_the_driver_unconfigured(ros_context, launch_file, emulated):
    port = emulated("rig")
    calibration = package_prefix() / "share" / "rollflap_ros" / "launch" / "calibration" / "rig.yaml"
    launched = launch_file("driver.launch.py", port=port, backend="rig", baud="1000000",
                           calibration_file=str(calibration), autostart="false")
    driver = Lifecycle(ros_context, "/driver")
    try:
        time.sleep(3.0)
        assert driver.get() == "unconfigured", launched.output()
        assert driver.set(Transition.TRANSITION_CONFIGURE), launched.output()
        time.sleep(3.0)
        assert driver.get() == "inactive", launched.output()
    finally:
        driver.close()


def test_hardware_launch_gives_the_planner_the_calibrations_speed_limit(ros_context, launch_file, emulated):
    port = emulated("maestro")
    calibration = package_prefix() / "share" / "rollflap_ros" / "launch" / "calibration" / "maestro.yaml"
    launched = launch_file("hardware.launch.py", port=port, backend="maestro", baud="1000000",
                           calibration_file=str(calibration))
    assert parameter(ros_context, "/planner", "max_wing_speed").double_value == 8.0, launched.output()
    result = fly_one(ros_context, stroke_duration=1.0)
    assert result.status == "flown" and result.setpoints_rate_limited == 0, (result, launched.output())


def test_record_without_a_file_name_records_every_run_to_a_new_file(ros_context, launch_file, tmp_path):
    folder = tmp_path / "runs"
    folder.mkdir()
    for run in range(2):
        launched = launch_file("sim.launch.py", _cwd=folder, record="true")
        deadline = time.monotonic() + 60.0
        while "stored the parameters of /sim" not in launched.output():
            assert time.monotonic() < deadline and launched.proc.poll() is None, launched.output()
            time.sleep(0.1)
        launched.proc.send_signal(signal.SIGINT)
        assert launched.proc.wait(timeout=30.0) == 0, launched.output()
        assert "has died" not in launched.output(), launched.output()
    names = sorted(p.name for p in folder.iterdir())
    assert len(names) == 2 and all(n.startswith("rollflap_") and n.endswith(".mcap") for n in names), names


def test_a_recorder_that_fails_ends_the_launch_and_says_why(ros_context, launch_file, tmp_path):
    existing = tmp_path / "taken.mcap"
    existing.write_bytes(b"an earlier run")
    launched = launch_file("sim.launch.py", record="true", record_file=str(existing))
    assert launched.proc.wait(timeout=60.0) is not None  # it ends by itself
    output = launched.output()
    assert "exists" in output and "[record] the recorder failed" in output, output
    assert existing.read_bytes() == b"an earlier run"


def _text(key) -> str:
    """An include's argument name as written (a string, or a list of text substitutions)."""
    return key if isinstance(key, str) else "".join(getattr(part, "text", str(part)) for part in key)


def _static_reading():
    spec = importlib.util.spec_from_file_location("launch_arguments_static",
                                                  Path(__file__).with_name("test_launch_arguments.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO / "launch_scripts").glob("*.launch.py")))
def test_launch_reads_each_files_arguments_as_the_static_test_and_the_readme_do(name):
    from launch.launch_description_sources import get_launch_description_from_python_launch_file

    static = _static_reading()
    path = package_prefix() / "share" / "rollflap_ros" / "launch" / name
    description = get_launch_description_from_python_launch_file(str(path))
    users = set()
    for argument, includes in description.get_launch_arguments_with_include_launch_description_actions():
        # An argument an include sets is not the user's (hil.launch.py's baud for the driver).
        set_by_an_include = any(argument.name in {_text(key) for key, _ in include.launch_arguments}
                                for include in includes or ())
        if not set_by_an_include:
            users.add(argument.name)
    assert users == static.declared_arguments(REPO / "launch_scripts" / name)
    assert users == static.readme_launch_table()[name]


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v", *os.environ.get("PYTEST_ADDOPTS", "").split()]))
