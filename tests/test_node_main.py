"""Every node executable as a user runs it: overrides win over the package's YAML, Ctrl-C and SIGTERM end it quietly.

Over real DDS against the installed executables (what `ros2 run rollflap_ros <node>` starts).
"""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rcl_interfaces.srv import GetParameters

from support import REPO, installed_executable, spin_until

pytestmark = pytest.mark.ros
PARAMS_FILE = str(REPO / "launch_scripts" / "rollflap.yaml")
NODE_NAMES = {"planner_node": "planner", "sim_node": "sim", "driver_node": "driver"}


def wait_for_node(context, node_name: str, timeout: float = 30.0) -> None:
    """Wait until the running node ``node_name`` serves its parameters (it is built and spinning by then)."""
    probe = rclpy.create_node("node_probe", context=context)
    try:
        client = probe.create_client(GetParameters, f"/{node_name}/get_parameters")
        assert client.wait_for_service(timeout_sec=timeout), f"/{node_name} never came up"
    finally:
        probe.destroy_node()


def get_parameters(context, node_name: str, names: list[str]) -> list:
    """The current values of ``names`` on the running node ``node_name``, through its parameter service."""
    client_node = rclpy.create_node("param_probe", context=context)
    try:
        client = client_node.create_client(GetParameters, f"/{node_name}/get_parameters")
        assert client.wait_for_service(timeout_sec=20.0), f"/{node_name}/get_parameters never appeared"
        future = client.call_async(GetParameters.Request(names=names))
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(client_node)
        assert spin_until(client_node, future.done, timeout=20.0, executor=executor)
        return future.result().values
    finally:
        client_node.destroy_node()


def test_a_command_line_override_wins_over_the_packages_parameter_file(ros_context, start_process):
    sim = start_process([installed_executable("sim_node"), "--ros-args", "--params-file", PARAMS_FILE,
                         "-p", "time_mode:=fast", "-p", "servo_model:=lag"], name="sim")
    planner = start_process([installed_executable("planner_node"), "--ros-args", "--params-file", PARAMS_FILE,
                             "-p", "trajectory_rate:=250.0", "-p", "c_star:=2.0"], name="planner")
    sim_values = get_parameters(ros_context, "sim", ["time_mode", "servo_model", "physics_rate"])
    assert [v.string_value for v in sim_values[:2]] == ["fast", "lag"], sim.output()
    assert sim_values[2].double_value == 1000.0  # from the file
    planner_values = get_parameters(ros_context, "planner", ["trajectory_rate", "c_star", "max_sweep"])
    assert planner_values[0].double_value == 250.0, planner.output()
    assert planner_values[1].double_value == 2.0
    assert planner_values[2].double_value == pytest.approx(2.792526803190927)  # from the file
    assert "fast mode" in sim.output()


def test_the_parameter_file_names_no_node_so_no_entry_can_beat_an_override():
    import yaml

    raw = yaml.safe_load(Path(PARAMS_FILE).read_text())
    assert list(raw) == ["/**"]


EXECUTABLES = ["planner_node", "sim_node", "driver_node"]
STOPS = {
    "sigint": [signal.SIGINT],
    "two_sigints_50ms_apart": [signal.SIGINT, signal.SIGINT],
    "sigterm": [signal.SIGTERM],
}


@pytest.mark.parametrize("stop", list(STOPS), ids=list(STOPS))
@pytest.mark.parametrize("executable", EXECUTABLES)
def test_every_node_exits_0_quietly_on_ctrl_c_twice_and_on_sigterm(ros_context, start_process, executable, stop):
    node = start_process([installed_executable(executable), "--ros-args", "--params-file", PARAMS_FILE],
                         name=executable)
    wait_for_node(ros_context, NODE_NAMES[executable])
    for i, sig in enumerate(STOPS[stop]):
        if i:
            time.sleep(0.05)
        node.proc.send_signal(sig)
    status = node.proc.wait(timeout=20.0)
    output = node.output()
    assert status == 0, output
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output


def test_invalid_start_up_parameters_exit_2_with_the_reason_and_no_traceback(start_process):
    node = start_process([installed_executable("sim_node"), "--ros-args", "-p", "time_mode:=warp"], name="sim")
    assert node.proc.wait(timeout=20.0) == 2
    output = node.output()
    assert "time_mode" in output and "Traceback" not in output, output


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))
