"""planner_node started by each test: bad start-up parameters, speed limits from a calibration, the longest stroke
at the highest trajectory rate, relative names (tests/test_planner_node.py shares one planner among its tests)."""
from __future__ import annotations

import math
import time

import pytest

from rollflap_ros.msg import RollCommand
from rollflap_ros.srv import PlanRoll
from support import Collector, answers_for, installed_executable, planner_client, spin_until

pytestmark = pytest.mark.ros


def test_a_bad_start_up_parameter_stops_the_node_with_the_reason(start_process):
    process = start_process([installed_executable("planner_node"), "--ros-args", "-p", "c_star:=-1.0"],
                            name="bad_planner")
    assert process.proc.wait(timeout=30) == 2
    assert "c_star" in process.output() and "out of range" in process.output()


def _planner(start_process, *params):
    args = [installed_executable("planner_node"), "--ros-args", "-p", "c_star:=1.0", "-p", "stroke_duration:=0.1"]
    for p in params:
        args += ["-p", p] if ":=" in p and not p.startswith("__") else ["-r", p]
    return start_process(args, name="planner")


@pytest.mark.parametrize("speed", [8.0, 5.0])  # the shipped Maestro and Dynamixel calibrations' max_speed [rad/s]
def test_a_calibration_speed_limit_starts_the_planner_and_commands_are_answered_out_of_reach(ros_context,
                                                                                             start_process, speed):
    # Issue 13 item 4: the node exited at start-up and answered every command "internal error".
    process = _planner(start_process, f"max_wing_speed:={speed}")
    c = planner_client(ros_context, process)
    try:
        # The node logs its (empty) reachable range once it is up (the log may come just after the service).
        assert spin_until(c.node, lambda: "reachable roll [0.0, 0.0] deg" in process.output(), timeout=10.0,
                          executor=c.executor), process.output()
        c.commands.publish(RollCommand(id=51, roll_angle=0.2))
        c.commands.publish(RollCommand(id=53, roll_angle=0.0))
        answers = answers_for(c, [51, 53])
        # Another duration has a sweep cap of its own: its table is built in the background, retry until it is.
        deadline = time.monotonic() + 60.0
        while True:
            answers[52] = c.call(c.plan, PlanRoll.Request(command=RollCommand(id=52, roll_angle=0.2,
                                                                              stroke_duration=0.2))).profile
            if "being built" not in answers[52].reason or time.monotonic() > deadline:
                break
            spin_until(c.node, lambda: False, timeout=0.2, executor=c.executor)
        for i, duration in ((51, 0.1), (52, 0.2)):
            reason = answers[i].reason
            assert not answers[i].feasible and reason.startswith("out of reach"), reason
            assert (f"max_wing_speed {speed:g} rad/s allows sweeps up to {math.degrees(speed * duration / 2):.1f} deg "
                    f"at t_f = {duration:g} s") in reason
        assert answers[53].feasible and answers[53].sweep_right == answers[53].sweep_left  # the level stroke
        assert "internal error" not in process.output() and process.proc.poll() is None
    finally:
        c.node.destroy_node()


def test_a_10_s_stroke_at_the_highest_trajectory_rate_gets_a_bounded_answer(ros_context, start_process):
    # Issue 13 item 9: a 44-byte command made a 17.6 MB answer (200,001 points).
    from rclpy.serialization import serialize_message

    process = _planner(start_process, "trajectory_rate:=20000.0")
    c = planner_client(ros_context, process)
    try:
        c.commands.publish(RollCommand(id=61, roll_angle=0.3, stroke_duration=10.0))
        c.commands.publish(RollCommand(id=62, roll_angle=0.3, stroke_duration=0.005))
        answers = answers_for(c, [61, 62], timeout=30.0)
        long, short = answers[61], answers[62]
        assert long.feasible, long.reason
        points = long.trajectory.points
        assert len(points) == 1001  # rate lowered to 100 Hz to fit; both ends included
        last = points[-1].time_from_start
        assert last.sec + last.nanosec * 1e-9 == pytest.approx(10.0)
        assert list(points[-1].positions) == pytest.approx([long.sweep_right, long.sweep_left], rel=1e-9)
        assert len(serialize_message(long)) < 100_000
        assert len(short.trajectory.points) == 101  # 20 kHz over 5 ms fits: not lowered
    finally:
        c.node.destroy_node()


def test_topic_and_service_names_are_relative_and_diagnostics_absolute(ros_context, start_process):
    from diagnostic_msgs.msg import DiagnosticArray

    process = _planner(start_process, "__ns:=/rig_a")
    c = planner_client(ros_context, process, namespace="/rig_a")
    try:
        diagnostics = Collector()
        c.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics, 10)
        c.commands.publish(RollCommand(id=71, roll_angle=0.2))
        assert answers_for(c, [71])[71].feasible
        assert c.call(c.plan, PlanRoll.Request(command=RollCommand(id=72, roll_angle=0.1))).profile.feasible
        assert c.node.count_subscribers("/roll_command") == 0 and c.node.count_subscribers("/rig_a/roll_command") == 1
        assert spin_until(c.node, lambda: any(s.name == "rollflap_ros: planner" for m in diagnostics.messages
                                              for s in m.status), timeout=10.0, executor=c.executor)
    finally:
        c.node.destroy_node()
