"""driver_node (node name ``driver``): a lifecycle node that streams wing setpoints over serial to the prototype.

configure opens ``port`` and checks the device, activate starts streaming, deactivate parks the wings at the safe
pose (at ``preposition_speed``, as every move to the safe pose), cleanup closes the port. While active it streams, at
``stream_rate``, setpoints sampled from the latest ``downstroke_profile`` (the down-stroke, then the return stroke it
plans, if any) or ``wing_commands`` passed through, and publishes ``roll_state`` (source "hardware")
and ``joint_states`` from the device's telemetry, one StrokeResult per profile with a stroke on ``stroke_result``
(flown, interrupted or refused), and ``/diagnostics``. ``~/estop`` (std_srvs/Trigger) cuts the servos, latches and
takes the node from active to inactive: every profile meanwhile is refused at once ("e-stop latched ..."),
``/diagnostics`` is ERROR, nothing moves, and ``activate`` clears the latch with a new handshake. On SIGINT/SIGTERM
(:func:`rollflap_ros.node_main.spin_node` calls :meth:`DriverNode.begin_exit`) it
deactivates, parks the wings and shuts down through its lifecycle.

Publishers exist from configure to cleanup: ``roll_state`` and ``joint_states`` are lifecycle publishers, silent
while inactive; ``stroke_result`` and ``/diagnostics`` also publish while inactive (a refusal is the answer to a
command; the link and e-stop state matter most then). The subscriptions exist from the start (see ``__init__``).
Names are relative (``-r __ns:=/rig_a`` moves them), except ``/diagnostics``.

The protocols, the one setpoint limit check and reconnecting live in :mod:`rollflap_ros.hardware`; what each
stream tick sends, what becomes of each stroke and the stream statistics in :mod:`rollflap_ros.hardware.streamer`.
This module only wires them to ROS.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from typing import Callable

import serial
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, REFUSED, StrokeOutcome
from rollflap_ros.hardware import dynamixel
from rollflap_ros.hardware.backend import DeviceError, ServoBackend, Telemetry
from rollflap_ros.hardware.calibration import BACKENDS, load_calibration
from rollflap_ros.hardware.dynamixel_backend import DynamixelBackend, bus_watchdog_for
from rollflap_ros.hardware.maestro_backend import MaestroBackend
from rollflap_ros.hardware.rig_backend import RigBackend
from rollflap_ros.hardware.serial_link import LinkState, check_port
from rollflap_ros.hardware.stream_thread import StreamThread
from rollflap_ros.hardware.streamer import SetpointStreamer, TickReport, timing_problem
from rollflap_ros.hardware.stroke_player import StrokePlayer
from rollflap_ros.messages import (RELIABLE_QOS, ROLL_JOINT, WING_JOINTS, publish_result, refused_msg, result_msg,
                                   ticket_from_msg)
from rollflap_ros.msg import DownstrokeProfile, RollState, StrokeResult
from rollflap_ros.node_main import EXIT_GRACE, spin_node
from rollflap_ros.ros_params import ParamSpec, check_choices, declare_spec

DRIVER_PARAMS = (
    ParamSpec("port", "", "device path of the serial port (e.g. /dev/ttyACM0, or an emulator's pty); URLs are refused"),
    ParamSpec("baud", 115200, "serial baud rate", "bit/s", 1200, 4_000_000),
    ParamSpec("backend", "rig", "servo controller protocol", choices=BACKENDS),
    ParamSpec("calibration_file", "", "per-servo calibration YAML (device units, limits, speed limit, safe pose)"),
    ParamSpec("stream_rate", 500.0, "setpoint streaming rate", "Hz", 1.0, 5000.0),
    ParamSpec("watchdog_timeout", 0.2, "no fresh setpoints for this long moves the wings to the safe pose, at "
              "preposition_speed (the stroke-start pose a planned return ended at is held until the next input)",
              "s", 0.005, 10.0),
    ParamSpec("settle_time", 0.2, "wings rest at the stroke-start pose this long before a stroke", "s",
              0.001, 5.0),
    ParamSpec("preposition_speed", 1.0, "wing speed on the way back to the stroke-start pose, and of every move to "
              "the safe pose (watchdog; parking at deactivate, cleanup, shutdown, where it is raised only as far as "
              "parking within 3 s needs), never above the calibration's max_speed", "rad/s", 0.01, 100.0),
    ParamSpec("handshake_timeout", 0.5, "longest wait for the device's handshake answer", "s", 0.01, 10.0),
    ParamSpec("silence_timeout", 0.3, "no byte from the device for this long reports it silent", "s", 0.01, 10.0),
    ParamSpec("telemetry_rate", 500, "telemetry rate asked of the rig microcontroller (backend rig)", "Hz",
              1, 10000),
    ParamSpec("result_delay", 0.03, "after a stroke's end at the device (its planned end plus the device's playout "
              "delay), wait this long for the telemetry of its end before reporting the result", "s", 0.0, 1.0),
    ParamSpec("realtime_priority", 0, "0: the stream thread runs at normal priority; 1..99: it asks for SCHED_FIFO at "
              "that priority (needs an rtprio limit: README, 'Real-time streaming'; refused, it runs at normal "
              "priority and /diagnostics says why)", "", 0, 99),
    ParamSpec("stroke_lead", 0.05, "a rig on protocol v3 plays each stroke itself: it is sent this long before its "
              "start (a stroke that reaches the rig later is refused, with the reason, not started late)", "s",
              0.001, 0.5),
)
BACKEND_CLASSES: dict[str, type[ServoBackend]] = {"maestro": MaestroBackend, "dynamixel": DynamixelBackend,
                                                  "rig": RigBackend}
# Longest parking after SIGINT/SIGTERM [s]: the wings park at preposition_speed, faster if that would not reach the
# safe pose in time (never above the calibrated speed limit), so that node_main's grace period ends with them parked.
EXIT_PARK_TIME = 0.6 * EXIT_GRACE
# Longest blocking park in cleanup or shutdown when the stream thread's parking has not finished yet [s].
CLOSE_PARK_TIMEOUT = 3.0
# The interpreter's thread switch interval in the driver's process [s]: the stream thread waits at most about this
# long for the GIL when the executor's thread runs Python (the default, 5 ms, is most of a stroke's 6 ms gap budget).
SWITCH_INTERVAL = 0.0005
# The answer to a command while an e-stop is latched (the e-stop also takes the node to inactive).
ESTOP_REFUSAL = "e-stop latched: the servos are cut; activate the driver to resume"


def backend_from(values: dict) -> ServoBackend:
    """The backend a set of parameter values asks for, not yet opened (ValueError if the values are bad)."""
    problem = check_choices(DRIVER_PARAMS, values)
    if problem:
        raise ValueError(problem)
    if not values["port"]:
        raise ValueError("port is empty: set it to the device's serial port")
    check_port(values["port"])
    if values["backend"] == "dynamixel":
        dynamixel.check_baud(values["baud"])
    if not values["calibration_file"]:
        raise ValueError("calibration_file is empty: every backend needs the servos' calibration")
    calibration = load_calibration(values["calibration_file"])
    kwargs = dict(calibration=calibration, handshake_timeout=values["handshake_timeout"],
                  silence_timeout=values["silence_timeout"])
    if values["backend"] == "rig":
        kwargs["telemetry_rate_hz"] = values["telemetry_rate"]
    if values["backend"] == "dynamixel":
        kwargs["bus_watchdog"] = bus_watchdog_for(stream_rate=values["stream_rate"])
    return BACKEND_CLASSES[values["backend"]](**kwargs)


def _refuse_unavailable_transitions(node: LifecycleNode) -> None:
    """Answer a ``~/change_state`` request for a transition the current state does not have with success=False.

    rclpy 9 (Kilted) does so itself; rclpy 7 (Jazzy) lets rcl's RCLError out of its own service callback, which ends
    the node (e.g. ``configure`` sent by id while active). The request is checked against the current state's
    transitions before rclpy's callback gets it; a request rclpy can carry out goes to it unchanged. The label is
    rclpy's to check (both answer an unknown label with success=False).
    """
    service = getattr(node, "_service_change_state", None)  # rclpy's own ~/change_state service (rclpy 7 and 9)
    if service is None:
        return
    rclpy_callback = service.callback

    def on_change_state(request, response):
        transition = request.transition
        available = {description[0] for description in node._state_machine.available_transitions}
        if not transition.label and transition.id not in available:
            node.get_logger().error(f"transition {transition.id} refused: the current state "
                                    f"{node._state_machine.current_state[1]} has none such")
            response.success = False
            return response
        return rclpy_callback(request, response)

    service.callback = on_change_state


class DriverNode(LifecycleNode):
    """The ``driver`` node: parameters, topics, the e-stop service, a diagnostics timer and the stream thread around a
    :class:`SetpointStreamer`."""

    def __init__(self, **kwargs) -> None:
        super().__init__("driver", **kwargs)
        _refuse_unavailable_transitions(self)
        # A bad value given at start-up must not kill the process: it is kept as a reason for configure to fail.
        self._param_problems: list[str] = []
        for spec in DRIVER_PARAMS:
            try:
                declare_spec(self, spec)  # a whole number for a double taken as that float
            except ParameterException as error:
                self._param_problems.append(f"parameter {spec.name}: {error}")
                self.declare_parameter(spec.name, spec.default, spec.descriptor(), ignore_override=True)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._streamer: SetpointStreamer | None = None
        self._stream: StreamThread | None = None  # ticks the streamer, apart from the executor (configure..cleanup)
        self._values: dict = {}
        self._owned_timers: list = []
        self._owned_publishers: list = []
        self._roll_state = self._joint_states = self._results = self._diagnostics = None
        self._counts = dict(strokes_flown=0, strokes_interrupted=0, profiles_refused=0, profiles_without_stroke=0,
                            malformed_wing_commands=0)
        self._counts_lock = threading.Lock()  # counted from the executor's thread and the stream thread
        self._exiting = False
        self._finalized = False
        self.create_service(Trigger, "~/estop", self._on_estop)
        # Subscribed from the start, not at configure: a subscription made at configure may not be matched yet by a
        # planner's publisher when the first profile comes right after activate, and a reliable volatile profile
        # sent before the match is lost. Until configure, a profile is refused (counted, logged: nothing publishes).
        self._profile_subscription = self.create_subscription(DownstrokeProfile, "downstroke_profile",
                                                              self._on_profile, RELIABLE_QOS)
        self.create_subscription(JointState, "wing_commands", self._on_wing_commands, 10)

    # --- parameters
    def _on_set_parameters(self, changes: list) -> SetParametersResult:
        # Every driver parameter is read at configure: while configured a change would silently not apply.
        ours = [p.name for p in changes if p.name in {spec.name for spec in DRIVER_PARAMS}]
        if ours and self._streamer is not None:
            return SetParametersResult(successful=False, reason=(
                f"{ours[0]} is read at configure: deactivate and clean up the driver, set it, then configure"))
        return SetParametersResult(successful=True)

    # --- lifecycle
    def on_configure(self, state: State) -> TransitionCallbackReturn:
        try:
            if self._param_problems:
                raise ValueError("; ".join(self._param_problems))
            values = {spec.name: self.get_parameter(spec.name).value for spec in DRIVER_PARAMS}
            backend = backend_from(values)
            player = StrokePlayer(watchdog_timeout=values["watchdog_timeout"], settle_time=values["settle_time"],
                                  preposition_speed=values["preposition_speed"])
            streamer = SetpointStreamer(backend=backend, player=player, period=1.0 / values["stream_rate"],
                                        result_delay=values["result_delay"], park_speed=values["preposition_speed"],
                                        stroke_lead=values["stroke_lead"])
            backend.open(port=values["port"], baud=values["baud"])
        except (ValueError, OSError, serial.SerialException, DeviceError) as error:
            self.get_logger().error(f"configure failed: {error}")
            return TransitionCallbackReturn.FAILURE
        self._streamer, self._values = streamer, values
        self._roll_state = self.create_lifecycle_publisher(RollState, "roll_state", qos_profile_sensor_data)
        self._joint_states = self.create_lifecycle_publisher(JointState, "joint_states", qos_profile_sensor_data)
        self._results = self.create_publisher(StrokeResult, "stroke_result", RELIABLE_QOS)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._owned_publishers = [self._roll_state, self._joint_states, self._results, self._diagnostics]
        self._owned_timers = [self.create_timer(1.0, self._publish_diagnostics)]
        # The stream runs in a thread of its own with absolute deadlines: a busy executor (recording, diagnostics, a
        # flood of wing_commands) cannot delay a setpoint. Every callback below that touches the streamer holds its
        # lock.
        self._stream = StreamThread(tick=self._tick, deliver=self._deliver, period=1.0 / values["stream_rate"],
                                    on_error=self._on_stream_error, realtime_priority=values["realtime_priority"],
                                    name="driver-stream")
        self._stream.start()
        self.get_logger().info(f"configured: {values['backend']} on {values['port']} at {values['baud']} baud")
        if isinstance(backend, DynamixelBackend) and not backend.bus_watchdog_units:
            self.get_logger().warning("the servos refused a Bus Watchdog (firmware before v38?): if this host dies "
                                      "they hold their last goal")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        try:
            with self._stream.lock:
                self._streamer.activate()  # re-checks the device if an e-stop is latched
        except DeviceError as error:
            self.get_logger().error(f"activate failed: {error}")
            return TransitionCallbackReturn.FAILURE
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        # The stream thread parks the wings at the safe pose at preposition_speed (at the speed limit at most).
        with self._stream.lock:
            if self._exiting:
                outcomes = self._streamer.deactivate(reason="driver shutting down",
                                                     park_speed=self._exit_park_speed())
            else:
                outcomes = self._streamer.deactivate()
        self._publish_results(outcomes)
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self._release()
        self._finalized = True
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        """Park the wings if they are not parked yet (blocking, at most CLOSE_PARK_TIMEOUT), close the port, and
        destroy the timers and publishers configure made."""
        for timer in self._owned_timers:
            self.destroy_timer(timer)
        self._owned_timers = []
        self._stop_stream()
        if self._streamer is not None:
            self._publish_results(self._streamer.close(safe_pose=True, timeout=CLOSE_PARK_TIMEOUT))
        self._streamer = None
        for publisher in self._owned_publishers:
            if publisher in (self._roll_state, self._joint_states):
                self.destroy_lifecycle_publisher(publisher)
            else:
                self.destroy_publisher(publisher)
        self._owned_publishers = []
        self._roll_state = self._joint_states = self._results = self._diagnostics = None

    def _count(self, key: str) -> None:
        with self._counts_lock:
            self._counts[key] += 1

    def _stop_stream(self) -> None:
        """Stop the stream thread and wait for it (the blocking park and the close come after, in this thread)."""
        stream, self._stream = self._stream, None
        if stream is not None and not stream.stop(timeout=2.0):
            # A tick stuck in the backend (a handshake's waits): wait for it to let go before the port is used here.
            self.get_logger().error("the stream thread did not stop within 2 s; waiting for its tick")
            if stream.lock.acquire(timeout=5.0):
                stream.lock.release()

    # --- exit (SIGINT / SIGTERM through node_main)
    def begin_exit(self) -> Callable[[], bool]:
        """Start the wind-down: deactivate (the stream thread parks the wings), then, once parked, shut down through
        the lifecycle (the port is closed). Returns a predicate that is true once the node may be destroyed."""
        self._exiting = True
        if self._streamer is not None and self._streamer.active:
            self.trigger_deactivate()

        def done() -> bool:
            streamer, stream = self._streamer, self._stream
            if streamer is not None and stream is not None:
                with stream.lock:
                    if streamer.parking and streamer.can_move:
                        return False  # still parking (an e-stop or a lost link ends it: nothing can move then)
            if not self._finalized:
                self.trigger_shutdown()
            return True

        return done

    def _exit_park_speed(self) -> float:
        backend = self._streamer.backend
        poses = [backend.limiter.last]  # and where the wings are measured (a stroke the rig plays moves them itself)
        telemetry = backend.read_telemetry()
        if telemetry is not None and telemetry.measured:
            poses.append((telemetry.right, telemetry.left))
        distance = max(abs(q - s) for pose in poses for q, s in zip(pose, backend.calibration.safe_pose))
        return max(self._values["preposition_speed"], distance / EXIT_PARK_TIME)

    def destroy_node(self) -> None:
        if self._streamer is not None:  # node_main's grace ran out before the shutdown transition
            self._stop_stream()
            self.get_logger().warning("destroyed before the wings were parked: port closed where they are")
            self._streamer.close(safe_pose=False)
            self._streamer = None
        super().destroy_node()

    # --- inputs
    def _on_profile(self, msg: DownstrokeProfile) -> None:
        streamer = self._streamer
        if streamer is None:
            self._refuse(msg, "driver not configured")
            return
        try:
            ticket = ticket_from_msg(msg)
        except ValueError as error:
            self._refuse(msg, f"invalid profile: {error}")
            return
        if ticket is None:
            self._count("profiles_without_stroke")
            self.get_logger().info(f"profile {msg.command_id} has no stroke to fly ({msg.reason})",
                                   throttle_duration_sec=1.0)
            return
        with self._stream.lock:
            played, estopped = streamer.play(ticket, now=time.monotonic()), streamer.estopped
        if not played:
            self._refuse(msg, ESTOP_REFUSAL if estopped else "driver not active")

    def _refuse(self, msg: DownstrokeProfile, reason: str) -> None:
        self._count("profiles_refused")
        self.get_logger().warning(f"profile {msg.command_id} refused: {reason}", throttle_duration_sec=1.0)
        if self._results is None:
            return  # unconfigured: no publisher (counted, and reported in /diagnostics once configured)
        self._send_result(refused_msg(msg, reason=reason, servo_model="hardware"))

    def _on_wing_commands(self, msg: JointState) -> None:
        streamer = self._streamer
        if streamer is None:
            return
        names, positions = list(msg.name), list(msg.position)
        if len(positions) != len(names) or not all(name in names for name in WING_JOINTS):
            self._count("malformed_wing_commands")
            self.get_logger().warning(f"wing_commands needs one position for each of {WING_JOINTS}, got names "
                                      f"{names[:4]} and {len(positions)} positions", throttle_duration_sec=1.0)
            return
        by_name = dict(zip(names, positions))
        with self._stream.lock:
            streamer.stream(right=by_name[WING_JOINTS[0]], left=by_name[WING_JOINTS[1]], now=time.monotonic())

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._streamer is None:
            response.success, response.message = False, "not configured: no device to stop"
            return response
        with self._stream.lock:
            outcomes = self._streamer.estop()
            active = self._streamer.active
        response.success = True
        response.message = "servos cut; the driver is inactive until it is activated again"
        self.get_logger().warning("E-STOP: servos cut; activate the driver to resume")
        self._publish_results(outcomes)
        if active:
            self.trigger_deactivate()  # the latch is not "active": ros2 lifecycle get says so, activate resumes
        return response

    # --- outputs (the stream thread's tick, under its lock, and its delivery, without)
    def _tick(self, now: float) -> tuple[TickReport, bool]:
        return self._streamer.tick(now=now), self._streamer.active

    def _deliver(self, tick: tuple[TickReport, bool]) -> None:
        report, active = tick
        if active:
            self._publish_telemetry(report.frames, now=time.monotonic())
        self._publish_results(report.results)

    def _on_stream_error(self, error: BaseException) -> None:
        # Never a crash: report, keep the stream alive.
        self.get_logger().error(f"stream tick failed: {error!r}", throttle_duration_sec=1.0)

    def _publish_telemetry(self, frames: tuple[Telemetry, ...], *, now: float) -> None:
        """One RollState and JointState per telemetry frame, stamped with the time the frame describes (``now`` and
        the frames' times are host monotonic, s)."""
        clock_now = self.get_clock().now()
        for telemetry in frames:
            age = min(max(now - telemetry.sampled, 0.0), 1.0)  # a device clock estimate is never in the future
            self._publish_state(telemetry, stamp=(clock_now - Duration(nanoseconds=round(age * 1e9))).to_msg())

    def _publish_state(self, telemetry: Telemetry, *, stamp) -> None:
        roll = telemetry.roll if telemetry.roll is not None else math.nan
        rate = telemetry.roll_rate if telemetry.roll_rate is not None else math.nan
        state = RollState(roll=roll, roll_rate=rate, wing_right=telemetry.right, wing_left=telemetry.left,
                          source="hardware")
        state.header.stamp = stamp
        self._roll_state.publish(state)
        # Without a roll encoder (Maestro) body_roll is left out rather than sent as NaN, which would give
        # robot_state_publisher a NaN transform. Maestro wing positions are the commanded ones (diagnostics: feedback).
        names, positions = list(WING_JOINTS), [telemetry.right, telemetry.left]
        if telemetry.roll is not None:
            names, positions = [ROLL_JOINT, *names], [telemetry.roll, *positions]
        joints = JointState(name=names, position=positions)
        joints.header.stamp = stamp
        self._joint_states.publish(joints)

    def _publish_results(self, outcomes: tuple[StrokeOutcome, ...]) -> None:
        for outcome in outcomes:
            key = {FLOWN: "strokes_flown", INTERRUPTED: "strokes_interrupted", REFUSED: "profiles_refused"}
            if outcome.status in key:
                self._count(key[outcome.status])
            if outcome.status != FLOWN:
                self.get_logger().warning(f"stroke {outcome.ticket.command_id} {outcome.status}: {outcome.reason}",
                                          throttle_duration_sec=1.0)
            if self._results is None:
                continue
            self._send_result(result_msg(outcome, servo_model="hardware"))

    def _send_result(self, msg) -> None:
        """Publish one StrokeResult, stamped now (the only place that does)."""
        publish_result(self._results, msg, stamp=self.get_clock().now().to_msg(), logger=self.get_logger())

    def _profile_publishers(self) -> int:
        count = getattr(self._profile_subscription, "get_publisher_count", None)  # rclpy >= Jazzy
        return count() if count is not None else self.count_publishers(self._profile_subscription.topic_name)

    def _publish_diagnostics(self) -> None:
        streamer, stream = self._streamer, self._stream
        if streamer is None or stream is None:
            return
        publishers = self._profile_publishers()  # a graph query: not under the stream's lock
        with stream.lock:
            status = self._diagnostic_status(streamer, stream, profile_publishers=publishers)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(msg)

    def _diagnostic_status(self, streamer: SetpointStreamer, thread: StreamThread, *,
                           profile_publishers: int) -> DiagnosticStatus:
        backend = streamer.backend
        stats = backend.stats()
        stream = streamer.take_stats(now=time.monotonic())
        if stats.link_state != LinkState.CONNECTED.value:
            level, message = DiagnosticStatus.ERROR, f"link {stats.link_state}: {stats.last_error}"
        elif backend.silent():
            level, message = DiagnosticStatus.ERROR, "device silent"
        elif backend.estopped:
            level, message = DiagnosticStatus.ERROR, "e-stop latched: servos cut, activate the driver to resume"
        elif streamer.active:
            late = timing_problem(stream, stream_rate=self._values["stream_rate"], gap_budget=streamer.gap_budget)
            if late and backend.plays_strokes:
                late += "; the rig plays strokes itself, so only holds and wing_commands are late"
            level, message = (DiagnosticStatus.WARN, f"streaming late: {late}") if late else (DiagnosticStatus.OK,
                                                                                               "streaming")
        else:
            level, message = DiagnosticStatus.OK, "parking" if streamer.parking else "connected, inactive"
        with self._counts_lock:
            counts = dict(self._counts)
        malformed = counts.pop("malformed_wing_commands")
        values = {**{k: getattr(stats, k) for k in stats.__dataclass_fields__},
                  "achieved_rate_hz": f"{stream.achieved_rate_hz:.1f}",
                  "period_jitter_p99_s": f"{stream.period_jitter_p99_s:.6f}",
                  "telemetry_age_s": f"{stream.telemetry_age_s:.4f}",
                  "profile_latency_max_s": f"{stream.profile_latency_max_s:.6f}",
                  "max_period_s": f"{stream.max_period_s:.6f}",
                  "gap_budget_s": f"{streamer.gap_budget:.6f}",
                  "strokes_late": len(stream.late_strokes),
                  "link_down": stats.link_state != LinkState.CONNECTED.value,
                  "feedback": "measured" if backend.provides_feedback else "commanded",
                  "phase": streamer.phase.value,
                  "active": streamer.active,
                  "device_session": backend.session,
                  # The stream thread's scheduling ("off", "SCHED_FIFO <p>", or why it was refused) and the deadlines
                  # it skipped (a tick that ran past them) since configure.
                  "stream_realtime": thread.realtime,
                  "stream_deadlines_skipped": thread.skipped,
                  # Who times a stroke's setpoints: the rig itself (protocol v3) or the host's stream.
                  "strokes_played_by": "device" if backend.plays_strokes else "host stream",
                  # Publishers of downstroke_profile matched to this driver (a planner, a test client): 0 means no
                  # profile can arrive.
                  "profile_publishers": profile_publishers,
                  # As the sim counts them: streamed pairs with a NaN/inf angle, and wing_commands messages without a
                  # position for each wing joint.
                  "setpoints_rejected": streamer.inputs_rejected + malformed,
                  # The sim's keys for the limit check's counts (angle_clamps, rate_limits): setpoint pairs it
                  # clamped or slowed; a streamed pair counts once, when it arrives (as the sim checks it), however
                  # many ticks it is held and re-sent (rate-limited: at most once, at its first shortened re-send).
                  "setpoints_clamped": stats.angle_clamps,
                  "setpoints_rate_limited": stats.rate_limits,
                  **counts}
        if isinstance(backend, RigBackend):
            values["rig_protocol"] = backend.session_version
        if isinstance(backend, DynamixelBackend):
            values["bus_watchdog_s"] = f"{backend.bus_watchdog_units * 0.02:.2f}"
            values["pause_rehandshakes"] = backend.pause_rehandshakes
        status = DiagnosticStatus(level=level, name="rollflap_ros: driver", message=message,
                                  hardware_id=f"{self._values['backend']}@{self._values['port']}",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        return status


def main(argv: list[str] | None = None) -> int:
    sys.setswitchinterval(SWITCH_INTERVAL)  # see SWITCH_INTERVAL: the stream thread gets the GIL soon after its deadline
    return spin_node(DriverNode, argv)


if __name__ == "__main__":
    sys.exit(main())
