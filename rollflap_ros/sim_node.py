"""sim_node (node name ``sim``): the single-DOF roll rig in software.

Flies each DownstrokeProfile from ``downstroke_profile`` (in order) and streamed wing setpoints from
``wing_commands`` (sensor_msgs/JointState) through a servo model and the roll model; publishes
``roll_state`` (RollState, source "sim") and ``joint_states`` at ``publish_rate`` with sensor-data QoS, one
StrokeResult on ``stroke_result`` per profile that carries a stroke, and ``/diagnostics``. ``~/reset``
(std_srvs/Trigger) puts the rig back at rest at ψ = 0 (in either mode). Topic names are relative
(``-r __ns:=/rig_a`` moves them), ``/diagnostics`` and ``/clock`` are global.

Time (``time_mode``):

- "realtime": the physics keeps to the wall clock. Its timer fires every ``REALTIME_PERIOD`` (2 ms, or one physics
  tick if that is longer), and each callback runs as many ticks as the monotonic clock says are due since the origin
  (the first callback), at most MAX_CATCH_UP of them (:class:`TickBudget`, the
  arithmetic without ROS): a missed timer period is made up in the next callback. When more are due (the process
  was stopped, a debugger, a long stall) the excess is dropped instead of raced through: the origin moves on by the
  dropped ticks, the stamps jump by as much, a throttled warning says so and /diagnostics counts it
  (``realtime_dropped_s``, total; ``realtime_catch_up_max``, the most ticks one callback ran).
- "fast": runs as fast as it can from sim time 0 and publishes ``/clock``.

In both, everything is stamped with the time it describes, not the time it is published: the stamp origin plus
the physics time (plus the dropped time, realtime). The origin is the ROS time at the first callback (realtime) or
0 (fast), so consecutive ``roll_state`` stamps differ by exactly publish stride x 1/physics_rate, and a stamp span
is the physics time it covers (``sim_time`` on /diagnostics; /diagnostics is stamped with the latest tick's time).

How strokes follow each other (``trial_from_rest``):

- false (the default): the rig is continuous, as the real one. ψ and its rate carry over from stroke to stroke (``roll_state``
  shows the accumulated roll; ``flown_roll`` is still measured from the stroke's start). A profile with a planned
  return has it flown right after its down-stroke, and its StrokeResult is published when the return has ended, with
  ``return_roll`` (from the down-stroke's end) and ``return_roll_rate``. Without one, the result is published at the
  down-stroke's end and the wings hold its final pose. As on the driver, every stroke starts once the wings are at
  the stroke-start pose (brought back at ``preposition_speed`` when no return did) and have rested there
  ``settle_time``.
- true: each profile is one trial from rest, as the paper's trials (and campaigns that ask for them). The rig is
  put back at ψ = 0 with the wings at the stroke-start pose when the stroke starts; its StrokeResult is published
  when the down-stroke ends. A planned return (``return_duration_right/left``) is not flown; the result's return
  fields are NaN. The closed loop (roll_controller) cannot fly on such a rig: it aborts a goal at the first stroke.

``bearing_viscous`` and ``bearing_coulomb`` add bearing friction to the body's roll (zero: the paper's model).

Every wing setpoint, of a stroke or streamed, passes the rig's limit check (:class:`~rollflap_ros.domain.limits.
SetpointLimiter`): the joint range ``wing_min``/``wing_max`` and the speed limit ``wing_max_speed``, by default the
rig's (``WING_RANGE``, ``WING_MAX_SPEED`` in :mod:`rollflap_ros.domain.limits`). A step on ``wing_commands`` moves the
wings there at that speed, not in one tick; a stroke within the limit flies as planned, a faster one is slowed and its
StrokeResult counts the pairs (``setpoints_rate_limited``), as the driver does (:mod:`rollflap_ros.sim.flight`).

Every profile that carries a stroke gets exactly one StrokeResult, whose ``status`` says what became of it:

- "flown": it ran to its end.
- "refused": the profile describes no stroke a rig may fly (a field out of range, e.g. a stroke_duration outside
  STROKE_DURATION_RANGE); ``reason`` names the field; never queued, roll fields NaN.
- "superseded": it was waiting, never started, and was dropped: a newer profile arrived while
  ``max_queued_strokes`` were waiting (the oldest waiting one goes; ``reason`` names the newer command id), or
  ``~/reset`` emptied the queue (also a stroke whose wings were still on their way to the start pose). Roll fields
  NaN.
- "interrupted": it was flying and ``~/reset`` or a change of a flight parameter (``FLIGHT_PARAMS``: model, servo,
  wing limits, friction, mode) cut it short; the roll fields are those at the cut (cut during its return: the
  down-stroke's roll and the return's roll at the cut, the reason says "during its return"). Either re-centres the
  rig at ψ = 0.

An infeasible profile whose sweeps are NaN (the planner's answer to a request it could not plan) carries no stroke:
it gets no StrokeResult and is counted in /diagnostics (``profiles_without_stroke``). No message stops the node.
The physics is :class:`rollflap_ros.sim.flight.RigFlight`; this module only wires it to ROS.
"""
from __future__ import annotations

import math
import sys
import time
from collections import Counter
from typing import NamedTuple

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from rollflap_ros.base import checks
from rollflap_ros.domain.limits import WING_MAX_SPEED, WING_RANGE, JointLimits
from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, REFUSED, SUPERSEDED, StrokeOutcome
from rollflap_ros.domain.periods import PeriodStats
from rollflap_ros.messages import (RELIABLE_QOS, ROLL_JOINT, WING_JOINTS, publish_result, refused_msg, result_msg,
                                   ticket_from_msg)
from rollflap_ros.model.params import BEARING_COULOMB_RANGE, BEARING_VISCOUS_RANGE, ModelParams
from rollflap_ros.msg import DownstrokeProfile, RollState, StrokeResult
from rollflap_ros.node_main import spin_node
from rollflap_ros.ros_params import MODEL_PARAMS, ParamSpec, check_choices, declare, merged
from rollflap_ros.sim.flight import RigFlight, RollSensor
from rollflap_ros.sim.rig import RigSimulator
from rollflap_ros.sim.servo import IdealServo, LagServo

SIM_PARAMS = MODEL_PARAMS + (
    ParamSpec("physics_rate", 1000.0, "rate of the physics steps (start-up only)", "Hz", 50.0, 100000.0,
              read_only=True),
    ParamSpec("publish_rate", 500.0, "rate of roll_state and joint_states", "Hz", 1.0, 10000.0),
    ParamSpec("time_mode", "realtime",
              "follow the wall clock, or run as fast as possible and publish /clock (start-up only)",
              choices=("realtime", "fast"), read_only=True),
    ParamSpec("max_queued_strokes", 10, "most strokes waiting behind the flying one; a newer profile supersedes the "
              "oldest waiting one (start-up only)", "", 1, 1000, read_only=True),
    ParamSpec("servo_model", "ideal", "how the wings follow their setpoints", choices=("ideal", "lag")),
    ParamSpec("servo_time_constant", 0.005, "first-order lag of the servo (servo_model lag)", "s", 0.0, 1.0),
    # Default: the rig's wing speed limit, the one the URDF and the rig's calibration carry (domain.limits).
    ParamSpec("servo_max_speed", WING_MAX_SPEED, "servo speed limit (servo_model lag)", "rad/s", 0.1, 1e4),
    ParamSpec("servo_max_accel", 1e5, "servo acceleration limit (servo_model lag)", "rad/s^2", 1.0, 1e8),
    ParamSpec("servo_dead_time", 0.0, "servo dead time (servo_model lag)", "s", 0.0, 0.5),
    # Default: the rig's joint range, the one the URDF and the rig's calibration carry (rollflap_ros.domain.limits).
    ParamSpec("wing_min", WING_RANGE[0], "lowest wing joint angle; setpoints below are clamped", "rad",
              -math.pi, 0.0),
    ParamSpec("wing_max", WING_RANGE[1], "highest wing joint angle; setpoints above are clamped", "rad",
              0.0, math.pi),
    ParamSpec("wing_max_speed", WING_MAX_SPEED, "wing speed limit of the setpoints, as the rig's calibration "
              "max_speed; faster steps are slowed (a stroke within it flies as planned)", "rad/s", 0.1, 1e4),
    ParamSpec("trial_from_rest", False, "false: continuous, as the real rig, the roll carries over and planned "
              "return strokes are flown; true: every stroke is a trial from rest (the rig is re-centred when it "
              "starts), as the paper's trials"),
    # The driver's names, meanings and ranges (driver_node.DRIVER_PARAMS): the same stroke-start rule on both rigs.
    ParamSpec("preposition_speed", 1.0, "wing speed on the way back to the stroke-start pose before a stroke when no "
              "return stroke brought them there (trial_from_rest false)", "rad/s", 0.01, 100.0),
    ParamSpec("settle_time", 0.2, "wings rest at the stroke-start pose this long before a stroke "
              "(trial_from_rest false)", "s", 0.001, 5.0),
    ParamSpec("bearing_viscous", 0.0, "viscous bearing friction b of the body roll: -b * roll_rate, per body "
              "inertia", "1/s", *BEARING_VISCOUS_RANGE),
    ParamSpec("bearing_coulomb", 0.0, "Coulomb bearing friction c of the body roll: -c * sign(roll_rate), per body "
              "inertia; a body at rest stays there while the torque on it is below c", "rad/s^2",
              *BEARING_COULOMB_RANGE),
    ParamSpec("roll_noise_stddev", 0.0, "white noise on the published roll", "rad", 0.0, 1.0),
    ParamSpec("roll_bias", 0.0, "constant bias on the published roll", "rad", -1.0, 1.0),
    ParamSpec("noise_seed", 0, "seed of the roll noise", "", 0, 2**31 - 1),
)

# Parameters the flown physics depends on (rig model and friction, servos, wing limits, how strokes follow each
# other): changing one rebuilds the rig at rest, which cuts a flying stroke short ("interrupted"). The others change
# only what is published.
FLIGHT_PARAMS = frozenset(("c_star", "i_star", "u_star", "stroke_duration", "servo_model", "servo_time_constant",
                           "servo_max_speed", "servo_max_accel", "servo_dead_time", "wing_min", "wing_max",
                           "wing_max_speed", "trial_from_rest", "preposition_speed", "settle_time", "bearing_viscous",
                           "bearing_coulomb"))
SENSOR_PARAMS = frozenset(("roll_noise_stddev", "roll_bias", "noise_seed"))

# StrokeResult.status -> its /diagnostics counter.
STATUS_COUNTERS = {FLOWN: "strokes_flown", INTERRUPTED: "strokes_interrupted", SUPERSEDED: "strokes_superseded",
                   REFUSED: "profiles_refused"}

# In fast mode one timer callback runs physics for this long [s] of wall time, then lets the executor serve topics.
FAST_SLICE = 0.005
# In realtime mode one timer callback runs at most this many physics ticks (50 ms at the default 1 kHz): a stall is
# made up by up to this much, the rest of it dropped, so a callback never keeps the executor from topics for long.
MAX_CATCH_UP = 50
# The realtime timer's period [s], at least one physics tick: each callback runs the ticks due since the last (2 at
# the default 1 kHz, one published state at the default 500 Hz). A wake-up of an rclpy executor costs about 0.6 ms of
# CPU whatever it runs (an empty 1 ms timer takes 0.68 of a core here): with a 1 ms timer an idle sim took a whole
# core, with 2 ms 0.78 of one. A wing command or profile waits at most 2 ms for its next tick, as on a 500 Hz loop.
REALTIME_PERIOD = 0.002
# The throttle of the warning that realtime time was dropped [s].
DROP_WARNING_PERIOD = 5.0
# /diagnostics reports the physics timer's wall-clock periods (callback start to callback start) over this window [s].
TIMER_STATS_WINDOW = 10.0


class TicksDue(NamedTuple):
    """One timer callback's share of the physics: ``run`` ticks to run now, ``dropped`` ticks skipped before them."""

    run: int
    dropped: int


class TickBudget:
    """How many physics ticks of ``dt`` the wall clock says are due, in realtime mode (no ROS, no clock of its own).

    The origin is the monotonic time of :meth:`anchor` (or of the first :meth:`due`). Tick k (k = 1, 2, ...)
    describes origin + k * dt and is due once the clock is within half a tick of it, so timer jitter below half a
    period does not make callbacks alternate between 0 and 2 ticks. One :meth:`due` grants at most
    ``max_catch_up`` ticks; the excess is dropped: the origin moves on by the dropped ticks (so only the cap is run,
    the latest ticks, and the budget is caught up afterwards), and :attr:`dropped_ticks` counts them.

    Parameters
    ----------
    dt : float
        Physics step [s], > 0.
    max_catch_up : int
        Most ticks one :meth:`due` grants, >= 1.
    """

    def __init__(self, *, dt: float, max_catch_up: int = MAX_CATCH_UP) -> None:
        self.dt = checks.positive("dt", dt, unit="s")
        if not (isinstance(max_catch_up, int) and not isinstance(max_catch_up, bool) and max_catch_up >= 1):
            checks.fail("max_catch_up", "an int >= 1", max_catch_up)
        self.max_catch_up = max_catch_up
        self._origin: float | None = None
        self.granted = 0        # ticks granted since the origin
        self.dropped_ticks = 0  # ticks dropped since the origin
        self.max_run = 0        # most ticks one due() granted

    @property
    def anchored(self) -> bool:
        return self._origin is not None

    def anchor(self, *, now: float) -> None:
        """Take the monotonic time ``now`` [s] as the origin (tick 0); once: later calls change nothing."""
        checks.finite("now", now)
        if self._origin is None:
            self._origin = float(now)

    def due(self, *, now: float) -> TicksDue:
        """The ticks to run at monotonic time ``now`` [s] (the first call anchors there and grants none)."""
        self.anchor(now=now)
        target = math.floor((now - self._origin) / self.dt + 0.5) - self.dropped_ticks
        run = max(0, target - self.granted)  # a clock that went back grants nothing
        dropped = max(0, run - self.max_catch_up)
        run -= dropped
        self.dropped_ticks += dropped
        self.granted += run
        self.max_run = max(self.max_run, run)
        return TicksDue(run=run, dropped=dropped)

    def time_of(self, *, ticks: int) -> float:
        """The time [s since the origin] that the state after ``ticks`` ticks describes: dropped time included."""
        return (ticks + self.dropped_ticks) * self.dt

    @property
    def dropped_time(self) -> float:
        """Time dropped since the origin [s]."""
        return self.dropped_ticks * self.dt


def check_values(*, values: dict) -> None:
    """Raise ValueError (with the reason) if the sim's parameter ``values`` (by name) do not make a rig."""
    problem = check_choices(SIM_PARAMS, values)
    if problem:
        raise ValueError(problem)
    if values["publish_rate"] > values["physics_rate"]:
        raise ValueError("publish_rate must not exceed physics_rate")
    flight_parts(values=values)
    sensor_from(values=values)


def flight_parts(*, values: dict) -> dict:
    """The rig model, both wing servos, the wing limits and the mode for parameter ``values`` (ValueError if invalid).

    Returns
    -------
    dict
        ``rig`` (RigSimulator, with its bearing friction), ``servo_right``, ``servo_left`` (IdealServo or LagServo),
        ``limits`` (JointLimits [rad] and speed limit [rad/s], both wings), ``trial_from_rest``,
        ``preposition_speed`` [rad/s] and ``settle_time`` [s]: the keyword arguments of :class:`RigFlight` and
        :meth:`RigFlight.reconfigure`.
    """
    def servo():
        if values["servo_model"] == "ideal":
            return IdealServo()
        return LagServo(time_constant=values["servo_time_constant"], max_speed=values["servo_max_speed"],
                        max_accel=values["servo_max_accel"], dead_time=values["servo_dead_time"])

    rig = RigSimulator(params=ModelParams(c_star=values["c_star"], i_star=values["i_star"], u_star=values["u_star"]),
                       stroke_duration=values["stroke_duration"], bearing_viscous=values["bearing_viscous"],
                       bearing_coulomb=values["bearing_coulomb"])
    return {"rig": rig, "servo_right": servo(), "servo_left": servo(),
            "limits": JointLimits(low=values["wing_min"], high=values["wing_max"],
                                  max_speed=values["wing_max_speed"]),
            "trial_from_rest": values["trial_from_rest"], "preposition_speed": values["preposition_speed"],
            "settle_time": values["settle_time"]}


def sensor_from(*, values: dict) -> RollSensor:
    """The rig's roll sensor (noise stddev and bias [rad], seed) for parameter ``values`` (ValueError if invalid)."""
    return RollSensor(noise_stddev=values["roll_noise_stddev"], bias=values["roll_bias"], seed=values["noise_seed"])


def publish_stride(*, values: dict) -> int:
    """Physics ticks per published state (publish_rate is met to the nearest whole tick)."""
    return max(1, round(values["physics_rate"] / values["publish_rate"]))


# Longest text taken from a message into a StrokeResult reason or a log line [characters]: a peer's 1 MB string field
# must not come back as a 1 MB result or log line.
MAX_ECHO = 300


def _brief(text: str, *, limit: int = MAX_ECHO) -> str:
    """``text`` cut to ``limit`` characters (marked with "...") if longer."""
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


class SimNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("sim", **kwargs)
        self._values = declare(self, SIM_PARAMS)
        check_values(values=self._values)
        self._flight = RigFlight(**flight_parts(values=self._values), max_queued=self._values["max_queued_strokes"])
        self._sensor = sensor_from(values=self._values)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._sim_time = 0.0
        self._ticks = 0
        self._results_by_status: Counter[str] = Counter()
        self._profiles_without_stroke = 0
        self._malformed_wing_commands = 0  # without a position for each wing joint; counted as setpoints_rejected
        self._fast = self._values["time_mode"] == "fast"
        self._dt = 1.0 / self._values["physics_rate"]
        self._publish_every = publish_stride(values=self._values)
        period = 0.001 if self._fast else max(self._dt, REALTIME_PERIOD)
        self._timer_stats = PeriodStats.over(rate=1.0 / period, window=TIMER_STATS_WINDOW)
        self._budget = TickBudget(dt=self._dt)  # realtime mode only
        self._origin_ns: int | None = None       # ROS time of the budget's origin [ns] (realtime)

        self._roll_state = self.create_publisher(RollState, "roll_state", qos_profile_sensor_data)
        self._joint_states = self.create_publisher(JointState, "joint_states", qos_profile_sensor_data)
        self._results = self.create_publisher(StrokeResult, "stroke_result", RELIABLE_QOS)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._clock_pub = self.create_publisher(Clock, "/clock", 10) if self._fast else None
        self.create_subscription(DownstrokeProfile, "downstroke_profile", self._on_profile, RELIABLE_QOS)
        self.create_subscription(JointState, "wing_commands", self._on_wing_commands, 10)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(period, self._on_fast_timer if self._fast else self._on_timer)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f"sim ready: {self._values['time_mode']} mode, {self._values['servo_model']} servos, "
                               f"{'trials from rest' if self._values['trial_from_rest'] else 'continuous'}, "
                               f"physics {self._values['physics_rate']:.0f} Hz, at most "
                               f"{self._values['max_queued_strokes']} strokes queued")

    # --- inputs (no message may raise out of a callback: an exception there ends the process)
    def _on_profile(self, msg: DownstrokeProfile) -> None:
        try:
            self._take_profile(msg)
        except Exception as error:  # noqa: BLE001 - the last line of defence; _take_profile raises nothing known
            self._refuse(msg, reason=f"internal error: {error!r}")

    def _take_profile(self, msg: DownstrokeProfile) -> None:
        try:
            ticket = ticket_from_msg(msg)
        except ValueError as error:
            self._refuse(msg, reason=str(error))
            return
        if ticket is None:
            self._profiles_without_stroke += 1
            self.get_logger().info(f"profile {msg.command_id} has no stroke to fly ({_brief(msg.reason)})",
                                   throttle_duration_sec=1.0)
            return
        superseded = self._flight.queue(ticket)
        if superseded is not None:
            self._publish_outcome(superseded)

    def _refuse(self, msg: DownstrokeProfile, *, reason: str) -> None:
        reason = _brief(reason)
        self.get_logger().warning(f"profile {msg.command_id} refused: {reason}", throttle_duration_sec=1.0)
        result = refused_msg(msg, reason=reason, servo_model=self._values["servo_model"])
        self._publish_result(result)

    def _on_wing_commands(self, msg: JointState) -> None:
        try:
            positions = dict(zip(msg.name, msg.position))
            if not all(name in positions for name in WING_JOINTS):
                self._malformed_wing_commands += 1
                self.get_logger().warning(f"wing_commands needs positions for {WING_JOINTS}, got "
                                          f"{_brief(repr(list(msg.name[:10])))} ({len(msg.name)} names, "
                                          f"{len(msg.position)} positions)", throttle_duration_sec=1.0)
                return
            self._flight.stream(right=float(positions[WING_JOINTS[0]]), left=float(positions[WING_JOINTS[1]]))
        except Exception as error:  # noqa: BLE001 - no message may stop the node
            self._malformed_wing_commands += 1
            self.get_logger().warning(f"wing_commands setpoint rejected: {_brief(repr(error))}",
                                      throttle_duration_sec=1.0)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            outcomes = self._flight.reset(reason="~/reset")
            for outcome in outcomes:
                self._publish_outcome(outcome)
            cut = sum(o.status == INTERRUPTED for o in outcomes)
            response.success = True
            response.message = (f"rig at rest in its start pose; {cut} flying stroke interrupted, "
                                f"{len(outcomes) - cut} queued strokes dropped (superseded)")
        except Exception as error:  # noqa: BLE001 - a request must not stop the node
            response.success, response.message = False, f"reset failed: {error!r}"
        return response

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        # Validation only: rclpy has checked types, ranges and read-only (time_mode, physics_rate,
        # max_queued_strokes) already; _on_parameters_set applies what was accepted.
        try:
            check_values(values=merged(self, SIM_PARAMS, changes))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        except Exception as error:  # noqa: BLE001 - a request must not stop the node
            return SetParametersResult(successful=False, reason=f"internal error: {error!r}")
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        # After rclpy stored an accepted change: rebuild what depends on it.
        try:
            self._apply_parameters()
        except Exception as error:  # noqa: BLE001 - validated in _on_set_parameters; must not stop the node
            self.get_logger().error(f"applying the parameter change failed: {error!r}")

    def _apply_parameters(self) -> None:
        values = {spec.name: self.get_parameter(spec.name).value for spec in SIM_PARAMS}
        changed = sorted(name for name in values if values[name] != self._values[name])
        flight_changes = [name for name in changed if name in FLIGHT_PARAMS]
        if flight_changes:
            outcome = self._flight.reconfigure(**flight_parts(values=values),
                                               reason=f"a parameter change ({', '.join(flight_changes)})")
            if outcome is not None:
                self._publish_outcome(outcome)
        if any(name in SENSOR_PARAMS for name in changed):
            self._sensor = sensor_from(values=values)
        self._values = values
        self._publish_every = publish_stride(values=values)

    # --- physics
    def _step(self) -> None:
        dt = self._dt
        outcome = self._flight.tick(dt=dt)
        self._sim_time += dt
        self._ticks += 1
        if self._ticks % self._publish_every == 0:
            stamp = self._stamp()
            if self._clock_pub is not None:  # /clock at publish_rate: what use_sim_time nodes can resolve anyway
                self._clock_pub.publish(Clock(clock=stamp))
            self._publish_state(stamp)
        if outcome is not None:
            self._publish_outcome(outcome)

    def _on_timer(self) -> None:
        self._timer_stats.tick(time.perf_counter())
        self._realtime_origin()
        due = self._budget.due(now=time.monotonic())
        if due.dropped:
            self.get_logger().warning(
                f"realtime physics fell behind the wall clock by more than {self._budget.max_catch_up} ticks: "
                f"dropped {due.dropped * self._dt:.3f} s (the stamps jump by as much; "
                f"{self._budget.dropped_time:.3f} s in all)", throttle_duration_sec=DROP_WARNING_PERIOD)
        for _ in range(due.run):
            self._step()

    def _realtime_origin(self) -> int:
        """The ROS time [ns] of the realtime origin, taken with the tick budget's at the first need."""
        if self._origin_ns is None:
            self._origin_ns = self.get_clock().now().nanoseconds
            self._budget.anchor(now=time.monotonic())
        return self._origin_ns

    def _on_fast_timer(self) -> None:
        self._timer_stats.tick(time.perf_counter())
        deadline = time.monotonic() + FAST_SLICE
        while time.monotonic() < deadline:
            self._step()

    # --- outputs
    def _stamp(self):
        """The time the latest tick's state describes (module docstring: Time), as a builtin_interfaces/Time."""
        if self._fast:
            nanoseconds = int(round(self._sim_time * 1e9))
        else:  # every realtime tick is one the budget granted since its origin
            origin = self._realtime_origin()
            nanoseconds = origin + int(round(self._budget.time_of(ticks=self._ticks) * 1e9))
        return rclpy.time.Time(nanoseconds=nanoseconds).to_msg()

    def _publish_state(self, stamp) -> None:
        state = self._flight.rig.state
        wing_r, wing_l = self._flight.wings
        roll = self._sensor.measure(roll=float(state.roll))
        msg = RollState(roll=roll, roll_rate=float(state.roll_rate), wing_right=wing_r, wing_left=wing_l,
                        source="sim")
        msg.header.stamp = stamp
        self._roll_state.publish(msg)
        joints = JointState(name=[ROLL_JOINT, *WING_JOINTS], position=[roll, wing_r, wing_l])
        joints.header.stamp = stamp
        self._joint_states.publish(joints)

    def _publish_outcome(self, outcome: StrokeOutcome) -> None:
        self._publish_result(result_msg(outcome, servo_model=self._values["servo_model"]))

    def _publish_result(self, msg: StrokeResult) -> None:
        """Publish one StrokeResult (the only place that does) and count it by its status."""
        self._results_by_status[msg.status] += 1
        publish_result(self._results, msg, stamp=self._stamp(), logger=self.get_logger())

    def _publish_diagnostics(self) -> None:
        limiter = self._flight.limiter
        # Setpoint pairs, as the driver counts them: rejected (a NaN/inf angle, or a wing_commands message without a
        # position for each wing) and clamped (an angle outside [wing_min, wing_max]).
        rejected = limiter.nonfinite_count + self._malformed_wing_commands
        clamped = limiter.angle_clamp_count
        by_status = self._results_by_status
        timer = self._timer_stats.summary()
        problems = []  # what the senders got wrong: the level is WARN from the first one on
        if rejected or clamped:
            problems.append(f"bad setpoints seen ({rejected} rejected, {clamped} clamped)")
        if by_status[REFUSED]:
            problems.append(f"{by_status[REFUSED]} profiles refused")
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if problems else DiagnosticStatus.OK, name="rollflap_ros: sim",
            hardware_id="sim", message="; ".join(problems) if problems else "ok",
            values=[KeyValue(key=k, value=str(v)) for k, v in (
                ("setpoints_rejected", rejected), ("setpoints_clamped", clamped),
                ("setpoints_rate_limited", limiter.rate_limit_count),
                *((key, by_status[result]) for result, key in STATUS_COUNTERS.items()),
                ("profiles_without_stroke", self._profiles_without_stroke),
                ("strokes_queued", self._flight.queued), ("max_queued_strokes", self._values["max_queued_strokes"]),
                ("sim_time", f"{self._sim_time:.6f}"),
                # Realtime: wall time dropped rather than raced through, and the most ticks one callback ran.
                ("realtime_dropped_s", f"{self._budget.dropped_time:.6f}"),
                ("realtime_catch_up_max", self._budget.max_run),
                ("time_mode", self._values["time_mode"]), ("servo_model", self._values["servo_model"]),
                ("trial_from_rest", str(self._values["trial_from_rest"]).lower()),
                # The physics timer's callback-to-callback wall periods over the last timer_window_s (in fast mode
                # the timer only slices the work, so these say little there).
                ("timer_rate_hz", f"{timer['rate']:.2f}"), ("timer_period_p50_ms", f"{timer['p50']:.4f}"),
                ("timer_period_p99_ms", f"{timer['p99']:.4f}"), ("timer_period_max_ms", f"{timer['max']:.4f}"),
                ("timer_periods", timer["n"]), ("timer_window_s", f"{timer['span']:.3f}"))])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._stamp()
        self._diagnostics.publish(msg)


def main(argv: list[str] | None = None) -> int:
    return spin_node(SimNode, argv)


if __name__ == "__main__":
    sys.exit(main())
