"""Malformed FlyRoll goals over DDS against the installed controller_node (the session's ``controller`` fixture: no
rig, no planner; a malformed goal needs neither).

Every malformed goal is accepted and aborted at once: no stroke, no feedback, no profile published, and a result
whose reason starts "malformed goal" and names the field (control/goal.goal_settings checks target_roll, then
tolerance, then stroke_duration). tests/test_controller_node.py already flies NaN and +inf target_roll, tolerance
-0.01 and NaN, stroke_duration 20, -0.1 and NaN on a rig; these are the values it does not try. Afterwards the
controller is alive, still takes a well-formed goal (which, without a rig, ends after roll_state_timeout with "no
roll_state") and reports every malformed goal and no internal error on its diagnostics (remapped into its
namespace by the fixture).
"""
from __future__ import annotations

import math

import pytest
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray

from faults.support_faults import CONTROLLER_NAMESPACE, reliable
from rollflap_ros.action import FlyRoll
from rollflap_ros.msg import DownstrokeProfile

pytestmark = pytest.mark.ros
DIAGNOSTICS_NAME = "rollflap_ros: controller"
SUBNORMAL, MAX = 5e-324, 1.7976931348623157e308

# (goal fields, the field its reason must name). Goals are sent one at a time: a goal accepted while an older one
# has not ended preempts it, and the older one would end "preempted", not "malformed".
MALFORMED = [
    (dict(target_roll=-math.inf), "target_roll"),
    (dict(target_roll=math.nan, relative=True), "target_roll"),
    (dict(target_roll=-math.inf, relative=True, max_strokes=2**32 - 1), "target_roll"),
    (dict(target_roll=0.1, tolerance=math.inf), "tolerance"),
    (dict(target_roll=0.1, tolerance=-math.inf), "tolerance"),
    (dict(target_roll=0.1, tolerance=-1e300), "tolerance"),
    (dict(target_roll=0.1, tolerance=-SUBNORMAL), "tolerance"),
    (dict(target_roll=0.1, tolerance=-0.01, relative=True), "tolerance"),
    *[(dict(target_roll=0.1, stroke_duration=v), "stroke_duration")
      for v in (SUBNORMAL, 1e-9, 0.0049, 10.0001, 1e4, 1e300, MAX, math.inf, -math.inf, -SUBNORMAL, -1e300)],
    # Several bad fields: the first checked is named.
    (dict(target_roll=math.nan, tolerance=math.nan, stroke_duration=math.nan), "target_roll"),
    (dict(target_roll=0.2, tolerance=-1.0, stroke_duration=math.inf), "tolerance"),
]


class GoalClient:
    """A FlyRoll action client on a peer node, for the controller in CONTROLLER_NAMESPACE."""

    def __init__(self, peer) -> None:
        from rclpy.action import ActionClient

        self.peer = peer
        self.client = ActionClient(peer.node, FlyRoll, f"{CONTROLLER_NAMESPACE}/fly_roll")

    def fly(self, *, timeout: float = 10.0, **fields):
        """Send a goal and wait for its end: (accepted, wrapped result or None, feedback messages)."""
        feedback: list = []
        sent = self.client.send_goal_async(FlyRoll.Goal(**fields), feedback_callback=feedback.append)
        if not self.peer.wait(sent.done, timeout) or not sent.result().accepted:
            return False, None, feedback
        answer = sent.result().get_result_async()
        self.peer.wait(answer.done, timeout)
        return True, answer.result() if answer.done() else None, feedback


def test_malformed_goals_are_aborted_at_once_naming_the_field_and_the_controller_flies_on(controller, peer, figures):
    client = peer("controller_goals")
    profiles = client.collect(DownstrokeProfile, f"{CONTROLLER_NAMESPACE}/downstroke_profile", reliable())
    diagnostics = client.collect(DiagnosticArray, f"{CONTROLLER_NAMESPACE}/diagnostics", reliable(10))  # remapped
    goals = GoalClient(client)
    assert goals.client.wait_for_server(timeout_sec=60.0), (controller.proc.poll(), controller.output()[-3000:])

    problems, answered = [], 0
    for fields, name in MALFORMED:
        accepted, answer, feedback = goals.fly(**fields)
        answered += answer is not None
        if answer is None:
            problems.append(f"{fields}: {'no result' if accepted else 'not accepted'}")
            continue
        result = answer.result
        if (answer.status != GoalStatus.STATUS_ABORTED or result.success or result.strokes != 0 or feedback
                or not result.reason.startswith("malformed goal") or name not in result.reason):
            problems.append(f"{fields}: status {answer.status}, strokes {result.strokes}, {len(feedback)} feedback, "
                            f"reason {result.reason!r} (expected 'malformed goal' naming {name})")
    figures.add("inputs_tried", len(MALFORMED))
    figures.add("messages_sent", len(MALFORMED))
    figures.add("answers", answered)
    figures.add("lost", len(MALFORMED) - answered)
    assert controller.proc.poll() is None, ("the controller died", controller.output()[-3000:])
    assert not problems, f"{len(problems)} of {len(MALFORMED)} goals:\n" + "\n".join(problems)

    # Still serving: a well-formed goal passes the checks and waits for the rig that is not there.
    accepted, answer, feedback = goals.fly(target_roll=0.1, tolerance=0.0, stroke_duration=0.0)
    assert accepted and answer is not None, controller.output()[-3000:]
    assert answer.status == GoalStatus.STATUS_ABORTED and "no roll_state" in answer.result.reason, answer.result
    assert not profiles.messages, [p.command_id for p in profiles.messages]

    # Its own count of them, after the last goal ended: every malformed goal, no internal error.
    def status():
        for msg in reversed(diagnostics.messages):
            for s in msg.status:
                if s.name == DIAGNOSTICS_NAME:
                    return {kv.key: kv.value for kv in s.values}
        return {}

    seen = len(diagnostics)
    assert client.wait(lambda: len(diagnostics) > seen and status(), 5.0), controller.output()[-3000:]
    values = status()
    assert int(values["goals_malformed"]) >= len(MALFORMED) and int(values["internal_errors"]) == 0, values
    assert controller.proc.poll() is None and "Traceback" not in controller.output(), controller.output()[-3000:]
    figures.add("faults_survived", len(MALFORMED))


def test_max_strokes_on_the_wire_is_a_uint32_so_no_negative_count_reaches_the_controller():
    """FlyRoll.max_strokes is a uint32: a negative count cannot be serialized (the client fails to send it), and
    whatever serializes arrives within [0, 2**32 - 1] (rosidl's Python messages check no range unless
    ROS_PYTHON_CHECK_FIELDS is set; 2**32 + 5 wraps to 5). So the controller needs no check for a negative count;
    the largest it can get is 2**32 - 1 (see the xfail below). Should the field become signed, this fails."""
    from rclpy.serialization import deserialize_message, serialize_message

    for count in (-1, -2**31, -2**63):
        with pytest.raises(Exception):  # noqa: B017 - rosidl raises a SystemError wrapping an OverflowError
            serialize_message(FlyRoll.Goal(target_roll=0.1, max_strokes=count))
    for count in (0, 1, 2**32 - 1, 2**32 + 5):
        got = deserialize_message(serialize_message(FlyRoll.Goal(target_roll=0.1, max_strokes=count)),
                                  FlyRoll.Goal).max_strokes
        assert 0 <= got <= 2**32 - 1 and got == count % 2**32, (count, got)


def test_a_goal_with_max_strokes_beyond_the_nodes_range_is_malformed(controller, peer, figures):
    client = peer("controller_max_strokes")
    goals = GoalClient(client)
    assert goals.client.wait_for_server(timeout_sec=60.0), controller.output()[-3000:]
    reasons = []
    for count in (10_001, 2**32 - 1):
        accepted, answer, _ = goals.fly(target_roll=0.1, max_strokes=count)
        assert accepted and answer is not None, controller.output()[-3000:]
        reasons.append(answer.result.reason)
    figures.add("inputs_tried", 2)
    assert controller.proc.poll() is None, controller.output()[-3000:]
    assert all(r.startswith("malformed goal") and "max_strokes" in r for r in reasons), reasons
