"""controller_node over real DDS when something is wrong: never hung, never fooled; and "reached" means held.

The installed planner, a continuous sim (its model hidden: C* = 1.5, I* = 0.1) and the controller at its defaults,
as in tests/test_controller_node.py (whose ``flying_rig`` this module reuses, with nodes of its own: the counts on
/diagnostics are this module's). What a goal achieved is judged from /roll_state; the tests run in file order.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from support import wait_for_match
from test_controller_node import COMMAND_ID_BASE, JUDGED_STATES, TOLERANCE, _reached, flying_rig, output

pytestmark = pytest.mark.ros
# rollflap_ros.controller_node's default hold_time [s]; the test's own copy, so that a changed default is noticed.
HOLD_TIME = 1.0
DIAGNOSTICS_NAME = "rollflap_ros: controller"
BURST = 200


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray

    def diagnostics(view) -> None:
        view.diagnostics = []  # (arrival index, DiagnosticStatus) of the controller
        view.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: view.diagnostics.extend(
            (view._tick(), s) for s in m.status if s.name == DIAGNOSTICS_NAME), 10)

    with flying_rig(tmp_path_factory.mktemp("controller_faults"), setup=diagnostics) as view:
        yield view


def _status(rig, predicate=lambda status, values: True, *, timeout: float = 10.0):
    """The first controller status on /diagnostics that arrives from now on and satisfies ``predicate``: (status,
    its values as a dict)."""
    mark = rig._tick()

    def found():
        return next(((s, {kv.key: kv.value for kv in s.values}) for n, s in rig.diagnostics
                     if n > mark and predicate(s, {kv.key: kv.value for kv in s.values})), None)

    assert rig.spin_until(lambda: found() is not None, timeout=timeout), (rig.diagnostics[-1:], output(rig))
    return found()


def _counts(values: dict) -> dict:
    return {k: int(v) for k, v in values.items() if k.startswith(("goals_", "results_", "strokes_"))}


def test_reached_means_the_roll_state_stays_within_the_tolerance_over_the_hold_time_after_the_result(rig):
    answer, feedback, _ = rig.fly(target_roll=math.radians(30.0))
    mark = rig._tick()
    _reached(rig, answer, feedback, target=math.radians(30.0), most=4)
    # Every roll_state over the next hold_time of rig time (its stamps), from the first after the result.
    def span():
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for n, m in rig.states if n > mark]
        return stamps[-1] - stamps[0] if stamps else 0.0

    assert rig.spin_until(lambda: span() >= HOLD_TIME, timeout=30.0), output(rig)
    msgs = [m for n, m in rig.states if n > mark]
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs])
    roll = np.array([m.roll for m in msgs])[t <= t[0] + HOLD_TIME]
    target = math.radians(30.0)
    means = [float(np.mean(roll[i:i + JUDGED_STATES])) for i in range(0, roll.size - JUDGED_STATES + 1,
                                                                       JUDGED_STATES)]
    print("hold: mean", math.degrees(float(np.mean(roll)) - target), "deg off; 50 ms means from",
          math.degrees(min(means) - target), "to", math.degrees(max(means) - target), "deg off")
    assert abs(float(np.mean(roll)) - target) <= TOLERANCE
    assert abs(means[-1] - target) <= TOLERANCE  # hold_time after the result, as a client reads it


def test_a_forged_stroke_result_is_ignored_and_counted_and_cancel_and_later_goals_still_work(rig):
    from action_msgs.msg import GoalStatus

    from rollflap_ros.messages import RELIABLE_QOS
    from rollflap_ros.msg import StrokeResult

    forger = rig.node.create_publisher(StrokeResult, "stroke_result", RELIABLE_QOS)
    assert wait_for_match(rig, forger, timeout=20.0, subscriber="/roll_controller"), output(rig)
    before = _counts(_status(rig)[1])
    first = len(rig.profiles)
    handle = rig.send(target_roll=math.radians(40.0), relative=True)
    assert rig.spin_until(lambda: len(rig.profiles) > first, timeout=30.0), output(rig)
    flying = rig.profiles[first][1].command_id
    forged = StrokeResult(command_id=flying, status="flown", reason="forged", flown_roll=0.0, return_roll=0.0)
    forged.header.stamp.sec = 2_000_000_000
    forger.publish(forged)
    answer, _ = rig.result(handle, timeout=150.0)  # the goal ends (today it never did)
    result = answer.result
    assert (answer.status, result.reason) in ((GoalStatus.STATUS_SUCCEEDED, "reached"),
                                              (GoalStatus.STATUS_ABORTED, "max_strokes reached")), result
    # The stroke went on to its real result, and only then did the goal fly on (or end).
    real = [(n, r) for n, r in rig.results if r.command_id == flying and r.header.stamp.sec < 2_000_000_000]
    assert len(real) == 1 and real[0][1].status == "flown", [r for _, r in rig.results if r.command_id == flying]
    later = [n for n, p in rig.profiles[first:] if p.command_id != flying]
    assert len(later) == result.strokes - 1 and all(n > real[0][0] for n in later)
    after = _counts(_status(rig)[1])
    assert after["results_ignored"] == before["results_ignored"] + 1, (before, after)
    rig.node.destroy_publisher(forger)

    # A cancel still ends a goal after its stroke, and a later goal starts and is reached.
    first = len(rig.profiles)
    handle = rig.send(target_roll=math.radians(120.0), relative=True)
    assert rig.spin_until(lambda: len(rig.profiles) > first, timeout=30.0), output(rig)
    cancel = handle.cancel_goal_async()
    answer, _ = rig.result(handle, timeout=60.0)
    assert rig.spin_until(cancel.done, timeout=5.0)
    assert answer.status == GoalStatus.STATUS_CANCELED and answer.result.strokes == 1, answer.result
    start, _, _, _ = rig.roll_now(count=JUDGED_STATES)
    answer, feedback, _ = rig.fly(target_roll=start - math.radians(20.0))
    _reached(rig, answer, feedback, target=start - math.radians(20.0), most=4)


def test_a_second_roll_state_publisher_is_a_warning_and_aborts_goals_with_the_reason_never_inf(rig):
    from action_msgs.msg import GoalStatus
    from rclpy.qos import qos_profile_sensor_data

    from rollflap_ros.msg import RollState

    import rclpy

    first = len(rig.profiles)
    handle = rig.send(target_roll=math.radians(120.0), relative=True)
    assert rig.spin_until(lambda: len(rig.profiles) > first, timeout=30.0), output(rig)
    # A spoofer joins during the goal: each roll_state of the sim is echoed with roll -inf (and the same stamp).
    spoofer = rclpy.create_node("roll_spoofer", context=rig.node.context)
    echo = spoofer.create_publisher(RollState, "roll_state", qos_profile_sensor_data)
    rig.executor.add_node(spoofer)
    spoofing = []

    def spoof(msg) -> None:
        if spoofing and math.isfinite(msg.roll):
            msg.roll = -math.inf
            echo.publish(msg)

    spoofer.create_subscription(RollState, "roll_state", spoof, qos_profile_sensor_data)
    try:
        status, values = _status(rig, lambda s, v: v["roll_state_publishers"] == "2", timeout=20.0)
        assert status.level == status.WARN and "2 publishers on /roll_state" in status.message, status
        spoofing.append(True)
        answer, _ = rig.result(handle, timeout=60.0)
        result = answer.result
        assert answer.status == GoalStatus.STATUS_ABORTED and "2 publishers on /roll_state" in result.reason, result
        assert not math.isinf(result.roll) and not math.isinf(result.error), result
        # A goal sent while the spoofer is there aborts at once with the reason, flying nothing.
        first = len(rig.profiles)
        answer, feedback, _ = rig.fly(target_roll=math.radians(10.0), relative=True, timeout=30.0)
        result = answer.result
        assert answer.status == GoalStatus.STATUS_ABORTED and "2 publishers on /roll_state" in result.reason, result
        assert result.strokes == 0 and feedback == [] and len(rig.profiles) == first
        assert not math.isinf(result.roll) and not math.isinf(result.error), result
    finally:
        rig.executor.remove_node(spoofer)
        spoofer.destroy_node()
    status, _ = _status(rig, lambda s, v: v["roll_state_publishers"] == "1", timeout=20.0)
    assert "publishers" not in status.message


def test_a_burst_of_200_goals_gets_an_answer_for_each_and_a_result_for_each_accepted_one_all_counted(rig):
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    deep = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    client = ActionClient(rig.node, rig.FlyRoll, "fly_roll", goal_service_qos_profile=deep,
                          result_service_qos_profile=deep, cancel_service_qos_profile=deep)
    assert client.wait_for_server(timeout_sec=20.0)
    before = _counts(_status(rig, lambda s, v: v["goal_active"] == "False")[1])
    goals = [client.send_goal_async(rig.FlyRoll.Goal(target_roll=0.0, relative=True, max_strokes=1))
             for _ in range(BURST)]
    assert rig.spin_until(lambda: all(f.done() for f in goals), timeout=120.0), (
        f"{sum(f.done() for f in goals)} of {BURST} goals answered", output(rig))
    accepted = [f.result() for f in goals if f.result().accepted]
    results = [h.get_result_async() for h in accepted]
    assert rig.spin_until(lambda: all(f.done() for f in results), timeout=120.0), (
        f"{sum(f.done() for f in results)} of {len(accepted)} results", output(rig))
    ended = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED, GoalStatus.STATUS_CANCELED)
    assert all(f.result().status in ended for f in results), [f.result().status for f in results]
    print(f"burst: {len(accepted)} accepted, {BURST - len(accepted)} rejected; results",
          sorted({f.result().result.reason for f in results}))

    def settled(status, values) -> bool:
        counts = _counts(values)
        return counts["goals_accepted"] - before["goals_accepted"] == len(accepted) and sum(
            counts[k] - before[k] for k in ("goals_succeeded", "goals_aborted", "goals_canceled",
                                            "goals_preempted")) == len(accepted)

    _, values = _status(rig, settled, timeout=20.0)
    after = _counts(values)
    assert after["goals_rejected"] - before["goals_rejected"] == BURST - len(accepted), (before, after)
    assert len(accepted) >= 1
    client.destroy()


def test_a_rig_that_re_centres_between_strokes_aborts_the_goal_with_the_reason(rig):
    """Issue 22 item 3: the sim with trial_from_rest true puts the body back at 0, at rest, when each stroke starts;
    no cycle brings it closer. The goal aborts after the stroke that shows it, with the reason, and flies on when the
    sim is continuous again."""
    from action_msgs.msg import GoalStatus
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = rig.node.create_client(SetParameters, "/sim/set_parameters")

    def trials(value: bool) -> None:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetParameters.Request(parameters=[Parameter(
            name="trial_from_rest", value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))]))
        assert rig.spin_until(future.done, timeout=10.0) and future.result().results[0].successful, future.result()

    trials(True)
    try:
        answer, feedback, profiles = rig.fly(target_roll=math.radians(120.0), relative=True, timeout=90.0)
        result = answer.result
        # The sim says so: it flies no planned return in trial mode (NaN return fields), so the first stroke shows it.
        assert answer.status == GoalStatus.STATUS_ABORTED and "did not fly the planned return" in result.reason, result
        assert "trial_from_rest:=false" in result.reason and result.strokes == 1, result
        assert len(profiles) == 1  # the stroke that showed it was flown, and nothing after it
    finally:
        trials(False)
    # The change rebuilt the sim at rest at 0: a relative goal's origin is read from a line through the last 0.05 s of
    # roll_state, which must not span that jump (its standard error would exceed the tolerance: never reached).
    rig.roll_now(count=2 * JUDGED_STATES)
    answer, _, _ = rig.fly(target_roll=math.radians(10.0), relative=True, timeout=90.0)
    assert answer.status == GoalStatus.STATUS_SUCCEEDED, answer.result
