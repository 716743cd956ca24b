"""planner_node over real DDS: commands, the service, bad input, run-time parameters, a 1 kHz burst."""
from __future__ import annotations

import math
import time

import pytest
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.params import ModelParams
from rollflap_ros.msg import DownstrokeProfile, RollCommand
from rollflap_ros.srv import PlanRoll
from support import Collector, installed_executable, spin_until

pytestmark = pytest.mark.ros
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def planner(start_process):
    return start_process([installed_executable("planner_node"), "--ros-args", "-p", "c_star:=1.0",
                          "-p", "stroke_duration:=0.1"], name="planner")


@pytest.fixture
def client(ros_context, planner):
    """A node in the test process with a command publisher, a profile collector and the planner's services."""
    c = _client(ros_context, planner)
    yield c
    c.node.destroy_node()


def _client(ros_context, planner, *, namespace=""):
    """The test client for a running planner whose topics and service sit under ``namespace``."""
    node = rclpy.create_node("planner_test_client", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    profiles = Collector()
    node.create_subscription(DownstrokeProfile, f"{namespace}/downstroke_profile", profiles, QOS)
    commands = node.create_publisher(RollCommand, f"{namespace}/roll_command", QOS)
    plan = node.create_client(PlanRoll, f"{namespace}/plan_roll")
    assert plan.wait_for_service(timeout_sec=20.0), planner.output()
    assert spin_until(node, lambda: commands.get_subscription_count() > 0, timeout=10.0, executor=executor)

    class Client:
        pass

    c = Client()
    c.node, c.executor, c.profiles, c.commands, c.plan, c.process = node, executor, profiles, commands, plan, planner

    def call(service_client, request):
        future = service_client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), planner.output()
        return future.result()

    c.call = call
    return c


def answers_for(client, ids, timeout=10.0):
    ok = spin_until(client.node, lambda: {m.command_id for m in client.profiles.messages} >= set(ids),
                    timeout=timeout, executor=client.executor)
    assert ok, client.process.output()
    return {m.command_id: m for m in client.profiles.messages}


def test_a_command_is_answered_with_a_profile_that_the_reference_integrator_confirms(client):
    requested = math.radians(25.0)
    client.commands.publish(RollCommand(id=7, roll_angle=requested))
    profile = answers_for(client, [7])[7]
    assert profile.feasible, profile.reason
    assert profile.stroke_duration == pytest.approx(0.1)  # 0 in the command means the planner's default
    check = simulate(params=ModelParams(c_star=profile.c_star, i_star=profile.i_star, u_star=profile.u_star),
                     profile=profile.profile, sweep_right=profile.sweep_right, sweep_left=profile.sweep_left,
                     peak_right=profile.peak_time_right, peak_left=profile.peak_time_left)
    assert math.degrees(abs(check.roll_final - requested)) <= 0.01
    assert abs(check.roll_rate_final) <= 1e-6
    assert profile.sweep_left > profile.sweep_right  # a right bank needs the larger left sweep (docs/model.md)
    trajectory = profile.trajectory
    assert trajectory.joint_names == ["right_wing_flap", "left_wing_flap"]
    first, last = trajectory.points[0], trajectory.points[-1]
    assert list(first.positions) == pytest.approx([0.0, 0.0], abs=1e-12)
    assert list(last.positions) == pytest.approx([profile.sweep_right, profile.sweep_left], rel=1e-9)
    assert last.time_from_start.sec + last.time_from_start.nanosec * 1e-9 == pytest.approx(0.1)
    assert len(trajectory.points) == 51  # the default 500 Hz over 0.1 s, both ends included


def test_the_service_answers_like_the_topic(client):
    response = client.call(client.plan, PlanRoll.Request(command=RollCommand(id=11, roll_angle=-0.3,
                                                                              stroke_duration=0.2)))
    profile = response.profile
    assert profile.command_id == 11 and profile.feasible, profile.reason
    assert profile.stroke_duration == pytest.approx(0.2)
    assert profile.predicted_roll == pytest.approx(-0.3, abs=math.radians(0.01))
    assert profile.sweep_right > profile.sweep_left


@pytest.mark.parametrize("roll, duration, words", [
    (math.nan, 0.0, "nan"), (math.inf, 0.0, "inf"), (1e9, 0.0, "roll"), (0.2, -1.0, "duration"),
    (0.2, math.nan, "duration"),
])
def test_bad_commands_get_an_infeasible_answer_and_the_node_keeps_running(client, roll, duration, words):
    client.commands.publish(RollCommand(id=21, roll_angle=roll, stroke_duration=duration))
    client.commands.publish(RollCommand(id=22, roll_angle=0.1))
    answers = answers_for(client, [21, 22])
    assert not answers[21].feasible
    assert words in answers[21].reason.lower(), answers[21].reason
    assert answers[22].feasible
    assert client.process.proc.poll() is None


def test_an_unreachable_request_gets_the_nearest_reachable_roll(client):
    client.commands.publish(RollCommand(id=31, roll_angle=math.radians(89.0)))
    answer = answers_for(client, [31])[31]
    assert not answer.feasible and "reach" in answer.reason.lower(), answer.reason
    assert 0.0 < answer.predicted_roll < math.radians(89.0)
    assert len(answer.trajectory.points) > 0  # the nearest reachable profile comes with it


def _double(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def _string(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))


def test_parameters_change_at_run_time_and_invalid_changes_are_rejected(client):
    set_params = client.node.create_client(SetParameters, "/planner/set_parameters")
    get_params = client.node.create_client(GetParameters, "/planner/get_parameters")
    assert set_params.wait_for_service(timeout_sec=10.0)

    bad = client.call(set_params, SetParameters.Request(parameters=[_string("profile", "banana")]))
    assert not bad.results[0].successful and "profile" in bad.results[0].reason
    out_of_range = client.call(set_params, SetParameters.Request(parameters=[_double("c_star", -1.0)]))
    assert not out_of_range.results[0].successful
    current = client.call(get_params, GetParameters.Request(names=["profile", "c_star"]))
    assert current.values[0].string_value == "triangular" and current.values[1].double_value == 1.0

    good = client.call(set_params, SetParameters.Request(parameters=[_string("profile", "smooth"),
                                                                     _double("c_star", 2.0)]))
    assert all(r.successful for r in good.results), [r.reason for r in good.results]
    profile = client.call(client.plan, PlanRoll.Request(command=RollCommand(id=41, roll_angle=0.2))).profile
    assert profile.profile == "smooth" and profile.c_star == 2.0 and profile.feasible


def test_a_burst_of_1000_commands_at_1khz_gets_exactly_one_answer_each(client):
    n = 1000
    start = time.perf_counter()
    for k in range(n):
        client.commands.publish(RollCommand(id=1000 + k, roll_angle=math.radians(-30.0 + 60.0 * k / n)))
        while time.perf_counter() < start + (k + 1) * 1e-3:
            pass
    spin_until(client.node, lambda: len(client.profiles) >= n, timeout=60.0, executor=client.executor)
    spin_until(client.node, lambda: False, timeout=0.5, executor=client.executor)  # catch duplicates
    ids = [m.command_id for m in client.profiles.messages]
    assert sorted(ids) == list(range(1000, 1000 + n)), client.process.output()[-2000:]
    assert all(m.feasible for m in client.profiles.messages)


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
    c = _client(ros_context, process)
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
    c = _client(ros_context, process)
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
    c = _client(ros_context, process, namespace="/rig_a")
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
