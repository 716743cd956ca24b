"""planner_node (node name ``planner``): requested roll angle -> asymmetric down-stroke profile.

Subscribes ``roll_command`` (RollCommand), publishes ``downstroke_profile`` (DownstrokeProfile), serves ``plan_roll``
(PlanRoll); the names are relative (``-r __ns:=/rig_a`` moves them), ``/diagnostics`` (1 Hz) is absolute. Every
command gets exactly one answer carrying its id, at once: a stroke duration whose table is not built yet is answered
"being built, retry" while a worker thread builds it (a bounded queue; beyond it "build queue full"), so answers for
built settings never wait behind a build. Commands and answers are reliable KEEP_ALL (``messages.COMMAND_QOS``,
``ANSWER_QOS``): DDS flow control instead of silent drops; a command DDS reports lost is counted on /diagnostics.
The planning itself is :class:`rollflap_ros.model.inverse.RollPlanner`; this module only wires it to ROS.
"""
from __future__ import annotations

import math
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from rollflap_ros.messages import ANSWER_QOS, COMMAND_QOS, PLAN_SERVICE_QOS, profile_msg
from rollflap_ros.model.inverse import (MAX_TRAJECTORY_POINTS, PlannerLimits, PlannerPolicy, RollPlanner,
                                        trajectory_rate)
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.zero_momentum import RULES
from rollflap_ros.node_main import spin_node
from rollflap_ros.msg import DownstrokeProfile, RollCommand
from rollflap_ros.ros_params import MODEL_PARAMS, ParamSpec, check_choices, declare, merged
from rollflap_ros.srv import PlanRoll

PLANNER_PARAMS = MODEL_PARAMS + (
    ParamSpec("max_sweep", math.radians(160.0), "largest sweep of either wing", "rad", 0.01, math.pi),
    ParamSpec("peak_time_min", 0.05, "peak-speed times are kept in [peak_time_min, 1 - peak_time_min]", "-",
              0.0, 0.45),
    ParamSpec("max_wing_speed", 0.0, "largest wing joint speed, 0 for no limit", "rad/s", 0.0, 1e4),
    ParamSpec("max_wing_accel", 0.0, "largest wing joint acceleration, 0 for no limit", "rad/s^2", 0.0, 1e7),
    ParamSpec("rule", "mirror", "how the two peak times are tied together", choices=RULES),
    ParamSpec("nominal_sweep", math.radians(90.0), "mean sweep (right + left) / 2 the planner holds", "rad",
              0.01, math.pi),
    ParamSpec("widen", True, "raise the mean sweep up to max_sweep when a request needs it"),
    ParamSpec("trajectory_rate", 500.0, "sample rate of the published JointTrajectory", "Hz", 10.0, 20000.0),
)

DIAGNOSTICS_NAME = "rollflap_ros: planner"
DIAGNOSTICS_PERIOD = 1.0  # s


def planner_from(values: dict, *, background_builds: bool = False) -> RollPlanner:
    """A RollPlanner for a set of parameter values (raises ValueError on an invalid combination).

    Parameters
    ----------
    values : dict
        Parameter values by name, as :data:`PLANNER_PARAMS` declares them (SI units, rad).
    background_builds : bool
        Build tables of new stroke durations on a worker thread (what the node does).
    """
    problem = check_choices(PLANNER_PARAMS, values)
    if problem:
        raise ValueError(problem)
    return RollPlanner(
        params=ModelParams(c_star=values["c_star"], i_star=values["i_star"], u_star=values["u_star"]),
        profile=values["profile"],
        limits=PlannerLimits(max_sweep=values["max_sweep"], peak_time_min=values["peak_time_min"],
                             max_wing_speed=values["max_wing_speed"] or None,
                             max_wing_accel=values["max_wing_accel"] or None),
        policy=PlannerPolicy(rule=values["rule"], nominal_sweep=values["nominal_sweep"], widen=values["widen"]),
        reference_duration=values["stroke_duration"],
        background_builds=background_builds,
    )


def reach_summary(planner: RollPlanner, *, stroke_duration: float) -> str:
    """The reachable roll at ``stroke_duration`` [s] as words (deg), or why there is none; never raises."""
    try:
        low, high = planner.reachable_range(stroke_duration=stroke_duration)
    except ValueError as error:
        return f"no reachable roll: {error}"
    return f"reachable roll [{math.degrees(low):.1f}, {math.degrees(high):.1f}] deg at t_f = {stroke_duration:g} s"


class PlannerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("planner", **kwargs)
        self._values = declare(self, PLANNER_PARAMS)
        self._planner = planner_from(self._values, background_builds=True)
        self._reach = reach_summary(self._planner, stroke_duration=self._values["stroke_duration"])
        self._counts = dict.fromkeys(("commands_received", "commands_answered", "commands_lost", "plan_requests",
                                      "plan_requests_answered", "answers_not_published", "answers_infeasible",
                                      "answers_retry", "internal_errors"), 0)
        self._retired = []  # counters of planners replaced by a parameter change, so that totals never go down
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._profiles = self.create_publisher(DownstrokeProfile, "downstroke_profile", ANSWER_QOS)
        self.create_subscription(RollCommand, "roll_command", self._on_command, COMMAND_QOS,
                                 event_callbacks=SubscriptionEventCallbacks(message_lost=self._on_message_lost))
        self.create_service(PlanRoll, "plan_roll", self._on_plan_roll, qos_profile=PLAN_SERVICE_QOS)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)
        self.get_logger().info(
            f"planner ready: {self._values['profile']} profile, C*={self._values['c_star']}, "
            f"I*={self._values['i_star']}, U={self._values['u_star']}; {self._reach}")

    def plan(self, command: RollCommand) -> DownstrokeProfile:
        """Answer one command; never raises, so that every command gets its answer."""
        duration = command.stroke_duration or self._values["stroke_duration"]
        try:
            plan = self._planner.plan(roll=command.roll_angle, stroke_duration=duration)
            rate = self._values["trajectory_rate"]
            if plan.has_stroke:
                rate = trajectory_rate(stroke_duration=plan.stroke_duration, rate_hz=rate,
                                       max_points=MAX_TRAJECTORY_POINTS)
            answer = profile_msg(plan, command_id=command.id, trajectory_rate=rate)
            if plan.reason.startswith("internal error"):
                self._counts["internal_errors"] += 1
                self.get_logger().error(f"command {command.id}: {plan.reason}")
        except Exception as error:  # noqa: BLE001 - a bug must still produce an answer, and be logged
            self._counts["internal_errors"] += 1
            self.get_logger().error(f"command {command.id}: planning failed: {error!r}")
            answer = DownstrokeProfile(command_id=command.id, feasible=False, reason=f"internal error: {error}",
                                       requested_roll=command.roll_angle, predicted_roll=math.nan)
        if not answer.feasible:
            self._counts["answers_infeasible"] += 1
            if "retry" in answer.reason:
                self._counts["answers_retry"] += 1
        answer.header.stamp = self.get_clock().now().to_msg()
        answer.header.frame_id = command.header.frame_id
        return answer

    def _on_command(self, command: RollCommand) -> None:
        self._counts["commands_received"] += 1
        answer = self.plan(command)
        try:
            self._profiles.publish(answer)
        except Exception as error:  # noqa: BLE001 - e.g. a KEEP_ALL reader that takes nothing: the write timed out
            self._counts["answers_not_published"] += 1
            self.get_logger().warning(f"answer to command {command.id} not published: {error}",
                                      throttle_duration_sec=5.0)
            return
        self._counts["commands_answered"] += 1

    def _on_message_lost(self, info) -> None:
        """DDS says commands were lost on the way (e.g. a KEEP_LAST publisher overwrote them before sending)."""
        self._counts["commands_lost"] += info.total_count_change
        self.get_logger().warning(f"{info.total_count_change} commands lost before they reached the planner "
                                  f"({info.total_count} so far)", throttle_duration_sec=5.0)

    def _on_plan_roll(self, request: PlanRoll.Request, response: PlanRoll.Response) -> PlanRoll.Response:
        self._counts["plan_requests"] += 1
        response.profile = self.plan(request.command)
        self._counts["plan_requests_answered"] += 1
        return response

    def _on_set_parameters(self, changes: list) -> SetParametersResult:
        values = merged(self, PLANNER_PARAMS, changes)
        try:
            planner = planner_from(values, background_builds=True)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        old, self._planner, self._values = self._planner, planner, values
        self._retired.append(old.counters())
        old.close()
        self._reach = reach_summary(planner, stroke_duration=values["stroke_duration"])
        return SetParametersResult(successful=True)

    def _publish_diagnostics(self) -> None:
        counts = self._counts
        tables = self._planner.counters()
        past = lambda name: sum(getattr(c, name) for c in self._retired)  # noqa: E731
        counts_internal = counts["internal_errors"]
        problems = []
        if counts_internal:
            problems.append(f"{counts_internal} internal errors")
        if counts["commands_lost"]:
            problems.append(f"{counts['commands_lost']} commands lost before they reached the planner")
        if counts["answers_not_published"]:
            problems.append(f"{counts['answers_not_published']} answers could not be published")
        level = (DiagnosticStatus.ERROR if counts_internal else DiagnosticStatus.WARN if problems
                 else DiagnosticStatus.OK)
        values = [*counts.items(),
                  ("tables_built", tables.tables_built + past("tables_built")),
                  ("table_builds_failed", tables.builds_failed + past("builds_failed")),
                  ("table_builds_queued", tables.builds_queued + past("builds_queued")),
                  ("table_builds_waiting", tables.builds_waiting),
                  ("table_builds_refused", tables.builds_refused + past("builds_refused")),
                  ("tables_cached", tables.tables_cached),
                  ("table_cache_size", self._planner.cache_size),
                  ("table_build_queue_size", self._planner.build_queue_size),
                  ("max_trajectory_points", MAX_TRAJECTORY_POINTS),
                  ("stroke_duration", self._values["stroke_duration"]),
                  ("reach", self._reach)]
        status = DiagnosticStatus(level=level, name=DIAGNOSTICS_NAME, hardware_id="planner",
                                  message="; ".join(problems) if problems else "ok",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(msg)

    def destroy_node(self) -> None:
        self._planner.close()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    return spin_node(PlannerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
