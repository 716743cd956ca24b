"""planner_node over real DDS: commands, the service, bad input, run-time parameters (floods:
tests/test_planner_load.py)."""
from __future__ import annotations

import math

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.params import ModelParams
from rollflap_ros.msg import RollCommand
from rollflap_ros.srv import PlanRoll
from support import REPO, NodeProcess, answers_for, installed_executable, planner_client

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    """One planner for the tests that talk to it: each must leave it as it found it (and shows it still answers)."""
    process = NodeProcess([installed_executable("planner_node"), "--ros-args", "-p", "c_star:=1.0",
                           "-p", "stroke_duration:=0.1"], tmp_path_factory.mktemp("planner") / "planner.log",
                          cwd=REPO)
    yield process
    process.stop()


@pytest.fixture
def client(ros_context, planner):
    """A node in the test process with a command publisher, a profile collector and the planner's services."""
    c = planner_client(ros_context, planner)
    yield c
    c.node.destroy_node()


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
    back = client.call(set_params, SetParameters.Request(parameters=[_string("profile", "triangular"),
                                                                     _double("c_star", 1.0)]))
    assert all(r.successful for r in back.results), [r.reason for r in back.results]
