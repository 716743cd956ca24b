"""Conversions between the model's plans and the package's ROS messages (the only place that knows both)."""
from __future__ import annotations

import copy
import math

import numpy as np
from builtin_interfaces.msg import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectoryPoint

from rollflap_ros.domain.outcome import REFUSED, StrokeOutcome, StrokeTicket
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.model.plan import RollPlan
from rollflap_ros.model.params import ModelParams
from rollflap_ros.msg import DownstrokeProfile, StrokeResult

WING_JOINTS = ("right_wing_flap", "left_wing_flap")
ROLL_JOINT = "body_roll"

# Commands, profiles and results are never dropped: reliable and KEEP_ALL. A KEEP_ALL reader that is full makes a
# reliable writer wait (DDS flow control) instead of overwriting, so nothing is lost between KEEP_ALL ends: a flood
# slows its publisher down. A KEEP_LAST publisher can still overwrite its own unsent messages; the planner's reader
# reports those as lost (counted on /diagnostics). A writer whose reader takes nothing times out: the nodes catch it.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def duration_msg(seconds: float) -> Duration:
    """A builtin_interfaces/Duration for ``seconds`` >= 0."""
    nanoseconds = int(round(seconds * 1e9))
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def profile_msg(plan, *, command_id: int, trajectory_rate: float) -> DownstrokeProfile:
    """The DownstrokeProfile for a :class:`rollflap_ros.model.plan.RollPlan`, trajectory sampled at a rate [Hz].

    A plan without a profile to fly (an invalid request) gets an empty trajectory.
    """
    msg = DownstrokeProfile(
        command_id=command_id, feasible=bool(plan.feasible), reason=plan.reason, profile=plan.profile,
        c_star=plan.params.c_star, i_star=plan.params.i_star, u_star=plan.params.u_star,
        stroke_duration=float(plan.stroke_duration),
        sweep_right=float(plan.sweep_right), sweep_left=float(plan.sweep_left),
        peak_time_right=float(plan.peak_right), peak_time_left=float(plan.peak_left),
        requested_roll=float(plan.requested_roll), predicted_roll=float(plan.predicted_roll),
        predicted_roll_rate=float(plan.predicted_roll_rate),
        predicted_return_roll=math.nan, predicted_return_roll_rate=math.nan,
    )
    msg.trajectory.joint_names = list(WING_JOINTS)
    if plan.has_stroke:
        t, q_r, q_l, qd_r, qd_l, qdd_r, qdd_l = plan.sample(rate_hz=trajectory_rate)
        msg.trajectory.points = [
            JointTrajectoryPoint(positions=[a, b], velocities=[c, d], accelerations=[e, f],
                                 time_from_start=duration_msg(s))
            for s, a, b, c, d, e, f in zip(*(np.asarray(x, dtype=float).tolist()
                                              for x in (t, q_r, q_l, qd_r, qd_l, qdd_r, qdd_l)))
        ]
    return msg


def carries_no_stroke(msg: DownstrokeProfile) -> bool:
    """Whether ``msg`` is an answer without a stroke: infeasible with both sweeps NaN (a request the planner could
    not plan). Such a profile is nothing to fly and gets no StrokeResult; any other profile is a stroke or refused."""
    return not msg.feasible and math.isnan(msg.sweep_right) and math.isnan(msg.sweep_left)


def has_stroke(msg: DownstrokeProfile) -> bool:
    """Whether the profile carries a stroke to fly (feasible, or the nearest reachable one)."""
    return not carries_no_stroke(msg)


def stroke_from_msg(msg: DownstrokeProfile) -> Stroke:
    """The :class:`Stroke` a DownstrokeProfile describes (raises ValueError if it describes none)."""
    return Stroke(profile=msg.profile, sweep_right=msg.sweep_right, sweep_left=msg.sweep_left,
                  peak_right=msg.peak_time_right, peak_left=msg.peak_time_left, duration=msg.stroke_duration)


def return_from_msg(msg: DownstrokeProfile) -> ReturnStroke | None:
    """The planned :class:`ReturnStroke` of a DownstrokeProfile, or None when it plans none (both durations 0).

    Raises ValueError (naming the field) if a return is planned but a duration is out of range or not finite.
    """
    if msg.return_duration_right == 0.0 and msg.return_duration_left == 0.0:
        return None
    return ReturnStroke(profile=msg.profile, sweep_right=msg.sweep_right, sweep_left=msg.sweep_left,
                        duration_right=msg.return_duration_right, duration_left=msg.return_duration_left)


def ticket_from_msg(msg: DownstrokeProfile) -> StrokeTicket | None:
    """What a rig (sim or driver) flies for a DownstrokeProfile: None if it is an answer without a stroke.

    The one rule of both rigs: a profile :func:`carries_no_stroke` is counted, not answered; every other profile is
    flown, or refused with the ValueError's reason.

    Raises
    ------
    ValueError
        The profile claims a stroke, but a sweep, peak time, duration or the profile family is out of range (the
        message names the field).
    """
    if carries_no_stroke(msg):
        return None
    return StrokeTicket(stroke=stroke_from_msg(msg), command_id=msg.command_id, requested_roll=msg.requested_roll,
                        predicted_roll=msg.predicted_roll, return_stroke=return_from_msg(msg),
                        predicted_return_roll=msg.predicted_return_roll)


def result_msg(outcome: StrokeOutcome, *, servo_model: str) -> StrokeResult:
    """The StrokeResult for one stroke's outcome, whichever rig (sim or driver) flew it; header left to the caller."""
    ticket = outcome.ticket
    return StrokeResult(command_id=ticket.command_id, status=outcome.status, reason=outcome.reason,
                        requested_roll=ticket.requested_roll, predicted_roll=ticket.predicted_roll,
                        flown_roll=outcome.flown_roll, roll_error=outcome.roll_error,
                        final_roll_rate=outcome.final_roll_rate,
                        max_wing_tracking_error=outcome.max_wing_tracking_error, servo_model=servo_model,
                        setpoints_rejected=outcome.setpoints_rejected, setpoints_clamped=outcome.setpoints_clamped,
                        setpoints_rate_limited=outcome.setpoints_rate_limited,
                        return_roll=outcome.return_roll, return_roll_rate=outcome.return_roll_rate,
                        timing_ok=bool(outcome.timing_ok), max_setpoint_gap=float(outcome.max_setpoint_gap))


def refused_msg(profile: DownstrokeProfile, *, reason: str, servo_model: str) -> StrokeResult:
    """The StrokeResult a rig publishes for a profile it will not fly (status "refused", roll fields NaN)."""
    return StrokeResult(command_id=profile.command_id, status=REFUSED, reason=reason,
                        requested_roll=profile.requested_roll, predicted_roll=profile.predicted_roll,
                        flown_roll=math.nan, roll_error=math.nan, final_roll_rate=math.nan,
                        max_wing_tracking_error=math.nan, servo_model=servo_model, return_roll=math.nan,
                        return_roll_rate=math.nan, timing_ok=False, max_setpoint_gap=math.nan)


def publish_result(publisher, msg: StrokeResult, *, stamp, logger) -> None:
    """Publish one StrokeResult with its header stamped ``stamp`` (a builtin_interfaces Time).

    A KEEP_ALL reader that takes nothing makes the write time out: that is logged (at most every 5 s) through
    ``logger``, never raised, so no reader stops a rig.
    """
    msg.header.stamp = stamp
    try:
        publisher.publish(msg)
    except Exception as error:  # noqa: BLE001 - a KEEP_ALL reader that takes nothing: the write timed out
        logger.warning(f"result of command {msg.command_id} not published: {error}", throttle_duration_sec=5.0)


# The planner's names for it: /roll_command read, /downstroke_profile written, /plan_roll served.
COMMAND_QOS = ANSWER_QOS = PLAN_SERVICE_QOS = RELIABLE_QOS


def plan_from_profile(msg: DownstrokeProfile) -> RollPlan:
    """The :class:`rollflap_ros.model.plan.RollPlan` a DownstrokeProfile carries (the inverse of
    :func:`profile_msg`, without the sampled trajectory): what a /plan_roll answer means to the model.

    Raises
    ------
    ValueError
        The profile's model (c_star, i_star, u_star) is not a valid ModelParams (the message names the field).
    """
    return RollPlan(feasible=bool(msg.feasible), reason=msg.reason, profile=msg.profile,
                    params=ModelParams(c_star=msg.c_star, i_star=msg.i_star, u_star=msg.u_star),
                    stroke_duration=msg.stroke_duration, sweep_right=msg.sweep_right, sweep_left=msg.sweep_left,
                    peak_right=msg.peak_time_right, peak_left=msg.peak_time_left,
                    requested_roll=msg.requested_roll, predicted_roll=msg.predicted_roll,
                    predicted_roll_rate=msg.predicted_roll_rate)


def cycle_profile(profile: DownstrokeProfile, *, return_plan, command_id: int) -> DownstrokeProfile:
    """A copy of the down-stroke ``profile`` with its planned return and a new command id: one whole cycle to fly.

    Parameters
    ----------
    profile : DownstrokeProfile
        The down-stroke (e.g. the planner's /plan_roll answer); left unchanged.
    return_plan : rollflap_ros.model.return_stroke.ReturnPlan
        The return after it: each wing's return duration [s], the roll it adds [rad] and the rate it leaves [rad/s].
    command_id : int
        The id the rig's StrokeResult will carry.
    """
    msg = copy.deepcopy(profile)
    msg.command_id = command_id
    msg.return_duration_right = float(return_plan.duration_right)
    msg.return_duration_left = float(return_plan.duration_left)
    msg.predicted_return_roll = float(return_plan.predicted_roll)
    msg.predicted_return_roll_rate = float(return_plan.predicted_roll_rate)
    return msg
