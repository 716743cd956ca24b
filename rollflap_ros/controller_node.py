"""controller_node (node name ``roll_controller``): fly the body to a roll angle, closed loop on ``roll_state``.

Serves the ``fly_roll`` action (rollflap_ros/action/FlyRoll). Each goal is flown as cycles, one per stroke: the
roll read from the latest ``roll_state`` samples gives the error, and the newest one the body's rate;
:func:`rollflap_ros.control.cycle.plan_cycle` plans a down-stroke (through the planner's ``plan_roll`` service)
and the return that brings the wings back to the stroke-start pose; the profile, with its return, is published on
``downstroke_profile`` (a second publisher on the rig's input, beside the planner's); the rig's ``stroke_result``
for it ends the cycle; the ``roll_state`` samples of the cycle correct the estimates of C*, I*
(:class:`rollflap_ros.control.adaptation.OnlineIdentification`), which, with ``adapt`` true, are loaded into the
planner (its standard ``<planner_node>/set_parameters`` service) before it plans again. Feedback after every cycle;
``/diagnostics`` at 1 Hz. Names are relative (``-r __ns:=/rig_a`` moves them), ``/diagnostics`` is absolute.

How a goal ends (FlyRoll result ``reason``):

- "reached" (succeeded): |target - roll| <= tolerance and |roll rate| <= ``rate_tolerance``, measured on a fresh
  ``roll_state`` before each cycle (a goal already reached at the start flies nothing), and the body, coasting on at
  that rate, still within the tolerance ``hold_time`` later as the controller's model predicts; and then measured:
  every reading of every ``roll_state`` over ``hold_time`` of rig time within the tolerance (by its uncertainty), the
  last passing this check again (:func:`rollflap_ros.control.goal.hold_check`). A reading outside means not reached:
  the goal flies on (within max_strokes). The roll is read
  from a least-squares line through the last ``ROLL_WINDOW`` (0.05 s) of samples, at the newest one; the error must
  be inside the tolerance by ``REACHED_SIGMAS`` (3) standard errors of that reading (and of a relative goal's
  origin), so that encoder noise at the tolerance's edge is not taken for a reached goal. A noise-free rig has no
  margin; a 500 Hz rig with 0.0005 rad of noise has about 0.0006 rad (0.03 deg).
- "max_strokes reached" (aborted).
- "canceled" (canceled): a cancel request ends the goal after the stroke in the air (the rig finishes it and its
  return, so the wings are back at the stroke-start pose), or at once when none is.
- "preempted by a newer goal" (aborted): a newer goal ends the running one the same way, then runs.
- a malformed goal is accepted and aborted at once with the reason, so that the client sees why: a target that is
  not finite; a tolerance, max_strokes or stroke_duration that is neither 0 (this node's parameter of that name)
  nor within the range of that parameter (``control.goal.TOLERANCE_RANGE``, ``MAX_STROKES_RANGE``,
  ``model.kinematics.STROKE_DURATION_RANGE``). A finite target of any size is well-formed (it flies max_strokes).
- anything else that stops it (aborted): no ``roll_state`` within ``roll_state_timeout``, no planner or no answer
  within ``planner_timeout``, a cycle the model cannot plan, no StrokeResult within ``result_timeout``, a stroke whose
  status is not "flown" (its status and reason), a rig that flies no planned return (a StrokeResult whose
  ``return_roll`` is not finite: the sim with ``trial_from_rest`` true) or re-centres the body between strokes (a
  roll step between two readings at rest that the body's rate cannot explain,
  :func:`~rollflap_ros.control.continuity.recentring`), both after the first stroke that shows it; more than one publisher on ``roll_state`` (also a WARN on
  /diagnostics), a roll reading that is not finite, the node shutting down. A result's roll and error are finite or
  NaN.

Never hung, never fooled. Every wait ends by its timeout, a cancel (or a newer goal) or shutdown: a wait for a
``roll_state`` stamped at or after an instant also ends, while states keep coming, after
:func:`~rollflap_ros.control.timing.wait_limit` (``roll_state_timeout`` plus the rig time still to come at half real
time); a cancel ends every wait in which no stroke is in the air. A StrokeResult counts only if
:func:`~rollflap_ros.control.timing.result_problem` finds nothing wrong: the id of the stroke in the air, stamped
between the rig time of the profile's publication and ``RESULT_STAMP_MARGIN`` after the newest ``roll_state`` (the
sim stamps it with its physics time, the driver with its clock now); one stamped further ahead than that is judged again
as roll_state catches up (a fast sim's clock runs ahead of a lagging reader) and counted as ignored if it never fits;
any other is counted (``results_ignored``) and ignored, and the wait for the real one goes on within
``result_timeout``. The action's goal, cancel and result
services are reliable and KEEP_ALL (the default keeps the last 10 requests not yet taken and drops the rest: a burst
of 200 goals went 178 unanswered); the server holds :data:`MAX_GOALS_HELD` goals and rejects any beyond them at
once (``goals_rejected``).

Command ids: the controller's profiles carry ids ``COMMAND_ID_BASE + n`` (n counts this process's cycles, modulo
2**30), clear of the small ids people and scripts use on ``roll_command``; a StrokeResult is matched by its id. Two
controllers on one rig would share the range: run one per namespace.

Timing (:mod:`rollflap_ros.control.timing`). The body coasts on while a cycle is fitted and planned (seconds), so
each cycle is planned for the state the controller's model predicts a lead of rig time (roll_state stamps) after its
measurement, and published when roll_state reaches that time less the rig's measured start delay; a plan that misses
its start is planned again, at most 3 times. The samples of each cycle, from just before its wings move to just after
its result, are what the estimator is given; the fit runs before the next measurement, and leaves out a cycle whose
samples the model cannot explain (``cycles_left_out`` in /diagnostics, and a warning). A cycle whose StrokeResult
says it was not played on time (``timing_ok`` false: the host's stream stalled) is counted (``cycles_late``) and
warned about, and stays in the fit: its samples are the measured wings and roll, a true record of the bent stroke.

Speed limit. Every return the controller plans obeys the planner's ``max_wing_speed`` (0: none), read from the
planner (``<planner_node>/get_parameters``) before a goal's first cycle: one source for the down-stroke's sweep cap and the
return's speed, which the hil and hardware launch files set from the calibration the driver enforces. A wing's
return is never shorter than 2 Δφ / max_wing_speed; a cycle whose ``return_duration`` is too short for its sweep
is refused with the reason (the goal aborts: "the cycle could not be planned: return duration ... is too short for
max_wing_speed ..."), never flown slowed. No answer from the planner within ``planner_timeout`` aborts the goal.

Relative goals are measured from the roll read (as above) at the latest ``roll_state`` when the goal is accepted.
The controller's estimates persist across goals and are reset to ``c_star``/``i_star``/``u_star`` when one of those
(or ``stroke_duration``) is set. With ``adapt`` true, the planner gets c_star, i_star, u_star and stroke_duration (the
one u_star refers to), only those that differ from its own, before each goal's first cycle and whenever the
estimates change.
The control itself is :mod:`rollflap_ros.control`; this module only wires it to ROS.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.validate_node_name import validate_node_name

from rollflap_ros.action import FlyRoll
from rollflap_ros.control.adaptation import OnlineIdentification
from rollflap_ros.control.continuity import recentring
from rollflap_ros.control.cycle import coast, plan_cycle
from rollflap_ros.control.goal import (MAX_STROKES_RANGE, TOLERANCE_RANGE, GoalSettings, goal_settings, hold_check,
                                       reached)
from rollflap_ros.control.timing import (CYCLE_MARGIN, RESULT_STAMP_MARGIN, CycleTiming, result_problem, roll_line,
                                         wait_limit)
from rollflap_ros.domain.outcome import FLOWN
from rollflap_ros.messages import ANSWER_QOS, PLAN_SERVICE_QOS, RELIABLE_QOS, cycle_profile, plan_from_profile
from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE
from rollflap_ros.model.params import ModelParams
from rollflap_ros.msg import DownstrokeProfile, RollCommand, RollState, StrokeResult
from rollflap_ros.node_main import spin_node
from rollflap_ros.ros_params import MODEL_PARAMS, ParamSpec, check_choices, declare, merged
from rollflap_ros.srv import PlanRoll

# The model parameters are the controller's start estimates (profile is the planner's business: the down-stroke's
# family decides the return's).
ESTIMATE_PARAMS = frozenset(("c_star", "i_star", "u_star", "stroke_duration"))
CONTROLLER_PARAMS = tuple(spec for spec in MODEL_PARAMS if spec.name in ESTIMATE_PARAMS) + (
    ParamSpec("tolerance", math.radians(0.5), "a goal's tolerance on abs(target - roll) when it gives 0", "rad",
              *TOLERANCE_RANGE),
    ParamSpec("rate_tolerance", 0.005, "a goal is reached only with abs(roll rate) at most this", "rad/s", 1e-6, 10.0),
    ParamSpec("hold_time", 1.0, "a goal is reached only if the measured roll stays within the tolerance this long "
              "(rig time), as the model predicts for the coasting body", "s", 0.0, 60.0),
    ParamSpec("max_strokes", 10, "a goal's most strokes when it gives 0", "", *MAX_STROKES_RANGE),
    ParamSpec("return_duration", 0.3, "the longer wing's return stroke duration", "s", *STROKE_DURATION_RANGE),
    ParamSpec("result_timeout", 10.0, "longest wait for a stroke's StrokeResult after its profile", "s", 0.1, 600.0),
    ParamSpec("roll_state_timeout", 2.0, "longest wait for a fresh roll_state", "s", 0.01, 600.0),
    ParamSpec("planner_timeout", 10.0, "longest wait for a planner answer (its retries included)", "s", 0.1, 600.0),
    ParamSpec("planner_node", "planner", "node name of the planner whose parameters adapt sets (relative: in this "
              "node's namespace) (start-up only)", read_only=True),
    ParamSpec("adapt", True, "load the estimates into the planner before planning; false: never change the "
              "planner's model (the estimates are still reported)"),
)

DIAGNOSTICS_NAME = "rollflap_ros: controller"
DIAGNOSTICS_PERIOD = 1.0  # s
# Ids of the controller's profiles: from 2**30 on, far above the ids people and scripts give RollCommands.
COMMAND_ID_BASE = 0x40000000
# Depth of the roll_state reader's queue [messages]: 2 s of a 500 Hz stream, as the recorder keeps (sensor-data QoS
# keeps 5: a reader busy for 10 ms would lose states, and the identification needs every one).
STATE_QUEUE = 1000
# Longest buffer of roll_state samples (at 500 Hz, 200 s).
MAX_SAMPLES = 100_000
# A rig without a rate measurement: the rate is the roll's slope over this long [s].
RATE_WINDOW = 0.02
# The roll at an instant is read from a line through the samples of this long before it [s] (at 500 Hz, 25 samples:
# about 0.4 of one sample's noise), and a goal is reached only with the error inside the tolerance by this many
# standard errors of that reading (and of a relative goal's origin).
ROLL_WINDOW = 0.05
REACHED_SIGMAS = 3.0
# Pause between two planner requests answered "retry" (a table being built) [s].
RETRY_PAUSE = 0.05
# Poll period of the goal thread's waits [s]: how soon it notices a cancel, a newer goal or the node's exit.
POLL = 0.02
# How often a goal holding still asks the graph how many nodes publish roll_state [s] (and before every cycle).
SOURCES_CHECK = 0.1
# Plans of one cycle that may miss their start time before the last one flies late.
PLAN_ATTEMPTS = 3
# Changes of the estimates smaller than these (relative for C* and U, absolute for I*) are not loaded into the
# planner. A reload rebuilds its tables and reach (2-4 s on a loaded 2-core machine, while the body coasts on), and
# the planner's model only picks the down-stroke a request maps to: each cycle is root-found and predicted with the
# controller's own estimates, and its return arrests what the down-stroke leaves.
RELOAD_RELATIVE, RELOAD_I_STAR = 0.02, 0.01
# Worker threads: a flying goal, a goal waiting for it, the subscriptions, service answers and the action server.
EXECUTOR_THREADS = 8
# Goals the server holds at once (accepted, without a result yet): the one flying and a few waiting for it, each of
# which a newer one preempts within POLL. A goal beyond them is rejected at once (``goals_rejected``): every request
# is answered, and waiting goals never take all of EXECUTOR_THREADS.
MAX_GOALS_HELD = 4
# The action's goal, cancel and result services: reliable and KEEP_ALL, so that a burst of requests is queued, not
# overwritten (the default, keep-last 10, drops all but the last 10 requests not yet taken).
ACTION_SERVICE_QOS = RELIABLE_QOS

REACHED = "reached"
MAX_STROKES = "max_strokes reached"
CANCELED = "canceled"
PREEMPTED = "preempted by a newer goal"
SHUTTING_DOWN = "the controller is shutting down"


@dataclass(frozen=True)
class _Sample:
    seq: int           # arrival order
    t: float           # header stamp [s]
    roll: float        # rad
    roll_rate: float   # rad/s
    wing_right: float  # rad
    wing_left: float   # rad
    roll_stderr: float = 0.0  # rad: standard error of ``roll`` when it is read from a line through recent samples


class _StateReader:
    """The roll_state subscription on a node and executor thread of its own (as the recorder's), so that the states
    are taken as they come whatever the controller's executor is busy with: every one of them, in order, at once.

    Sensor-data QoS (best effort, volatile, what the rigs offer) with a deeper queue (:data:`STATE_QUEUE`).
    """

    def __init__(self, *, topic: str, callback: Callable[[RollState], None], context) -> None:
        # No global arguments: the topic comes resolved (remaps, namespace) from the controller, and a process-wide
        # ``__node:=`` remap must not give this node the controller's name.
        self._node = rclpy.create_node("_roll_controller_state", context=context, use_global_arguments=False,
                                       start_parameter_services=False)
        qos = QoSProfile(history=qos_profile_sensor_data.history, depth=STATE_QUEUE,
                         reliability=qos_profile_sensor_data.reliability,
                         durability=qos_profile_sensor_data.durability)
        self._node.create_subscription(RollState, topic, callback, qos)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self._node)
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="roll_controller_state", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._closed.is_set() and self._executor.context.ok():
                self._executor.spin_once(timeout_sec=POLL)
        except Exception:  # noqa: BLE001 - the context went down under us (shutdown): nothing left to read
            pass

    def close(self) -> None:
        self._closed.set()
        self._thread.join(timeout=1.0)
        self._executor.remove_node(self._node)
        self._node.destroy_node()


NO_RETURN = ("the rig did not fly the planned return (its StrokeResult's return_roll is not finite): it re-centres "
             "between strokes or flies no returns; the closed loop needs a continuous rig (sim_node: "
             "trial_from_rest:=false)")


class _GoalEnded(Exception):
    """Ends a goal from deep inside a cycle: ``reason`` is its result's reason; ``flown``: the cycle's stroke was
    flown (it counts in the result's ``strokes``)."""

    def __init__(self, reason: str, *, flown: bool = False) -> None:
        super().__init__(reason)
        self.reason, self.flown = reason, flown


def _double(name: str, value: float) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)))


class ControllerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("roll_controller", **kwargs)
        self._values = declare(self, CONTROLLER_PARAMS)
        planner = self._values["planner_node"]
        try:
            validate_node_name(planner.rsplit("/", 1)[-1])
        except Exception as error:  # noqa: BLE001 - rclpy raises its own InvalidNodeNameException
            raise ValueError(f"planner_node must be a node name, got {planner!r}: {error}") from error
        self._cond = threading.Condition()
        self._samples: deque[_Sample] = deque(maxlen=MAX_SAMPLES)
        self._seq = 0
        self._results: OrderedDict[int, tuple[StrokeResult, int]] = OrderedDict()  # id -> (result, states seen)
        self._expected: tuple[int, float] | None = None  # the stroke in the air: (command id, rig time published)
        # Results of the stroke in the air stamped ahead of the newest roll_state by more than the margin: judged again
        # as roll_state catches up (a fast sim's clock runs ahead of a lagging reader), ignored when the wait ends.
        self._early: list[tuple[StrokeResult, float]] = []
        self._held = 0  # goals accepted and without a result yet
        self._cycles = 0
        self._newest = None          # the goal handle accepted last: every older goal ends at its next check
        self._flying = threading.Lock()  # held by the goal that flies
        self._accepted_roll: dict = {}   # goal id -> the roll reading (_Sample) at acceptance
        self._stopping = threading.Event()   # SIGINT/SIGTERM: no new stroke
        self._destroyed = threading.Event()  # the node is going: no more waiting
        self._loaded: dict[str, float] = {}  # what the planner was last told (adapt)
        self._timing = CycleTiming()  # the lead and the rig's start delay, learnt cycle by cycle
        self._estimator = self._new_estimator(self._values)
        self._counts = dict.fromkeys(("goals_accepted", "goals_succeeded", "goals_aborted", "goals_canceled",
                                      "goals_preempted", "goals_malformed", "strokes_flown", "planner_updates",
                                      "planner_updates_refused", "internal_errors", "goals_rejected",
                                      "results_ignored", "cycles_late"), 0)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        group = ReentrantCallbackGroup()
        self._profiles = self.create_publisher(DownstrokeProfile, "downstroke_profile", ANSWER_QOS)
        self._state_topic = self.resolve_topic_name("roll_state")
        self._state_reader = _StateReader(topic=self._state_topic, callback=self._on_roll_state,
                                          context=self.context)
        self.create_subscription(StrokeResult, "stroke_result", self._on_result, RELIABLE_QOS, callback_group=group)
        self._plan_client = self.create_client(PlanRoll, "plan_roll", qos_profile=PLAN_SERVICE_QOS,
                                               callback_group=group)
        self._set_client = self.create_client(SetParameters, f"{planner}/set_parameters", callback_group=group)
        self._get_client = self.create_client(GetParameters, f"{planner}/get_parameters", callback_group=group)
        self._action = ActionServer(self, FlyRoll, "fly_roll", execute_callback=self._execute,
                                    goal_callback=self._on_goal, handle_accepted_callback=self._on_accepted,
                                    cancel_callback=lambda request: CancelResponse.ACCEPT, callback_group=group,
                                    goal_service_qos_profile=ACTION_SERVICE_QOS,
                                    cancel_service_qos_profile=ACTION_SERVICE_QOS,
                                    result_service_qos_profile=ACTION_SERVICE_QOS)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, callback_group=group)
        e = self._estimator.estimates
        self.get_logger().info(f"roll_controller ready: estimates C*={e.c_star:g}, I*={e.i_star:g}, U={e.u_star:g}; "
                               f"planner {planner} ({'adapted' if self._values['adapt'] else 'left as it is'})")

    # --- parameters
    @staticmethod
    def _new_estimator(values: dict) -> OnlineIdentification:
        return OnlineIdentification(c_star=values["c_star"], i_star=values["i_star"], u_star=values["u_star"],
                                    stroke_duration=values["stroke_duration"])

    def _on_set_parameters(self, changes: list) -> SetParametersResult:
        problem = check_choices(CONTROLLER_PARAMS, merged(self, CONTROLLER_PARAMS, changes))
        return SetParametersResult(successful=problem is None, reason=problem or "")

    def _on_parameters_set(self, parameters: list) -> None:
        values = {spec.name: self.get_parameter(spec.name).value for spec in CONTROLLER_PARAMS}
        with self._cond:
            if any(values[name] != self._values[name] for name in ESTIMATE_PARAMS):
                self._estimator = self._new_estimator(values)  # new start estimates: what was learnt is dropped
            self._values = values

    # --- inputs
    def _on_roll_state(self, msg: RollState) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        with self._cond:
            self._seq += 1
            self._samples.append(_Sample(seq=self._seq, t=stamp, roll=msg.roll, roll_rate=msg.roll_rate,
                                         wing_right=msg.wing_right, wing_left=msg.wing_left))
            self._cond.notify_all()

    def _on_result(self, msg: StrokeResult) -> None:
        if msg.command_id < COMMAND_ID_BASE:
            return  # a stroke somebody else commanded
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        with self._cond:
            expected_id, published = self._expected if self._expected is not None else (None, math.nan)
            newest = self._samples[-1].t if self._samples else math.nan
            problem = result_problem(command_id=msg.command_id, stamp=stamp, expected_id=expected_id,
                                     published=published, newest=newest)
            if problem and not result_problem(command_id=msg.command_id, stamp=stamp, expected_id=expected_id,
                                              published=published, newest=math.inf):
                self._early.append((msg, stamp))  # only ahead of the roll_state read so far: judged again later
                self._cond.notify_all()
                return
            if problem:
                self._counts["results_ignored"] += 1
            else:
                self._results[msg.command_id] = (msg, self._seq)
                self._expected = None  # one result per stroke
                while len(self._results) > 100:  # answers nobody waits for any more
                    self._results.popitem(last=False)
                self._cond.notify_all()
        if problem:
            self.get_logger().warning(f"StrokeResult ignored ({msg.status}): {problem}", throttle_duration_sec=1.0)

    # --- the action
    def _on_goal(self, goal) -> GoalResponse:
        """Accept a goal while the server holds fewer than :data:`MAX_GOALS_HELD`; reject it at once otherwise."""
        with self._cond:
            if self._held >= MAX_GOALS_HELD:
                self._counts["goals_rejected"] += 1
                return GoalResponse.REJECT
            self._held += 1  # given back when the goal ends (_execute)
            return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle) -> None:
        with self._cond:
            self._counts["goals_accepted"] += 1
            latest = self._reading(self._samples[-1]) if self._samples else None
            self._accepted_roll[bytes(goal_handle.goal_id.uuid)] = latest
            self._newest = goal_handle
            self._cond.notify_all()
        goal_handle.execute()

    def _execute(self, goal_handle) -> FlyRoll.Result:
        """One goal, in a thread of the executor's pool: wait for the older goal to land, then fly."""
        state = {"strokes": 0, "roll": math.nan, "error": math.nan}
        try:
            while not self._flying.acquire(timeout=POLL):
                if self._newest is not goal_handle or self._stopping.is_set() or goal_handle.is_cancel_requested:
                    raise _GoalEnded(self._why_stop(goal_handle) or PREEMPTED)
            try:
                return self._fly(goal_handle, state)
            finally:
                self._flying.release()
        except _GoalEnded as end:
            state["strokes"] += end.flown
            return self._end(goal_handle, state, end.reason)
        except Exception as error:  # noqa: BLE001 - every goal ends with a result, a defect included
            with self._cond:
                self._counts["internal_errors"] += 1
            self.get_logger().error(f"goal failed: {error!r}")
            return self._end(goal_handle, state, f"internal error: {error!r}")
        finally:
            with self._cond:
                self._accepted_roll.pop(bytes(goal_handle.goal_id.uuid), None)
                self._held -= 1

    def _why_stop(self, goal_handle) -> str:
        """Why the goal must end before its next stroke ("" if it may fly on)."""
        if goal_handle.is_cancel_requested:
            return CANCELED
        if self._newest is not goal_handle:
            return PREEMPTED
        if self._stopping.is_set():
            return SHUTTING_DOWN
        return ""

    def _fly(self, goal_handle, state: dict) -> FlyRoll.Result:
        with self._cond:
            values = dict(self._values)
        try:
            goal = goal_settings(goal_handle.request, tolerance=values["tolerance"], max_strokes=values["max_strokes"],
                                 stroke_duration=values["stroke_duration"])
        except ValueError as error:
            with self._cond:
                self._counts["goals_malformed"] += 1
            raise _GoalEnded(f"malformed goal: {error}") from None
        target, origin_stderr = goal.target_roll, 0.0
        if goal.relative:
            with self._cond:
                origin = self._accepted_roll.get(bytes(goal_handle.goal_id.uuid))
            if origin is None or not math.isfinite(origin.roll):  # no roll_state yet (or no roll): the next one
                origin = self._now(values)
            target += origin.roll
            origin_stderr = origin.roll_stderr
        self._loaded = {}  # someone may have changed the planner since the last goal: tell it again
        stop = lambda: self._why_stop(goal_handle)  # noqa: E731
        while True:
            sample = self._now(values, interrupt=stop)
            error = target - sample.roll
            state.update(roll=sample.roll, error=error)
            uncertainty = REACHED_SIGMAS * math.hypot(sample.roll_stderr, origin_stderr)
            if self._holds(error=error, roll_rate=sample.roll_rate, goal=goal, values=values,
                           uncertainty=uncertainty):
                ending = self._hold(start=sample, target=target, goal=goal, values=values,
                                    origin_stderr=origin_stderr, state=state, stop=stop)
                if ending:
                    return self._end(goal_handle, state, ending)
                # the measured roll left the tolerance: not reached, fly on
            why = self._why_stop(goal_handle)
            if why:
                return self._end(goal_handle, state, why)
            if state["strokes"] >= goal.max_strokes:
                return self._end(goal_handle, state, MAX_STROKES)
            after, predicted = self._cycle(target=target, goal=goal, values=values,
                                           stop=lambda: self._why_stop(goal_handle))
            state["strokes"] += 1
            with self._cond:
                estimates = self._estimator.estimates
            feedback = FlyRoll.Feedback(stroke=state["strokes"], roll=after.roll, roll_rate=after.roll_rate,
                                        error=target - after.roll, predicted_roll=predicted,
                                        c_star_estimate=estimates.c_star, i_star_estimate=estimates.i_star)
            goal_handle.publish_feedback(feedback)

    def _holds(self, *, error: float, roll_rate: float, goal: GoalSettings, values: dict,
               uncertainty: float) -> bool:
        with self._cond:
            estimates = self._estimator.estimates
        params = estimates.with_stroke_duration(duration=goal.stroke_duration,
                                                reference_duration=values["stroke_duration"])
        return reached(goal=goal, error=error, roll_rate=roll_rate, rate_tolerance=values["rate_tolerance"],
                       hold_time=values["hold_time"], params=params, uncertainty=uncertainty)

    def _hold(self, *, start: _Sample, target: float, goal: GoalSettings, values: dict, origin_stderr: float,
              state: dict, stop: Callable[[], str]) -> str:
        """Watch the measured roll for ``hold_time`` [s of rig time] from ``start``, a reading at which the goal looks
        reached (:func:`~rollflap_ros.control.goal.reached`).

        Every reading (:meth:`_reading`) of every roll_state over the hold must be within the tolerance by its
        uncertainty (:func:`~rollflap_ros.control.goal.hold_check`), and the last one must pass ``reached`` again
        (so that the body, coasting on, stays within the tolerance for a client that reads roll_state after the
        result). Returns REACHED (``state`` set from the last reading), "" when a reading left the tolerance (the
        goal flies on), or why the goal must end (a cancel, a newer goal, shutdown; no stroke is in the air).
        """
        hold_time = values["hold_time"]
        times, errors, margins = [start.t], [target - start.roll], [
            REACHED_SIGMAS * math.hypot(start.roll_stderr, origin_stderr)]
        after, last = start.seq, start
        deadline = time.monotonic() + wait_limit(timeout=values["roll_state_timeout"], not_before=start.t + hold_time,
                                                 newest=start.t)
        began = checked = time.monotonic()
        while True:
            if self._wait_sample(after=after, not_before=None, timeout=values["roll_state_timeout"],
                                 interrupt=stop) is None:
                return stop()
            if time.monotonic() - checked >= SOURCES_CHECK:
                self._check_sources()
                checked = time.monotonic()
            with self._cond:
                new = []
                for s in reversed(self._samples):
                    if s.seq <= after:
                        break
                    new.append(s)
                readings = [self._reading(s) for s in reversed(new)]
            after = new[0].seq
            for reading in readings:
                times.append(reading.t)
                errors.append(target - reading.roll)
                margins.append(REACHED_SIGMAS * math.hypot(reading.roll_stderr, origin_stderr))
            last = readings[-1]
            hold = hold_check(t=np.array(times), error=np.array(errors), uncertainty=np.array(margins),
                              tolerance=goal.tolerance, hold_time=hold_time)
            if hold.left:
                self.get_logger().info(f"not reached: the roll left the tolerance {hold.span:.3f} s into the hold "
                                       f"(error {math.degrees(errors[-1]):+.3f} deg); flying on")
                return ""
            if hold.done:
                break
            if time.monotonic() > deadline:
                raise _GoalEnded(f"roll_state did not cover the hold of {hold_time:g} s within "
                                 f"{deadline - began:.3g} s (stamps from {start.t:.3f} s to {last.t:.3f} s)")
        state.update(roll=last.roll, error=target - last.roll)
        if not (math.isfinite(last.roll_rate) and self._holds(
                error=target - last.roll, roll_rate=last.roll_rate, goal=goal, values=values, uncertainty=margins[-1])):
            self.get_logger().info(f"not reached: after the hold, roll rate {last.roll_rate:+.4f} rad/s would take the "
                                   f"body out of the tolerance; flying on")
            return ""
        return REACHED

    def _check_sources(self) -> None:
        """End the goal if more than one node publishes roll_state (another rig, a spoofer): whose roll is it?"""
        count = self.count_publishers(self._state_topic)
        if count > 1:
            raise _GoalEnded(f"{count} publishers on {self._state_topic}: the roll is not one rig's measurement")

    def _now(self, values: dict, *, interrupt: Callable[[], str] | None = None) -> _Sample:
        """The body as it is now: the reading (:meth:`_reading`) at a roll_state that arrived after this call.
        ``interrupt()`` giving a reason ends the goal with it (call only when no stroke is in the air)."""
        self._check_sources()
        sample = self._wait_sample(after=self._seq_now(), not_before=None, timeout=values["roll_state_timeout"],
                                   interrupt=interrupt)
        if sample is None:
            raise _GoalEnded(interrupt())
        self._check_sources()
        if not math.isfinite(sample.roll):
            raise _GoalEnded(f"roll_state carries no finite roll ({sample.roll!r}): the controller needs the body's "
                             f"roll (a rig with a roll encoder)")
        with self._cond:
            reading = self._reading(sample)
        if not math.isfinite(reading.roll):
            raise _GoalEnded(f"the roll read from the recent roll_states is not finite ({reading.roll!r})")
        if not math.isfinite(reading.roll_rate):
            raise _GoalEnded("roll_state carries no finite roll_rate and too few recent states to estimate one")
        return reading

    def _reading(self, sample: _Sample) -> _Sample:
        """``sample`` with its roll read from a line through the samples of the last :data:`ROLL_WINDOW` s (and its
        standard error; the sample as it is with too few of them), and, for a rig that measures no rate (NaN), the
        slope of its roll over the last :data:`RATE_WINDOW` s. Call with the lock held."""
        recent = []
        for s in reversed(self._samples):  # arrival order is stamp order: from the newest back to the window's start
            if s.t < sample.t - ROLL_WINDOW:
                break
            recent.append((s.t, s.roll))
        recent = np.array(recent).reshape(-1, 2)
        line = roll_line(t=recent[:, 0], roll=recent[:, 1], at=sample.t, window=ROLL_WINDOW)
        if line is not None:
            sample = replace(sample, roll=line.roll, roll_stderr=line.roll_stderr)
        if not math.isfinite(sample.roll_rate):
            slope = roll_line(t=recent[:, 0], roll=recent[:, 1], at=sample.t, window=RATE_WINDOW)
            sample = replace(sample, roll_rate=math.nan if slope is None else slope.rate)
        return sample

    def _cycle(self, *, target: float, goal: GoalSettings, values: dict,
               stop: Callable[[], str]) -> tuple[_Sample, float]:
        """Plan, fly and learn from one down-stroke and its return; the first fresh sample after it and the roll the
        model predicted for the cycle [rad]. Until the profile is published, ``stop()`` (a reason) ends the goal: no
        stroke is in the air yet.

        The body coasts while the cycle is planned (at U = 0 a rate decays only as 1/t), so the cycle is planned for
        the state the model predicts at a start :class:`~rollflap_ros.control.timing.CycleTiming` gives.
        """
        with self._cond:
            estimator = self._estimator
        reference = values["stroke_duration"]
        if "max_wing_speed" not in values:  # the goal's first cycle: its speed limit is the planner's now
            values["max_wing_speed"] = self._planner_speed_limit(timeout=values["planner_timeout"])
        if values["adapt"]:
            self._load_planner(estimator.estimates, reference=reference, timeout=values["planner_timeout"])
        params = estimator.estimates.with_stroke_duration(duration=goal.stroke_duration, reference_duration=reference)
        command_id = COMMAND_ID_BASE + self._cycles % COMMAND_ID_BASE
        self._cycles += 1
        answers: list[tuple[object, DownstrokeProfile]] = []

        def plan_down(roll: float):
            msg = self._plan(roll=roll, stroke_duration=goal.stroke_duration, command_id=command_id,
                             timeout=values["planner_timeout"])
            try:
                plan = plan_from_profile(msg)
            except ValueError as problem:
                raise _GoalEnded(f"the planner's answer has no valid model: {problem}") from None
            answers.append((plan, msg))
            return plan

        for attempt in range(PLAN_ATTEMPTS):
            if attempt and stop():
                raise _GoalEnded(stop())
            started = time.monotonic()
            sample = self._now(values, interrupt=stop)
            lead = self._timing.lead
            coasted, start_rate = coast(params=params, stroke_duration=goal.stroke_duration,
                                        roll_rate=sample.roll_rate, duration=lead)
            error = target - (sample.roll + coasted)
            try:
                cycle = plan_cycle(plan_down=plan_down, params=params, stroke_duration=goal.stroke_duration,
                                   error=error, roll_rate=start_rate, return_duration=values["return_duration"],
                                   max_wing_speed=values["max_wing_speed"])
            except ValueError as problem:  # e.g. a return the model's ranges refuse
                raise _GoalEnded(f"the cycle could not be planned: {problem}") from None
            if not cycle.feasible:
                raise _GoalEnded(cycle.reason)
            publish_at = self._timing.publish_time(measured_at=sample.t, lead=lead)
            with self._cond:
                took = self._samples[-1].t - sample.t  # the planning, in rig time
            if self._timing.planned(took=took, lead=lead):
                break
            self.get_logger().debug(f"cycle {command_id}: planned in {took:.3f} s of rig time, past its start "
                                    f"{lead:.3f} s after the measurement; planned again (attempt {attempt + 2})")
        planned = time.monotonic()
        down = next(msg for plan, msg in answers if plan is cycle.down)
        profile = cycle_profile(down, return_plan=cycle.return_plan, command_id=command_id)
        if self._profiles.get_subscription_count() == 0:
            raise _GoalEnded("no rig: nothing subscribes to downstroke_profile")
        why = stop()
        if not why:
            self._wait_sample(after=sample.seq, not_before=publish_at, timeout=values["roll_state_timeout"],
                              interrupt=stop)
            why = stop()
        if why:
            raise _GoalEnded(why)
        profile.header.stamp = self.get_clock().now().to_msg()
        with self._cond:
            published = self._samples[-1].t  # rig time of the publication
            self._expected = (command_id, published)  # the only StrokeResult that counts from now on
        try:
            self._profiles.publish(profile)
        except Exception as error:  # noqa: BLE001 - a KEEP_ALL reader that takes nothing: the write timed out
            raise _GoalEnded(f"the profile could not be published: {error}") from None
        try:
            result, seq = self._wait_result(command_id, timeout=values["result_timeout"])
        finally:
            with self._cond:
                self._expected = None
        if result.status != FLOWN:
            raise _GoalEnded(f"stroke {result.status}: {result.reason}")
        with self._cond:
            self._counts["strokes_flown"] += 1
        if not (math.isfinite(result.return_roll) and math.isfinite(result.return_roll_rate)):
            raise _GoalEnded(NO_RETURN, flown=True)
        result_stamp = result.header.stamp.sec + 1e-9 * result.header.stamp.nanosec  # checked: _on_result
        fresh = self._wait_sample(after=seq, not_before=result_stamp + CYCLE_MARGIN,
                                  timeout=values["roll_state_timeout"])
        flown = time.monotonic()
        self._check_sources()  # before the fit: a second source's states must not teach the estimates
        with self._cond:
            readings = np.array([(s.t, s.roll, s.roll_rate, s.wing_right, s.wing_left) for s in self._samples
                                 if sample.t <= s.t <= fresh.t]).reshape(-1, 5)
        recentred = recentring(t=readings[:, 0], roll=readings[:, 1], roll_rate=readings[:, 2],
                               wing_right=readings[:, 3], wing_left=readings[:, 4])
        if recentred:  # every stroke would start from rest at 0: no cycle brings the body closer
            self.get_logger().warning(recentred, throttle_duration_sec=5.0)
            raise _GoalEnded(recentred, flown=True)
        with self._cond:
            flight = np.array([(s.t, s.wing_right, s.wing_left) for s in self._samples
                               if published <= s.t <= fresh.t]).reshape(-1, 3)
        begin = self._timing.flown(published=published, t=flight[:, 0], wing_right=flight[:, 1],
                                   wing_left=flight[:, 2])
        with self._cond:
            window = [s for s in self._samples if begin <= s.t <= fresh.t and math.isfinite(s.roll)]
        if not result.timing_ok:
            # The rig was sent a bent stroke: the cycle did not fly as planned. Its samples stay in the fit: they are
            # what the wings and the body did, measured (roll_state), which is what the fit needs.
            with self._cond:
                self._counts["cycles_late"] += 1
            self.get_logger().warning(f"cycle {command_id}: not played on time (a setpoint gap of "
                                      f"{result.max_setpoint_gap * 1e3:.1f} ms): it did not fly as planned")
        if len(window) >= 2:
            columns = np.array([(s.t, s.roll, s.wing_right, s.wing_left, s.roll_rate) for s in window])
            try:
                estimator.add(t=columns[:, 0], roll=columns[:, 1], wing_right=columns[:, 2],
                              wing_left=columns[:, 3], roll_rate=columns[:, 4])
                rejected = estimator.rejected
                estimator.update()
                if estimator.rejected > rejected:
                    self.get_logger().warning(f"cycle {command_id}: a cycle the model cannot explain was left out "
                                              f"of the fit: {estimator.note}")
            except Exception as problem:  # noqa: BLE001 - a failed fit keeps the estimates; the goal flies on
                with self._cond:
                    self._counts["internal_errors"] += 1
                self.get_logger().error(f"cycle {command_id}: fitting the estimates failed: {problem!r}")
        self.get_logger().debug(
            f"cycle {command_id}: from roll {sample.roll:+.4f} rad at {sample.roll_rate:+.4f} rad/s, coasting "
            f"{lead:.3f} s to {sample.roll + coasted:+.4f} at {start_rate:+.4f}: error {error:+.4f} rad; down "
            f"{profile.predicted_roll:+.4f} rad (flown {result.flown_roll:+.4f}, end rate "
            f"{result.final_roll_rate:+.4f}), return {profile.predicted_return_roll:+.4f} rad (flown "
            f"{result.return_roll:+.4f}, end rate {result.return_roll_rate:+.4f}); cycle {cycle.predicted_roll:+.4f}"
            f" rad; after: roll {fresh.roll:+.4f} at {fresh.roll_rate:+.4f} rad/s; start delay "
            f"{self._timing.start_delay:.4f} s")
        self.get_logger().debug(
            f"cycle {command_id}: planned in {planned - started:.3f} s ({len(answers)} planner calls), flown in "
            f"{flown - planned:.3f} s, {len(window)} samples, {time.monotonic() - flown:.3f} s for the fit: "
            f"{estimator.note}")
        return fresh, cycle.predicted_roll

    def _end(self, goal_handle, state: dict, reason: str) -> FlyRoll.Result:
        """Set the goal's final state for ``reason`` and return its result."""
        success = reason == REACHED
        counter = ("goals_succeeded" if success else "goals_canceled" if reason == CANCELED
                   else "goals_preempted" if reason == PREEMPTED else "goals_aborted")
        with self._cond:
            self._counts[counter] += 1
        try:
            if success:
                goal_handle.succeed()
            elif reason == CANCELED and goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
        except Exception as error:  # noqa: BLE001 - the action server went first (node shutting down)
            self.get_logger().warning(f"goal state not set: {error!r}")
        if not success:
            self.get_logger().info(f"goal ended after {state['strokes']} strokes: {reason}")
        roll, error = (float(state[key]) if math.isfinite(state[key]) else math.nan for key in ("roll", "error"))
        return FlyRoll.Result(success=success, roll=roll, error=error, strokes=int(state["strokes"]), reason=reason)

    # --- waiting (the goal's thread; the executor's other threads deliver what it waits for)
    def _seq_now(self) -> int:
        with self._cond:
            return self._seq

    def _wait_sample(self, *, after: int, not_before: float | None, timeout: float,
                     interrupt: Callable[[], str] | None = None) -> _Sample | None:
        """The first roll_state that arrived after arrival number ``after`` and is stamped at or after
        ``not_before`` [s of rig time] (None: any stamp): a state the rig measured after the event ``after`` marks.

        Gives up (``_GoalEnded``) when no roll_state at all arrives for ``timeout`` [s], or when none of those that
        keep arriving reaches ``not_before`` within :func:`~rollflap_ros.control.timing.wait_limit` (``timeout`` plus
        the rig time still to come at half real time); returns None when ``interrupt()`` gives a reason."""
        with self._cond:
            seen, heard = self._seq, time.monotonic()
            newest = self._samples[-1].t if self._samples else None
            deadline = heard + wait_limit(timeout=timeout, not_before=not_before, newest=newest)
            while True:
                newer = []
                for s in reversed(self._samples):  # the buffer is in arrival order
                    if s.seq <= after:
                        break
                    newer.append(s)
                fresh = [s for s in reversed(newer) if not_before is None or s.t >= not_before]
                if fresh:
                    return fresh[0]
                if self._seq != seen:
                    seen, heard = self._seq, time.monotonic()
                if self._destroyed.is_set():
                    raise _GoalEnded(SHUTTING_DOWN)
                if interrupt is not None and interrupt():
                    return None
                now = time.monotonic()
                if now - heard > timeout:
                    raise _GoalEnded(f"no roll_state for {timeout:g} s (is the rig publishing roll_state?)")
                if now > deadline:
                    latest = self._samples[-1].t if self._samples else math.nan
                    raise _GoalEnded(f"no roll_state stamped at or after {not_before:.3f} s within "
                                     f"{deadline - heard:.3g} s (the newest is stamped {latest:.3f} s)")
                self._cond.wait(POLL)

    def _wait_result(self, command_id: int, *, timeout: float) -> tuple[StrokeResult, int]:
        """The StrokeResult of ``command_id`` and the roll_state arrival count when it came."""
        deadline = time.monotonic() + timeout
        with self._cond:
            try:
                while command_id not in self._results:
                    self._judge_early()
                    if command_id in self._results:
                        break
                    left = deadline - time.monotonic()
                    if self._destroyed.is_set():
                        raise _GoalEnded(SHUTTING_DOWN)
                    if left <= 0.0:
                        raise _GoalEnded(f"no StrokeResult for command {command_id} within {timeout:g} s")
                    self._cond.wait(min(left, POLL))
                return self._results.pop(command_id)
            finally:
                ignored, self._early = self._early, []  # early results that never fitted: a forger's, or a second
                self._counts["results_ignored"] += len(ignored)
                for msg, stamp in ignored:
                    self.get_logger().warning(f"StrokeResult ignored ({msg.status}): stamped {stamp:.3f} s, never "
                                              f"reached by roll_state within {RESULT_STAMP_MARGIN:g} s",
                                              throttle_duration_sec=1.0)

    def _judge_early(self) -> None:
        """Accept the first early result that the roll_state read since has caught up with (lock held)."""
        if not self._early or self._expected is None or not self._samples:
            return
        expected_id, published = self._expected
        newest = self._samples[-1].t
        for k, (msg, stamp) in enumerate(self._early):
            if not result_problem(command_id=msg.command_id, stamp=stamp, expected_id=expected_id,
                                  published=published, newest=newest):
                del self._early[k]
                self._results[msg.command_id] = (msg, self._seq)
                self._expected = None  # one result per stroke
                return

    def _call(self, client, request, *, timeout: float, what: str):
        """A service call from the goal's thread: its response, or _GoalEnded with why there is none."""
        deadline = time.monotonic() + timeout
        if not client.wait_for_service(timeout_sec=timeout):
            raise _GoalEnded(f"no {what} service {client.srv_name} within {timeout:g} s (is planner_node running?)")
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda f: done.set())
        while not future.done():
            left = deadline - time.monotonic()
            if left <= 0.0 or self._destroyed.is_set():
                if hasattr(client, "remove_pending_request"):
                    client.remove_pending_request(future)
                raise _GoalEnded(f"no answer from {client.srv_name} within {timeout:g} s")
            done.wait(min(left, POLL))
        return future.result()

    def _plan(self, *, roll: float, stroke_duration: float, command_id: int, timeout: float) -> DownstrokeProfile:
        """The planner's /plan_roll answer for a down-stroke of ``roll`` [rad], asked again while it says "retry"."""
        deadline = time.monotonic() + timeout
        request = PlanRoll.Request(command=RollCommand(id=command_id, roll_angle=float(roll),
                                                       stroke_duration=float(stroke_duration)))
        while True:
            answer = self._call(self._plan_client, request, timeout=max(deadline - time.monotonic(), 0.01),
                                what="plan_roll").profile
            if answer.feasible or "retry" not in answer.reason:
                return answer
            if time.monotonic() + RETRY_PAUSE > deadline:
                raise _GoalEnded(f"the planner kept answering {answer.reason!r} for {timeout:g} s")
            time.sleep(RETRY_PAUSE)

    def _planner_speed_limit(self, *, timeout: float) -> float | None:
        """The planner's ``max_wing_speed`` [rad/s], None for no limit (0, or a planner without that parameter)."""
        values = self._call(self._get_client, GetParameters.Request(names=["max_wing_speed"]), timeout=timeout,
                            what="get_parameters").values
        if len(values) != 1:
            raise _GoalEnded(f"the planner answered {len(values)} values for its max_wing_speed")
        value = values[0]
        if value.type == ParameterType.PARAMETER_DOUBLE:
            speed = value.double_value
        elif value.type == ParameterType.PARAMETER_INTEGER:
            speed = float(value.integer_value)
        else:
            return None
        if not math.isfinite(speed) or speed < 0.0:
            raise _GoalEnded(f"the planner's max_wing_speed is {speed!r} rad/s: not a speed limit")
        return speed or None

    def _load_planner(self, estimates: ModelParams, *, reference: float, timeout: float) -> None:
        """Give the planner the estimates (those of its parameters that differ), unless it has them already."""
        wanted = {"c_star": estimates.c_star, "i_star": estimates.i_star, "u_star": estimates.u_star,
                  "stroke_duration": reference}
        if self._loaded and self._loaded["stroke_duration"] == reference and (
                abs(wanted["c_star"] - self._loaded["c_star"]) <= RELOAD_RELATIVE * self._loaded["c_star"]
                and abs(wanted["u_star"] - self._loaded["u_star"]) <= RELOAD_RELATIVE * self._loaded["u_star"]
                and abs(wanted["i_star"] - self._loaded["i_star"]) <= RELOAD_I_STAR):
            return
        names = list(wanted)
        current = self._call(self._get_client, GetParameters.Request(names=names), timeout=timeout,
                             what="get_parameters").values
        changes = [_double(name, wanted[name]) for name, value in zip(names, current)
                   if value.type != ParameterType.PARAMETER_DOUBLE or value.double_value != wanted[name]]
        if changes:
            results = self._call(self._set_client, SetParameters.Request(parameters=changes), timeout=timeout,
                                 what="set_parameters").results
            refused = [f"{p.name}: {r.reason}" for p, r in zip(changes, results) if not r.successful]
            with self._cond:
                self._counts["planner_updates"] += 1
                self._counts["planner_updates_refused"] += bool(refused)
            if refused:
                # The planner keeps (part of) its own model; the loop still closes on the measured roll.
                self.get_logger().warning(f"the planner refused the estimates ({'; '.join(refused)})",
                                          throttle_duration_sec=5.0)
                self._loaded = {}
                return
        self._loaded = wanted

    # --- diagnostics and exit
    def _publish_diagnostics(self) -> None:
        with self._cond:
            counts = dict(self._counts)
            estimates, note = self._estimator.estimates, self._estimator.note
            rejected = self._estimator.rejected
            flying = self._flying.locked()
            heard = self._seq  # roll_states received since start: 0 means the rig is not heard (yet)
        problems = []
        if counts["internal_errors"]:
            problems.append(f"{counts['internal_errors']} internal errors")
        if counts["planner_updates_refused"]:
            problems.append(f"the planner refused the estimates {counts['planner_updates_refused']} times")
        sources = self.count_publishers(self._state_topic)
        if sources > 1:
            problems.append(f"{sources} publishers on {self._state_topic} (one rig expected): goals abort")
        if counts["results_ignored"]:
            problems.append(f"{counts['results_ignored']} StrokeResults ignored (not the stroke in the air)")
        level = (DiagnosticStatus.ERROR if counts["internal_errors"] else DiagnosticStatus.WARN if problems
                 else DiagnosticStatus.OK)
        values = [*counts.items(), ("goal_active", flying), ("roll_state_publishers", sources),
                  ("roll_states_received", heard), ("c_star_estimate", estimates.c_star),
                  ("i_star_estimate", estimates.i_star), ("u_star_estimate", estimates.u_star),
                  ("cycles_left_out", rejected), ("estimates_note", note), ("adapt", self._values["adapt"])]
        status = DiagnosticStatus(level=level, name=DIAGNOSTICS_NAME, hardware_id="roll_controller",
                                  message="; ".join(problems) if problems else "ok",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(msg)

    def begin_exit(self) -> Callable[[], bool]:
        """SIGINT/SIGTERM: a flying goal ends (aborted) after its stroke; the node may go once none flies."""
        self._stopping.set()
        with self._cond:
            self._cond.notify_all()
        return lambda: not self._flying.locked()

    def destroy_node(self) -> None:
        self._stopping.set()
        self._destroyed.set()
        self._state_reader.close()
        with self._cond:
            self._cond.notify_all()
        self._action.destroy()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    return spin_node(ControllerNode, argv, executor=lambda: MultiThreadedExecutor(num_threads=EXECUTOR_THREADS))


if __name__ == "__main__":
    sys.exit(main())
