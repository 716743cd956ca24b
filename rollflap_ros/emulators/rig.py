"""The rig microcontroller on a pty: servos, roll encoder and the roll physics of the sim (protocol v3, and v2).

The device clock advances in fixed physics steps (default 1 kHz) of :class:`rollflap_ros.sim.rig.RigSimulator`, the
same code as sim_node, so the encoder reports a physically right roll angle for the wing motion the servos make.
Wall time only decides how many steps are due; the telemetry timestamp is the device clock (steps x step period).

The wing servos (:class:`StreamServo`) play the setpoint stream as the firmware does (docs/rig-protocol.md,
"Setpoint playout"): :class:`~rollflap_ros.hardware.clock_map.ClockMap` maps each SETPOINT's host sample time to device time, the setpoint is due
``servo_delay`` (20 ms) after that, and the wing moves in a straight line from one due setpoint to the next, at most
``servo_max_speed`` (100 rad/s). Why this model and not another: docs/measurements.md.

Protocol v3 (docs/rig-protocol.md, "Strokes"): a STROKE is played by the device itself, on its own clock: from its
start instant, each physics step's wing angles are the stroke's kinematics (:class:`~rollflap_ros.domain.stroke.Stroke`
and :class:`~rollflap_ros.domain.stroke.ReturnStroke`, the code the sim and the planner fly) at the step's device time,
and STROKE_EVENTs report its start, its end and its return's end on that clock. Starved of CPU, the emulator catches up
in device time, so a stroke it accepted is flown exactly as planned however late the host or the emulator ran.

Use: ``rollflap emulate --backend rig`` (or ``python -m rollflap_ros.emulators.rig``) prints the pty's path for the
driver's ``port``; in a test, ``RigEmulator(port=..., params=..., stroke_duration=...).start()``.
"""

from __future__ import annotations

import argparse
import math
from collections import deque
from typing import Sequence

from rollflap_ros.base import checks
from rollflap_ros.domain.stroke import motion_bounds
from rollflap_ros.emulators.pty_device import PtyDevice, common_arguments, run_from_command_line
from rollflap_ros.hardware import riglink
from rollflap_ros.hardware.clock_map import ClockMap
from rollflap_ros.hardware.riglink import (ErrorCode, FrameReader, MsgType, Role, Status, StrokeEventKind,
                                          StrokeRefusal)
from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE
from rollflap_ros.model.params import C_STAR_RANGE, I_STAR_RANGE, U_STAR_RANGE, ModelParams
from rollflap_ros.sim.rig import RigSimulator

__all__ = ["DeviceStroke", "RigEmulator", "StreamServo", "main"]

# Most physics steps run per loop pass; beyond it the device falls behind wall time (counted).
_MAX_CATCH_UP = 50
# A v3 stroke starts only from the stroke-start pose: both wings within this of 0 [rad] at its start instant.
START_TOLERANCE = math.radians(1.0)


class DeviceStroke:
    """A STROKE the device accepted: its kinematics and where in it the device is.

    Parameters
    ----------
    frame
        The STROKE message.
    """

    def __init__(self, frame: riglink.StrokeFrame) -> None:
        self.frame = frame
        self.start = frame.start_us * 1e-6
        self.down, self.back = frame.strokes()
        self.end = self.start + self.down.duration + (self.back.duration if self.back is not None else 0.0)
        self.started = False  # STARTED sent
        self.finished = False  # FINISHED sent

    def wings(self, t: float) -> tuple[float, float]:
        """Both wing angles [rad] at device time ``t`` [s]: the stroke-start pose before the start, the down-stroke,
        its return, and then where it ends (the start pose after a return, the down-stroke's end pose without)."""
        tau = t - self.start
        if tau <= self.down.duration or self.back is None:
            q_r, q_l, _, _ = self.down.wings(t=tau)
        else:
            q_r, q_l, _, _ = self.back.wings(t=tau - self.down.duration)
        return float(q_r), float(q_l)

    def max_speed(self) -> float:
        """The largest wing speed of the stroke and its return [rad/s] (:func:`~rollflap_ros.domain.stroke.motion_bounds`)."""
        return max(motion_bounds(stroke=self.down, return_stroke=self.back).speed)


class StreamServo:
    """A wing servo fed a timestamped setpoint stream: the firmware's playout buffer and first-order hold.

    Each setpoint comes with the device time it is due (protocol v2: the host's sample time mapped by
    :class:`~rollflap_ros.hardware.clock_map.ClockMap`, plus the playout delay); between due points the wing moves in a straight line, so the
    stream is rebuilt piecewise-linearly on the host's time base, one playout delay late, whatever the link did to
    the arrival times. A setpoint that arrives after its due time (the link held it longer than the playout
    delay above its floor) finds the wing holding at the previous one: it is played over its own interval (at most
    ``max_interval``) from its arrival, and the rest of the stream keeps that lag, so the wing's motion keeps its
    shape rather than catching up at top speed; the lag is given back when the stream holds still (a setpoint
    equal to the one before, as between strokes) or the buffer runs dry. A setpoint not due after its
    predecessor (a repeated stamp) re-aims the last due point. The first setpoint of a stream, or one after a gap
    longer than the delay, is reached over its interval, at most ``max_interval``. Nothing moves faster than
    ``max_speed``. Angles rad, times s of device time.
    """

    def __init__(self, *, max_interval: float, max_speed: float = math.inf) -> None:
        if not (0.0 < max_interval and math.isfinite(max_interval)) or not max_speed > 0.0:
            raise ValueError(f"StreamServo needs 0 < max_interval < inf and max_speed > 0, "
                             f"got {max_interval!r}, {max_speed!r}")
        self.max_interval, self.max_speed = max_interval, max_speed
        self.reset()

    def reset(self, angle: float = 0.0, now: float = 0.0) -> None:
        """At rest at ``angle`` from device time ``now``; the buffer is emptied and the lag dropped."""
        self._anchor = (float(now), float(angle))  # where the current segment starts
        self._due: deque[tuple[float, float]] = deque()  # (due time, angle), ahead of the anchor
        self._last_scheduled = -math.inf  # the last setpoint's due time before any lag
        self._last_target = math.nan
        self.lag = 0.0  # s the stream runs behind its due times since a late setpoint
        self.late = 0  # setpoints that arrived after their due time

    def angle(self, t: float) -> float:
        """Wing angle at device time ``t`` (non-decreasing from call to call)."""
        while self._due and self._due[0][0] <= t:
            self._anchor = self._due.popleft()
        if not self._due:
            return self._anchor[1]
        (t0, q0), (t1, q1) = self._anchor, self._due[0]
        return q0 + (q1 - q0) * (t - t0) / (t1 - t0) if t > t0 else q0

    def command(self, setpoint: float, *, arrival: float, due: float) -> None:
        """A setpoint arrived at device time ``arrival``, to be reached at device time ``due``."""
        setpoint = float(setpoint)
        here = self.angle(arrival)
        interval = due - self._last_scheduled
        if interval <= 0.0 and self._due:  # not after its predecessor: re-aim the last due point
            self._due[-1] = (self._due[-1][0], setpoint)
            self._last_target = setpoint
            return
        self._last_scheduled = due
        span = min(interval, self.max_interval)
        if setpoint == self._last_target or not self._due:
            self.lag = 0.0  # a hold, or a dry buffer: the stream can start on time again
        target_time = due + self.lag
        if not self._due:  # buffer dry (a gap, a new stream, or this one is late): start from where the wing stands
            if target_time < arrival:  # late: play it over its own interval from now
                self.late += 1
                target_time = arrival + span
                self.lag = target_time - due
            self._anchor = (max(arrival, target_time - span), here)
        self._last_target = setpoint
        self._append(target_time, setpoint)

    def move(self, target: float, *, t_start: float) -> None:
        """Drop the buffer and move straight to ``target`` from ``t_start`` at ``max_speed``."""
        self._anchor = (t_start, self.angle(t_start))
        self._due.clear()
        self._last_scheduled, self._last_target, self.lag = -math.inf, math.nan, 0.0
        self._append(t_start, float(target))

    def _append(self, due: float, target: float) -> None:
        t_prev, q_prev = self._due[-1] if self._due else self._anchor
        due = max(due, t_prev + abs(target - q_prev) / self.max_speed, t_prev + 1e-9)
        self._due.append((due, target))


class RigEmulator(PtyDevice):
    """Emulated rig microcontroller.

    Parameters
    ----------
    params
        Model parameters of the emulated prototype.
    stroke_duration
        Stroke duration t_f, s (scales the dimensionless model to seconds).
    physics_rate_hz
        Physics step rate of the device clock, Hz.
    telemetry_rate_hz
        Default TELEMETRY rate, Hz (a host HELLO may ask for another).
    watchdog_timeout
        Device watchdog: no SETPOINT/HEARTBEAT for this long (device time) -> safe pose, s.
    device_id
        Serial number reported in HELLO.
    version
        Highest protocol version this firmware speaks (change it to test a mismatch): a v3 device also serves a v2
        host (the setpoint stream only), 2 a v2 firmware, 1 a v1 one (refused by every host here).
    servo_max_speed
        Top speed of the emulated wing servos, rad/s (also how fast the watchdog's safe pose is reached).
    servo_max_interval
        Longest move the firmware's first-order hold stretches one setpoint over, s (the first setpoint of a
        stream, one after a gap, or a late one, is reached within this; see :class:`StreamServo`).
    servo_delay
        Playout delay, s (the protocol's :data:`~rollflap_ros.hardware.riglink.PLAYOUT_DELAY`): a SETPOINT is due this long after its host sample time mapped to device time
        (:class:`~rollflap_ros.hardware.clock_map.ClockMap`), so it may be up to this much later than the fastest frame and still be on time.
    clock_window
        Window of the host-clock offset estimate, s of device time (:class:`~rollflap_ros.hardware.clock_map.ClockMap`).
    **kwargs
        :class:`~rollflap_ros.emulators.pty_device.PtyDevice` parameters.

    Attributes
    ----------
    setpoint_log
        ``(perf_counter time, seq, Setpoint)`` of every SETPOINT applied (kept across power-ups).
    session_starts
        Index into ``setpoint_log`` at each power-up (the first is 0): the setpoints from ``session_starts[k]`` on
        came after the k-th. Marked by the power-up itself, under the device's lock, so that no setpoint of the new
        session can be logged before it (a driver re-arms a restarted rig within a millisecond or so).
    playout_log
        ``(device arrival time, device due time)`` of every SETPOINT applied, s (how early each came).
    stroke_log
        ``(perf_counter time, seq, StrokeFrame, device arrival time [s])`` of every STROKE accepted (kept across
        power-ups): what the device played itself, besides the setpoints.
    stroke_events
        Every STROKE_EVENT sent, oldest first.
    resumes
        Index into ``setpoint_log`` -> the wings [rad] when that SETPOINT came, for the first SETPOINT after each
        stroke the device played itself (ended or cut): where the host's stream takes the wings back from.
    session_version
        The protocol version of the current session (0 before a handshake).
    seq_gaps
        Host frames missing according to their seq numbers (since power-up).
    overruns
        Times the physics fell more than ``_MAX_CATCH_UP`` steps behind wall time.
    """

    def __init__(self, *, params: ModelParams | None = None, stroke_duration: float = 0.1,
                 physics_rate_hz: float = 1000.0, telemetry_rate_hz: int = 500,
                 watchdog_timeout: float = 0.25, device_id: int = 0x52464C50,
                 version: int = riglink.PROTOCOL_VERSION, servo_max_speed: float = 100.0,
                 servo_max_interval: float = 0.02, servo_delay: float = riglink.PLAYOUT_DELAY, clock_window: float = 1.0,
                 **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.params = params if params is not None else ModelParams(c_star=1.0)
        self.stroke_duration = stroke_duration
        self.dt = 1.0 / physics_rate_hz
        self.default_rate = telemetry_rate_hz
        self.watchdog_timeout = watchdog_timeout
        self.device_id = device_id
        self.version = version
        self.servo_max_speed = servo_max_speed
        self.servo_max_interval = servo_max_interval
        self.servo_delay = servo_delay
        self.clock_window = clock_window
        self.setpoint_log: list[tuple[float, int, riglink.Setpoint]] = []
        self.session_starts: list[int] = []
        self.playout_log: list[tuple[float, float]] = []
        self.stroke_log: list[tuple[float, int, riglink.StrokeFrame, float]] = []
        self.stroke_events: list[riglink.StrokeEvent] = []
        self.resumes: dict[int, tuple[float, float]] = {}
        self._handed_back = False
        self.seq_gaps = 0
        self.overruns = 0
        self.frame_errors_sent = 0
        self.on_power_up()

    def on_power_up(self) -> None:
        self.session_starts.append(len(self.setpoint_log))
        self.reader = FrameReader()
        self.sim = RigSimulator(params=self.params, stroke_duration=self.stroke_duration)
        self.servos = tuple(StreamServo(max_interval=self.servo_max_interval, max_speed=self.servo_max_speed)
                            for _ in range(2))
        self.host_clock = ClockMap(window=self.clock_window)
        self._pending: list[tuple[float, float, tuple[float, float]]] = []  # (device arrival, due, setpoint)
        self.wings = [0.0, 0.0]
        self.setpoint = [0.0, 0.0]
        self.status = Status(0)
        self.steps = 0
        self.telemetry_every = max(1, round(1.0 / (self.dt * self.default_rate)))
        self._t0 = None
        self._last_feed_step = 0
        self._last_seq = None
        self._applied_seq = 0
        self._tx_seq = 0
        self.session_version = 0
        self._stroke: DeviceStroke | None = None  # accepted, not ended

    # ---- link ------------------------------------------------------------------------------
    def _send(self, message: riglink.Message) -> None:
        version = self.session_version or self.version
        self.send(riglink.encode_frame(message=message, seq=self._tx_seq, version=version))
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF

    def on_bytes(self, data: bytes, now: float) -> None:
        for frame in self.reader.feed(data):
            # The host numbers every frame it sends, so a gap is a lost frame of any type.
            if self._last_seq is not None:
                self.seq_gaps += (frame.seq - self._last_seq - 1) & 0xFFFF
            self._last_seq = frame.seq
            try:
                message = frame.message()
            except ValueError:
                self._send(riglink.ErrorReply(code=ErrorCode.UNKNOWN_TYPE, ref_seq=frame.seq))
                continue
            if isinstance(message, riglink.Hello):
                self._hello(message, frame.seq)
            elif frame.version != self.session_version and not (self.session_version == 0
                                                                and frame.version in self._served()):
                self._send(riglink.ErrorReply(code=ErrorCode.BAD_VERSION, ref_seq=frame.seq))
            elif isinstance(message, riglink.Estop):
                self.status = (self.status | Status.ESTOPPED) & ~Status.ARMED
                self._end_stroke(StrokeEventKind.ABORTED, StrokeRefusal.ESTOPPED)
                self._send(riglink.Ack(acked_type=MsgType.ESTOP, acked_seq=frame.seq))
            elif isinstance(message, riglink.Heartbeat):
                self._last_feed_step = self.steps
            elif isinstance(message, riglink.Setpoint):
                self._setpoint(message, frame.seq, now)
            elif isinstance(message, (riglink.StrokeFrame, riglink.StrokeStop)) and \
                    (self.session_version >= 3 or (self.session_version == 0 and frame.version >= 3)):
                if isinstance(message, riglink.StrokeFrame):
                    self._stroke_frame(message, frame.seq, now)
                else:
                    self._stroke_stop(message)
            else:  # a device-to-host type, or a STROKE in a v2 session
                self._send(riglink.ErrorReply(code=ErrorCode.UNKNOWN_TYPE, ref_seq=frame.seq))

    def _hello(self, hello: riglink.Hello, seq: int) -> None:
        self._end_stroke(StrokeEventKind.ABORTED, StrokeRefusal.NEW_SESSION)
        rate = hello.telemetry_rate_hz or self.default_rate
        self.telemetry_every = max(1, round(1.0 / (self.dt * rate)))
        # The session speaks the lower of the two versions if this firmware serves it (v3 serves v2 hosts too).
        agreed = min(hello.version, self.version)
        served = agreed in self._served()
        self.session_version = agreed if served else 0
        self._send(riglink.Hello(version=agreed if served else self.version, role=Role.DEVICE,
                                 telemetry_rate_hz=round(1.0 / (self.dt * self.telemetry_every)),
                                 device_id=self.device_id))
        if not served:
            self.status &= ~Status.ARMED
            self._send(riglink.ErrorReply(code=ErrorCode.BAD_VERSION, ref_seq=seq))
            return
        self.status = Status.ARMED
        self.host_clock.reset()  # a new session: the host's clock may have restarted
        self._last_feed_step = self.steps
        self._send(riglink.Ack(acked_type=MsgType.HELLO, acked_seq=seq))

    @property
    def playing(self) -> DeviceStroke | None:
        """The stroke the device is playing itself (started, not ended), or None."""
        return self._stroke if self._stroke is not None and self._stroke.started else None

    def _served(self) -> tuple[int, ...]:
        """The protocol versions this firmware serves: its own, and v2 for a v3 firmware."""
        return (2, 3) if self.version >= 3 else (self.version,)

    def _setpoint(self, setpoint: riglink.Setpoint, seq: int, now: float) -> None:
        if self.status & Status.ESTOPPED or not self.status & Status.ARMED:
            code = ErrorCode.ESTOPPED if self.status & Status.ESTOPPED else ErrorCode.NOT_ARMED
            self._send(riglink.ErrorReply(code=code, ref_seq=seq))
            return
        if self._stroke is not None:  # the device owns the wings until the stroke ends: ignored, the stroke goes on
            self._last_feed_step = self.steps
            self._send(riglink.ErrorReply(code=ErrorCode.BUSY, ref_seq=seq))
            return
        if self._handed_back:
            self._handed_back = False
            self.resumes[len(self.setpoint_log)] = (self.wings[0], self.wings[1])
        self.setpoint_log.append((now, seq, setpoint))
        self.setpoint = [setpoint.right, setpoint.left]
        if self._t0 is None:
            self._t0 = now
        # Due at the host's sample time on the device clock plus the playout delay; the servos take it up in the
        # physics step it arrived in (now may be ahead of the steps run so far).
        arrival = now - self._t0
        host = self.host_clock.observe(stamp_us=setpoint.host_time_us, arrival=arrival)
        due = host + self.host_clock.offset + self.servo_delay
        self.playout_log.append((arrival, due))
        self._pending.append((arrival, due, (setpoint.right, setpoint.left)))
        self._applied_seq = seq
        self._last_feed_step = self.steps
        self.status &= ~Status.WATCHDOG

    def _stroke_frame(self, frame: riglink.StrokeFrame, seq: int, now: float) -> None:
        """A STROKE (v3): accept it and play it from its start instant on the device clock, or refuse it."""
        self._last_feed_step = self.steps
        clock = self.steps * self.dt  # the device clock: the physics steps run so far
        start = frame.start_us * 1e-6
        if self.status & Status.ESTOPPED:
            refusal = StrokeRefusal.ESTOPPED
        elif not self.status & Status.ARMED:
            refusal = StrokeRefusal.NOT_ARMED
        elif self._stroke is not None:
            refusal = StrokeRefusal.BUSY
        elif start < clock + self.dt:
            refusal = StrokeRefusal.LATE
        elif start > clock + riglink.MAX_STROKE_LEAD:
            refusal = StrokeRefusal.TOO_EARLY
        else:
            try:
                stroke = DeviceStroke(frame)
            except ValueError:
                refusal = StrokeRefusal.BAD_STROKE
            else:
                refusal = StrokeRefusal.LIMITS if stroke.max_speed() > self.servo_max_speed else StrokeRefusal.NONE
        if refusal is not StrokeRefusal.NONE:
            self._event(frame.stroke_id, StrokeEventKind.REFUSED, refusal, clock)
            return
        self.stroke_log.append((now, seq, frame, clock))
        self._stroke = stroke

    def _stroke_stop(self, stop: riglink.StrokeStop) -> None:
        """STROKE_STOP (v3): end the stroke now, the wings held where they are; answered even if none plays (an
        unarmed device, e.g. one that restarted, answers ERROR NOT_ARMED: it holds nothing of that session)."""
        if not self.status & (Status.ARMED | Status.ESTOPPED):
            self._send(riglink.ErrorReply(code=ErrorCode.NOT_ARMED, ref_seq=self._last_seq or 0))
            return
        self._last_feed_step = self.steps
        if self._stroke is not None and self._stroke.frame.stroke_id == stop.stroke_id:
            self._end_stroke(StrokeEventKind.ABORTED, StrokeRefusal.HOST_STOP)
        else:
            self._event(stop.stroke_id, StrokeEventKind.ABORTED, StrokeRefusal.HOST_STOP, self.steps * self.dt)

    def _event(self, stroke_id: int, kind: StrokeEventKind, code: StrokeRefusal, t: float) -> None:
        event = riglink.StrokeEvent(stroke_id=stroke_id, kind=kind, code=code, device_time_us=round(t * 1e6))
        self.stroke_events.append(event)
        self._send(event)

    def _end_stroke(self, kind: StrokeEventKind, code: StrokeRefusal) -> None:
        """End the accepted stroke, if any, reporting ``kind`` (ABORTED, or REFUSED before it started)."""
        stroke, self._stroke = self._stroke, None
        if stroke is None:
            return
        if not stroke.started:
            kind = StrokeEventKind.REFUSED
        self._event(stroke.frame.stroke_id, kind, code, self.steps * self.dt)
        self._hold_here(self.steps * self.dt)

    def _hold_here(self, t: float) -> None:
        """The servos' playout starts afresh from where the wings are (after a stroke the device played)."""
        self._handed_back = True
        self._pending.clear()
        for servo, angle in zip(self.servos, self.wings):
            servo.reset(angle, t)

    def recentre(self) -> None:
        """What the rig's operator does between trials: the body at rest at roll 0 (the wings are not touched)."""
        with self._lock:
            self.sim.reset(wing_right=self.wings[0], wing_left=self.wings[1])

    # ---- device main loop ------------------------------------------------------------------
    def on_tick(self, now: float) -> None:
        if self._t0 is None:
            self._t0 = now
        due = int((now - self._t0) / self.dt) - self.steps
        if due > _MAX_CATCH_UP:
            self.overruns += 1
            lost = (due - _MAX_CATCH_UP) * self.dt
            self._t0 += lost  # give up on real time rather than stall
            # Device time now runs `lost` behind the host's: shift what was stamped on the old base with it, or the
            # slewed offset would play the stream up to `lost` late for seconds (measured: 10-16 ms under CPU load,
            # past the driver's 30 ms result delay; a real firmware's clock does not jump).
            self.host_clock.shift(seconds=-lost)
            self._pending = [(arrival - lost, due - lost, setpoint) for arrival, due, setpoint in self._pending]
            due = _MAX_CATCH_UP
        for _ in range(due):
            self._step()

    def _step(self) -> None:
        t_start, t_end = self.steps * self.dt, (self.steps + 1) * self.dt
        armed = bool(self.status & Status.ARMED)
        if self._stroke is not None:
            self._last_feed_step = self.steps  # a stroke accepted is the host's order: the watchdog counts from its end
        if armed and not self.status & Status.WATCHDOG and \
                (self.steps - self._last_feed_step) * self.dt > self.watchdog_timeout:
            self._end_stroke(StrokeEventKind.ABORTED, StrokeRefusal.WATCHDOG)
            self.status |= Status.WATCHDOG
            self.setpoint = [0.0, 0.0]
            self._pending.clear()
            for servo in self.servos:
                servo.move(0.0, t_start=t_start)
        if self.status & Status.ESTOPPED:  # e-stop cuts the servos: the wings stay put
            self._pending.clear()
            for servo, angle in zip(self.servos, self.wings):
                servo.reset(angle, t_end)
            rates = [0.0, 0.0]
        elif self._stroke is not None and t_end > self._stroke.start:
            rates = self._play_stroke(t_start, t_end)
        else:
            while self._pending and self._pending[0][0] <= t_end:
                arrival, due, setpoint = self._pending.pop(0)
                for servo, value in zip(self.servos, setpoint):
                    servo.command(value, arrival=max(arrival, t_start), due=due)
            angles = [servo.angle(t_end) for servo in self.servos]
            # The servos move in straight lines: the step's mean rate is its rate from start to end (a step's rate
            # taken from the one before would lag each change of speed by half a step: C* fitted 1-3 % low).
            rates = [(new - old) / self.dt for new, old in zip(angles, self.wings)]
            self.wings = angles
        self._physics(rates)
        self.steps += 1
        if self.status & (Status.ARMED | Status.ESTOPPED) and self.steps % self.telemetry_every == 0:
            state = self.sim.state
            self._send(riglink.Telemetry(
                timestamp_us=round(self.steps * self.dt * 1e6), roll=float(state.roll),
                roll_rate=float(state.roll_rate), right=self.wings[0], left=self.wings[1],
                status=self.status, setpoint_seq=self._applied_seq))

    def _play_stroke(self, t_start: float, t_end: float) -> list[float]:
        """One physics step of the accepted stroke: the wings at its kinematics at ``t_end``, in a straight line from
        where they were; its events as the step passes their instants. Returns the step's wing rates [rad/s]."""
        stroke = self._stroke
        if not stroke.started:
            if max(abs(q) for q in self.wings) > START_TOLERANCE:
                self._end_stroke(StrokeEventKind.REFUSED, StrokeRefusal.NOT_AT_START)
                return [0.0, 0.0]
            stroke.started = True
            self._event(stroke.frame.stroke_id, StrokeEventKind.STARTED, StrokeRefusal.NONE, stroke.start)
        angles = list(stroke.wings(min(t_end, stroke.end)))
        rates = [(new - old) / self.dt for new, old in zip(angles, self.wings)]
        self.wings = angles
        self.setpoint = list(angles)
        down_end = stroke.start + stroke.down.duration
        if not stroke.finished and t_end >= down_end:
            stroke.finished = True
            self._event(stroke.frame.stroke_id, StrokeEventKind.FINISHED, StrokeRefusal.NONE, down_end)
        if t_end >= stroke.end:
            if stroke.back is not None:
                self._event(stroke.frame.stroke_id, StrokeEventKind.RETURNED, StrokeRefusal.NONE, stroke.end)
            self._stroke = None
            self._last_feed_step = self.steps
            self._hold_here(t_end)
        return rates

    def _physics(self, rates: list[float]) -> None:
        self.sim.step(dt=self.dt, wing_right=self.wings[0], wing_left=self.wings[1],
                      wing_rate_right=rates[0], wing_rate_left=rates[1], wing_rates_mid=tuple(rates),
                      wing_rates_start=tuple(rates))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common_arguments(parser)
    parser.add_argument("--c-star", type=float, default=1.0, help="aerodynamic parameter C*")
    parser.add_argument("--i-star", type=float, default=0.0, help="wing inertia ratio I*")
    parser.add_argument("--u-star", type=float, default=0.0, help="dimensionless forward speed U")
    parser.add_argument("--stroke-duration", type=float, default=0.1, help="stroke duration t_f, s")
    parser.add_argument("--telemetry-rate", type=int, default=500, help="default TELEMETRY rate, Hz")


def build(args: argparse.Namespace) -> RigEmulator:
    """The emulated rig of the command line's flags, each checked against the model's range (ValueError)."""
    checks.within("--c-star", args.c_star, *C_STAR_RANGE)
    checks.within("--i-star", args.i_star, *I_STAR_RANGE)
    checks.within("--u-star", args.u_star, *U_STAR_RANGE)
    checks.within("--stroke-duration", args.stroke_duration, *STROKE_DURATION_RANGE, unit="s")
    checks.within("--telemetry-rate", args.telemetry_rate, 1, 1000, unit="Hz")  # at most the physics rate
    return RigEmulator(port=args.port, params=ModelParams(c_star=args.c_star, i_star=args.i_star,
                                                          u_star=args.u_star),
                       stroke_duration=args.stroke_duration, telemetry_rate_hz=args.telemetry_rate)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m rollflap_ros.emulators.rig``: serve an emulated rig."""
    run_from_command_line(argv=argv, description=__doc__, add_arguments=add_arguments, build=build,
                          argv_description="rig emulator")


if __name__ == "__main__":
    main()
