"""Two rigs side by side in one ROS graph: each planner + sim pair in its own namespace (`-r __ns:=/rig_a`).

Every topic and service of the package is relative, so a namespace moves all of them; /diagnostics and /clock stay
global (a diagnostics aggregator and use_sim_time expect them there; hardware_id tells the rigs apart).
"""
from __future__ import annotations

import math

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from rollflap_ros.msg import DownstrokeProfile, RollCommand, StrokeResult
from rollflap_ros.srv import PlanRoll
from support import REPO, Collector, installed_executable, spin_until, wait_for_match

pytestmark = pytest.mark.ros
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
PARAMS_FILE = str(REPO / "launch_scripts" / "rollflap.yaml")
RIGS = ("/rig_a", "/rig_b")


def test_two_rigs_in_two_namespaces_answer_and_fly_only_their_own_commands(ros_context, start_process):
    # The sims fly trials from rest: each command's roll is its prediction's whichever warm-up command is flown (in the
    # continuous default a command flown before it leaves the wings at its end pose, and their way back rolls the body).
    trials = {"planner_node": [], "sim_node": ["-p", "trial_from_rest:=true"]}
    for namespace in RIGS:
        for executable in ("planner_node", "sim_node"):
            start_process([installed_executable(executable), "--ros-args", "--params-file", PARAMS_FILE,
                           *trials[executable], "-r", f"__ns:={namespace}"],
                          name=f"{executable}{namespace.replace('/', '_')}")
    node = rclpy.create_node("namespace_probe", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    profiles = {ns: Collector() for ns in RIGS}
    results = {ns: Collector() for ns in RIGS}
    commands = {}
    for ns in RIGS:
        node.create_subscription(DownstrokeProfile, f"{ns}/downstroke_profile", profiles[ns], QOS)
        node.create_subscription(StrokeResult, f"{ns}/stroke_result", results[ns], QOS)
        commands[ns] = node.create_publisher(RollCommand, f"{ns}/roll_command", QOS)

    # Nothing of the package is left in the root namespace.
    def graph_ready():
        topics = dict(node.get_topic_names_and_types())
        return all(f"{ns}/{name}" in topics for ns in RIGS for name in
                   ("roll_command", "downstroke_profile", "roll_state", "joint_states", "stroke_result"))
    assert spin_until(node, graph_ready, timeout=30.0, executor=executor), node.get_topic_names_and_types()
    topics = dict(node.get_topic_names_and_types())
    for name in ("/roll_command", "/downstroke_profile", "/roll_state", "/joint_states", "/stroke_result"):
        assert name not in topics, name

    for ns in RIGS:
        assert wait_for_match(node, commands[ns], subscriber=f"{ns}/planner", timeout=30.0)
        assert spin_until(node, lambda: node.count_subscribers(f"{ns}/downstroke_profile") >= 2, timeout=30.0,
                          executor=executor)
    # The sim must have discovered its planner before the first answer goes out: warm each rig up until it flies.
    for ns, roll in zip(RIGS, (0.2, -0.3)):
        command_id = 1
        while not any(r.command_id == command_id for r in results[ns].messages):
            command_id += 1
            assert command_id < 40, f"{ns} never flew a command"
            commands[ns].publish(RollCommand(id=command_id, roll_angle=roll))
            spin_until(node, lambda: any(r.command_id == command_id for r in results[ns].messages), timeout=1.0,
                       executor=executor)
        flown = next(r for r in results[ns].messages if r.command_id == command_id)
        assert flown.status == "flown" and flown.flown_roll == pytest.approx(roll, abs=math.radians(0.05))
    # Once both ends have discovered each other, each rig answers and flies every one of its own commands and none
    # of the other's (during the warm-up a profile may go out before the sim has matched its planner: not counted).
    sent = {ns: set(range(100, 104)) for ns in RIGS}
    for ns, roll in zip(RIGS, (0.2, -0.3)):
        for command_id in sorted(sent[ns]):
            commands[ns].publish(RollCommand(id=command_id, roll_angle=roll))
    assert spin_until(node, lambda: all(sent[ns] <= {r.command_id for r in results[ns].messages} for ns in RIGS),
                      timeout=30.0, executor=executor), {ns: results[ns].messages[-3:] for ns in RIGS}
    for ns in RIGS:
        own = {p.command_id for p in profiles[ns].messages}
        assert all(math.isclose(p.requested_roll, 0.2 if ns == "/rig_a" else -0.3) for p in profiles[ns].messages)
        flown = {r.command_id for r in results[ns].messages}
        assert sent[ns] <= own and flown <= own, (own, flown, ns)
        assert all(r.status == "flown" for r in results[ns].messages if r.command_id in sent[ns]), ns

    # Services move too.
    plan = node.create_client(PlanRoll, "/rig_b/plan_roll")
    reset = node.create_client(Trigger, "/rig_a/sim/reset")
    assert plan.wait_for_service(timeout_sec=20.0) and reset.wait_for_service(timeout_sec=20.0)
    request = PlanRoll.Request()
    request.command.id, request.command.roll_angle = 77, 0.1
    future = plan.call_async(request)
    assert spin_until(node, future.done, timeout=20.0, executor=executor)
    assert future.result().profile.command_id == 77 and future.result().profile.feasible
    node.destroy_node()
