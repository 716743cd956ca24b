"""`rollflap command`: a roll command sent by hand to running nodes, answered and flown (the `ros2 topic pub` path)."""
from __future__ import annotations

import json
import subprocess
import time

import pytest

from rollflap_ros.harness.node_process import package_prefix
from support import installed_executable

pytestmark = pytest.mark.ros
PARAMS = package_prefix() / "share" / "rollflap_ros" / "launch" / "rollflap.yaml"


def rollflap(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(package_prefix() / "bin" / "rollflap"), *args], capture_output=True, text=True,
                          timeout=60)


def test_a_command_by_hand_is_planned_and_flown(start_process):
    for node in ("planner_node", "sim_node"):
        start_process([installed_executable(node), "--ros-args", "--params-file", str(PARAMS)], name=node)
    # A user sends commands to nodes that are already up. The planner and the sim discover each other on their own,
    # which this process cannot observe directly: warm up until one small command is flown end to end.
    deadline = time.monotonic() + 60.0
    while True:
        warm = rollflap("command", "--roll-deg", "1", "--timeout", "10", "--rig-timeout", "10", "--json")
        if warm.returncode == 0 and json.loads(warm.stdout).get("flown"):
            break
        assert time.monotonic() < deadline, warm.stdout + warm.stderr
    done = rollflap("command", "--roll-deg", "20", "--timeout", "20", "--rig-timeout", "20", "--json")
    assert done.returncode == 0, done.stdout + done.stderr
    answer = json.loads(done.stdout)
    assert answer["answered"] and answer["feasible"] and answer["flown"]
    assert answer["predicted_roll_deg"] == pytest.approx(20.0, abs=0.01)
    # The shipped sim is continuous, as a real rig: before this stroke the wings went back from the warm-up stroke's
    # end pose to the start pose at preposition_speed (1 rad/s), the longer sweep for longer, and that left the body
    # a small roll rate the from-rest prediction does not know (0.052 deg after one 1 deg warm-up, in RigFlight at
    # 1 kHz). A trial from rest flies within 0.05 deg: test_sim_node.
    assert abs(answer["flown_roll_deg"] - answer["predicted_roll_deg"]) <= 0.25
    assert answer["roll_error_deg"] == pytest.approx(answer["flown_roll_deg"] - answer["predicted_roll_deg"],
                                                     abs=1e-9)
    assert answer["sweep_left_deg"] > answer["sweep_right_deg"]

    invalid = rollflap("command", "--roll-deg", "nan", "--timeout", "20", "--json")
    assert invalid.returncode == 2 and "--roll-deg must be" in invalid.stderr  # refused at the human edge
    infeasible = rollflap("command", "--roll-deg", "179", "--timeout", "20", "--json")
    assert infeasible.returncode == 0  # answered, as infeasible: one stroke cannot roll the body 179 deg
    answer = json.loads(infeasible.stdout)
    assert answer["answered"] and not answer["feasible"] and answer["reason"]


def test_without_a_planner_it_says_so():
    done = rollflap("command", "--roll-deg", "5", "--timeout", "1")
    assert done.returncode == 2
    assert "no planner" in done.stdout
