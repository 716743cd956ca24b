"""Flying strokes and streamed wing setpoints on the simulated rig: scheduling, servos, limits, per-stroke results.

Build a :class:`RigFlight` from a :class:`~rollflap_ros.sim.rig.RigSimulator`, two servo models
(:mod:`rollflap_ros.sim.servo`) and the wings' :class:`~rollflap_ros.domain.limits.JointLimits`; hand it strokes with
:meth:`RigFlight.queue` or setpoints with :meth:`RigFlight.stream`, and call :meth:`RigFlight.tick` at the physics
rate (the sim node does). Everything that a stroke does to the simulated rig is decided here.

Every setpoint, from a stroke or streamed, passes the one limit check both rigs share
(:class:`rollflap_ros.domain.limits.SetpointLimiter`, :attr:`RigFlight.limiter`), with the angle range and, when
the limits have one, the speed limit of the wings (the sim node gives the rig's,
:data:`rollflap_ros.domain.limits.WING_MAX_SPEED`): a pair with a NaN/inf angle is rejected (both wings hold their
last good angle), an out-of-range one clamped, a step faster than the speed limit shortened, each counted once per
pair. The speed limit acts as on the rig (the driver's :mod:`rollflap_ros.hardware.streamer`):

- a stroke's setpoints (and the way back to the start pose) pass it one sub-step at a time, each step bounded by
  ``max_speed`` times the sub-step's duration. A stroke whose joint speed stays within the limit (its peak,
  ``2 * sweep / t_f``, at most ``max_speed``: what the planner's ``max_wing_speed`` ensures) is flown exactly as
  planned, its planned rates included (a step longer than the limit allows only by rounding is within it,
  :data:`~rollflap_ros.domain.limits.STEP_TOLERANCE`); a faster one is slowed where it is too fast, and its
  outcome counts the pairs that were (``setpoints_rate_limited``), as on the rig;
- a streamed pair is checked (rejected or clamped, counted) when it arrives, and held: each tick moves the wings
  towards it by at most ``max_speed * dt``, counted as rate-limited at most once per pair, at its first shortened
  step (a 1.5 rad step at 60 rad/s takes 25 ms, not one tick).

How fast the wings then follow the limited setpoints is the servo model's (``IdealServo`` at once, ``LagServo``
with its lag and its own ``max_speed``).

Two modes (``trial_from_rest``):

- False (the default; continuous, as the real rig is): ψ and its rate carry over from stroke to stroke; the flown roll is measured
  from the stroke's start (ψ at the end minus ψ at the start). After a down-stroke whose ticket has a
  ``return_stroke``, that return is flown at once through the same sub-step machinery, and the outcome is released
  only when it has ended, with ``return_roll`` (ψ at the return's end minus ψ at the down-stroke's end) and
  ``return_roll_rate``. Without one, the wings hold the down-stroke's final pose. Every stroke starts as on the
  driver (:class:`~rollflap_ros.hardware.stroke_player.StrokePlayer`): the wings are brought back to the start pose
  at ``preposition_speed`` if they are not there (each setpoint through the limit check, as a stroke's), rest there
  for ``settle_time`` (in whole ticks; after a return or a reset they are there already), and then the stroke flies.
- True: each stroke is one trial from rest, as in the paper's trials. When a stroke starts, the rig is returned to
  its start pose (roll 0, wings at their stroke-start position, all at rest), as a trial rig is re-centred between
  trials; the flown roll is the roll at the end of the stroke. A ticket's return stroke is not flown (the return
  fields of the outcome are NaN): the next trial starts from rest anyway.

:meth:`RigFlight.reset` and :meth:`RigFlight.reconfigure` re-centre the rig in both modes (body at rest at ψ = 0, wings
at the start pose). Streamed setpoints (``/wing_commands``) never reset anything.

What becomes of a stroke handed to :meth:`RigFlight.queue` (each gets exactly one :class:`StrokeOutcome`):

- FLOWN: it ran to its end (returned by :meth:`RigFlight.tick`).
- SUPERSEDED: it was still waiting when it was dropped from the queue, never started (NaN roll): a newer stroke
  arrived while ``max_queued`` strokes were waiting (the OLDEST waiting one makes room; returned by
  :meth:`RigFlight.queue`), or :meth:`RigFlight.reset` emptied the queue.
- INTERRUPTED: it had started and was cut short by :meth:`RigFlight.reset` or :meth:`RigFlight.reconfigure`; the
  roll, roll rate, tracking error and setpoint counts are those up to the cut. Cut during its return (continuous
  mode), the down-stroke's roll and rate are whole and ``return_roll``/``return_roll_rate`` are those at the cut; the
  reason says "during its return".

A stroke whose wings are still being brought to the start pose has not started: :meth:`RigFlight.reset` drops it
(SUPERSEDED), :meth:`RigFlight.reconfigure` keeps it, first in line. A flying stroke is never cut by a newer one.
(REFUSED is for profiles a rig will not take at all; they never reach this module.)
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from rollflap_ros.base import checks
from rollflap_ros.domain.limits import JointLimits, SetpointLimiter
from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, SUPERSEDED, StrokeOutcome, StrokeTicket
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.sim.rig import RigSimulator
from rollflap_ros.sim.servo import IdealServo

# A stroke's sub-step schedule is sampled this many physics ticks at a time [ticks]: bounded memory whatever the
# stroke's duration and the physics rate (a 10 s stroke at 100 kHz is 1e6 ticks), one vectorised kinematics call per
# chunk instead of one per tick.
SCHEDULE_CHUNK = 1000

# The achieved wings count as at the stroke-start pose within this [rad] (the driver's StrokePlayer.start_tolerance):
# only a lagging servo model is ever off the setpoint it was sent.
START_TOLERANCE = math.radians(0.5)

# What RigFlight is doing with its active ticket.
_IDLE, _PREPOSITION, _DOWN, _RETURN = "idle", "preposition", "down-stroke", "return"


def _limiter(limits: JointLimits, counted: SetpointLimiter | None = None) -> SetpointLimiter:
    """The limit check for both wings with ``limits`` (angle range and speed limit, if any), at the start pose; it
    carries on the counts of ``counted``, if given."""
    limiter = SetpointLimiter(joints=(limits, limits), safe_pose=(0.0, 0.0))
    if counted is not None:
        limiter.nonfinite_count = counted.nonfinite_count
        limiter.angle_clamp_count = counted.angle_clamp_count
        limiter.rate_limit_count = counted.rate_limit_count
    return limiter


@dataclass
class RigFlight:
    """The simulated rig with its two wing servos, flying queued strokes or streamed setpoints.

    Parameters
    ----------
    rig : RigSimulator
        Body roll dynamics in seconds.
    servo_right, servo_left
        Servo models with ``update(*, setpoint, dt, setpoint_rate) -> (angle, rate)`` and ``reset(angle=0.0)``.
    limits : JointLimits
        Angle range of each wing [rad] (down-stroke positive from the stroke-start position; the start pose, 0, inside
        it) and its speed limit [rad/s] (``max_speed``; None: none). Every setpoint, from a stroke or streamed,
        passes :attr:`limiter` with these before it reaches a servo.
    max_queued : int or None
        Most strokes that may wait behind the flying one (>= 1); None for no bound. A stroke queued beyond it
        supersedes the oldest waiting one.
    trial_from_rest : bool
        False (default): continuous, as the real rig, ψ carries over, return strokes are flown. True: every stroke
        is a trial from rest (the rig is re-centred when it starts). See the module docstring.
    preposition_speed : float
        Continuous mode: wing speed [rad/s] (> 0) of the setpoints that bring the wings back to the start pose
        before a stroke, when no return stroke (or reset) did.
    settle_time : float
        Continuous mode: how long [s] (>= 0) the wings rest at the start pose before each stroke flies (rounded up
        to whole ticks).

    Attributes
    ----------
    limiter : SetpointLimiter
        The limit check; its ``nonfinite_count``, ``angle_clamp_count``, ``rate_limit_count`` are the setpoint pairs
        rejected, clamped, rate-limited so far.
    """

    rig: RigSimulator
    servo_right: object
    servo_left: object
    limits: JointLimits
    max_queued: int | None = None
    trial_from_rest: bool = False
    preposition_speed: float = 1.0
    settle_time: float = 0.05
    limiter: SetpointLimiter = field(init=False)
    _queue: deque = field(default_factory=deque)
    _active: StrokeTicket | None = None
    _phase: str = _IDLE
    _segment: Stroke | ReturnStroke | None = None  # what is flying: the active ticket's stroke or its return
    _elapsed: float = 0.0  # since the segment's start [s]
    _settled: float = 0.0  # time at rest at the start pose so far [s]
    _roll_at_start: float = 0.0  # ψ when the down-stroke started [rad]
    _roll_at_down_end: float = 0.0  # ψ when the down-stroke ended [rad]
    _down: tuple[float, float] = (math.nan, math.nan)  # the flown down-stroke's roll [rad] and final rate [rad/s]
    _streamed: tuple[float, float] | None = None  # the held streamed pair, checked (finite, inside the range)
    _streamed_rate_counted: bool = False  # whether the held pair counted as rate-limited already
    _wings: tuple[float, float] = (0.0, 0.0)
    _max_error: float = 0.0
    _counts_at_start: tuple[int, int, int] = (0, 0, 0)
    _schedule: deque = field(default_factory=deque)
    _schedule_dt: float = math.nan
    _schedule_origin: float = 0.0  # the schedule's ticks end at origin + k dt, k = 1 … _schedule_ticks
    _schedule_ticks: int = 0
    _schedule_next: int = 1  # the next k to sample
    _schedule_last: float = 0.0  # the last end time sampled so far [s]

    def __post_init__(self) -> None:
        if self.max_queued is not None and not (
                isinstance(self.max_queued, int) and not isinstance(self.max_queued, bool) and self.max_queued >= 1):
            checks.fail("max_queued", "an int >= 1 or None", self.max_queued)
        self._check_mode(trial_from_rest=self.trial_from_rest, preposition_speed=self.preposition_speed,
                         settle_time=self.settle_time)
        self.limiter = _limiter(self.limits)

    @staticmethod
    def _check_mode(*, trial_from_rest: bool, preposition_speed: float, settle_time: float) -> None:
        checks.boolean("trial_from_rest", trial_from_rest)
        checks.positive("preposition_speed", preposition_speed, unit="rad/s")
        checks.non_negative("settle_time", settle_time, unit="s")

    @property
    def _ideal_servos(self) -> bool:
        return isinstance(self.servo_right, IdealServo) and isinstance(self.servo_left, IdealServo)

    def queue(self, ticket: StrokeTicket) -> StrokeOutcome | None:
        """Fly ``ticket`` after the strokes already queued (from the next tick if none is flying).

        Returns
        -------
        StrokeOutcome or None
            When ``max_queued`` strokes were already waiting: the SUPERSEDED outcome of the oldest waiting one, which
            is dropped to make room (its reason names ``ticket``'s command id). None otherwise.
        """
        superseded = None
        if self.max_queued is not None and len(self._queue) >= self.max_queued:
            oldest = self._queue.popleft()
            superseded = StrokeOutcome.not_flown(
                ticket=oldest, status=SUPERSEDED,
                reason=f"superseded by command {ticket.command_id} while waiting: at most {self.max_queued} "
                       f"strokes wait behind the flying one")
        self._queue.append(ticket)
        return superseded

    @property
    def queued(self) -> int:
        """How many strokes are waiting (not counting the one flying)."""
        return len(self._queue)

    def stream(self, *, right: float, left: float) -> None:
        """Hold these wing setpoints [rad] from the next tick on (ignored while a stroke is flying).

        They are checked and counted once, here: a pair with a NaN/inf angle is rejected (both wings hold their last
        good angle), an out-of-range one clamped. Each tick then moves the wings towards the held pair within the
        speed limit (counted as rate-limited at most once, at the first step the limit shortens).
        """
        verdict = self.limiter.check(right=right, left=left)
        self._streamed = (verdict.right, verdict.left)
        self._streamed_rate_counted = False

    @property
    def busy(self) -> bool:
        """Whether a stroke is flying or queued."""
        return self._active is not None or bool(self._queue)

    @property
    def wings(self) -> tuple[float, float]:
        """Achieved wing joint angles (right, left) [rad]."""
        return self._wings

    def reset(self, *, reason: str = "reset") -> list[StrokeOutcome]:
        """Drop queued strokes and streamed setpoints; put the rig at rest in its start pose.

        Parameters
        ----------
        reason : str
            What asked for it, for the outcomes' reasons (e.g. "~/reset").

        Returns
        -------
        list of StrokeOutcome
            The INTERRUPTED outcome of the stroke that was flying (if one was), then a SUPERSEDED outcome for each
            waiting stroke, oldest first: nothing handed to :meth:`queue` goes without an outcome.
        """
        outcomes = []
        if self._phase is _PREPOSITION:
            outcomes.append(StrokeOutcome.not_flown(
                ticket=self._active, status=SUPERSEDED,
                reason=f"dropped by {reason} before it started (its wings were on their way to the start pose)"))
        elif self._active is not None:
            outcomes.append(self._interrupted(reason=reason))
        outcomes += [StrokeOutcome.not_flown(ticket=t, status=SUPERSEDED,
                                             reason=f"dropped from the queue by {reason} before it started")
                     for t in self._queue]
        self._queue.clear()
        self._drop_active()
        self._streamed = None
        self._return_to_start()
        return outcomes

    def reconfigure(self, *, rig: RigSimulator, servo_right: object, servo_left: object, limits: JointLimits,
                    trial_from_rest: bool | None = None, preposition_speed: float | None = None,
                    settle_time: float | None = None, reason: str = "reconfigured") -> StrokeOutcome | None:
        """Fly from now on with another rig model, servos, wing limits (and mode: None keeps it); the rig is put at
        rest in its start pose (ψ = 0).

        Waiting strokes stay queued (they are flown with the new rig), a stroke whose wings were being brought to the
        start pose stays first in line, and the setpoint counters keep counting; streamed setpoints are dropped.

        Returns
        -------
        StrokeOutcome or None
            The INTERRUPTED outcome of the stroke that was flying (cut at this moment, ``reason`` saying why), or
            None if none was.
        """
        mode = {"trial_from_rest": self.trial_from_rest if trial_from_rest is None else trial_from_rest,
                "preposition_speed": self.preposition_speed if preposition_speed is None else preposition_speed,
                "settle_time": self.settle_time if settle_time is None else settle_time}
        self._check_mode(**mode)
        limiter = _limiter(limits, counted=self.limiter)
        waiting = self._active if self._phase is _PREPOSITION else None
        outcome = None if self._active is None or waiting is not None else self._interrupted(reason=reason)
        self.rig, self.servo_right, self.servo_left, self.limits = rig, servo_right, servo_left, limits
        self.trial_from_rest, self.preposition_speed, self.settle_time = (
            mode["trial_from_rest"], mode["preposition_speed"], mode["settle_time"])
        self.limiter = limiter
        self._drop_active()
        self._streamed = None
        self._return_to_start()
        if waiting is not None:
            self._take_up(waiting)  # at the start pose now: it flies once it has rested there (from rest: at once)
        return outcome

    def tick(self, *, dt: float) -> StrokeOutcome | None:
        """Advance the rig by ``dt`` [s]; return the outcome of a stroke that ended in this tick, if any.

        A stroke's tick is split at the wings' peak-speed times, where their accelerations jump: stepping across such
        a kink costs the rig's RK4 its order (0.013 deg instead of 1e-5 deg at 1 kHz for a 50 deg roll). A return
        stroke starts where its down-stroke ended, inside the tick, and is split the same way.
        """
        if self._active is None and self._queue:
            self._take_up(self._queue.popleft())
        if self._phase is _PREPOSITION:
            return self._preposition(dt=dt)
        if self._active is None:
            target = self._streamed_step(dt=dt) if self._streamed is not None else self.limiter.last
            self._advance(dt=dt, target=target, rates=(None, None), mid_rates=None)
            return None
        return self._fly(dt=dt, span=dt)

    def _fly(self, *, dt: float, span: float) -> StrokeOutcome | None:
        """Fly the next ``span`` [s] of the segment (the rest of a tick of ``dt`` s), and what follows it."""
        while True:
            segment = self._segment
            tick_end = self._elapsed + span
            for t, q_r, q_l, qd_r, qd_l, mid_r, mid_l in self._substeps(dt=dt, end=min(tick_end, segment.duration)):
                planned = (q_r, q_l)
                target = self._checked(planned, dt=t - self._elapsed)
                exact = target == planned  # unless the limit check changed the setpoint
                rates = (qd_r, qd_l) if exact else (None, None)
                # Ideal servos move exactly as planned, so the rig may use the plan's rates inside the step too.
                mid = (mid_r, mid_l) if exact and self._ideal_servos else None
                self._advance(dt=t - self._elapsed, target=target, rates=rates, mid_rates=mid)
                self._elapsed = t
            if self._elapsed < segment.duration - 1e-12:
                return None
            rest = tick_end - self._elapsed
            if self._phase is _DOWN and not self.trial_from_rest and self._active.return_stroke is not None:
                self._begin_return(dt=dt, rest=rest)
                if rest <= 1e-12:
                    return None
                span = rest  # the return flies on in this tick
                continue
            outcome = self._finish()  # measured at the segment's end, as predicted
            if rest > 1e-12:  # the rest of the tick at rest in the final pose: the rig's clock stays the caller's
                self._advance(dt=rest, target=self.limiter.last, rates=(None, None), mid_rates=None)
            return outcome

    def _preposition(self, *, dt: float) -> StrokeOutcome | None:
        """One tick of bringing the wings back to the start pose and resting there; the stroke flies once rested."""
        if self._at_start_pose():
            if self._settled >= self.settle_time - 1e-12:
                self._begin_down()
                return self._fly(dt=dt, span=dt)
            self._settled += dt
            self._advance(dt=dt, target=self.limiter.last, rates=(None, None), mid_rates=None)
            return None
        self._settled = 0.0
        step = self.preposition_speed * dt
        # Each wing by at most `step` towards 0: the setpoints move at preposition_speed at most.
        toward = tuple(q - min(max(q, -step), step) for q in self.limiter.last)
        self._advance(dt=dt, target=self._checked(toward, dt=dt), rates=(None, None), mid_rates=None)
        return None

    def _at_start_pose(self) -> bool:
        return (self.limiter.last == (0.0, 0.0)
                and max(abs(self._wings[0]), abs(self._wings[1])) <= START_TOLERANCE)

    def _substeps(self, *, dt: float, end: float) -> list[tuple[float, ...]]:
        """The segment's sub-steps up to ``end`` [s] at ticks of ``dt`` s: (end time, both angles, both rates, both
        mid-step rates)."""
        if dt != self._schedule_dt:
            self._plan_schedule(dt)
        rows = []
        while (self._schedule or self._extend_schedule()) and self._schedule[0][0] <= end + 1e-12:
            rows.append(self._schedule.popleft())
        return rows

    def _plan_schedule(self, dt: float, origin: float | None = None) -> None:
        # The rest of the segment at this tick size: ticks ending at origin + k dt (the last one at its end: the
        # flown roll is measured at the end of the stroke, as predicted), split at the kinks. The origin is now (a
        # tick's start) unless given: a return starting inside a tick keeps the tick grid. Sampled SCHEDULE_CHUNK
        # ticks at a time by _extend_schedule; the rows are the same whatever the chunk size.
        origin = self._elapsed if origin is None else origin
        self._schedule, self._schedule_dt = deque(), dt
        self._schedule_origin, self._schedule_last = origin, self._elapsed
        self._schedule_ticks = max(1, math.ceil((self._segment.duration - origin) / dt - 1e-9))
        self._schedule_next = 1

    def _extend_schedule(self) -> bool:
        """Sample the schedule's next chunk of ticks (one vectorised kinematics call); False if none is left."""
        first = self._schedule_next
        if first > self._schedule_ticks:
            return False
        stroke, dt = self._segment, self._schedule_dt
        last = min(first + SCHEDULE_CHUNK - 1, self._schedule_ticks)
        tick_ends = np.minimum(self._schedule_origin + dt * np.arange(first, last + 1), stroke.duration)
        lo, hi = self._schedule_last, float(tick_ends[-1])
        ends = np.union1d(tick_ends, [k for k in stroke.kinks if lo < k <= hi])
        mids = 0.5 * (np.concatenate(([lo], ends[:-1])) + ends)
        q_r, q_l, qd_r, qd_l = stroke.wings(t=np.concatenate((ends, mids)))
        n = len(ends)
        self._schedule.extend(zip(ends.tolist(), q_r[:n].tolist(), q_l[:n].tolist(), qd_r[:n].tolist(),
                                  qd_l[:n].tolist(), qd_r[n:].tolist(), qd_l[n:].tolist()))
        self._schedule_next, self._schedule_last = last + 1, hi
        return True

    def _advance(self, *, dt: float, target: tuple[float, float], rates: tuple[float | None, float | None],
                 mid_rates: tuple[float, float] | None) -> None:
        angle_r, rate_r = self.servo_right.update(setpoint=target[0], dt=dt, setpoint_rate=rates[0])
        angle_l, rate_l = self.servo_left.update(setpoint=target[1], dt=dt, setpoint_rate=rates[1])
        self.rig.step(dt=dt, wing_right=angle_r, wing_left=angle_l, wing_rate_right=rate_r, wing_rate_left=rate_l,
                      wing_rates_mid=mid_rates)
        self._wings = (angle_r, angle_l)
        self._max_error = max(self._max_error, abs(angle_r - target[0]), abs(angle_l - target[1]))

    def _checked(self, target: tuple[float, float], *, dt: float) -> tuple[float, float]:
        """``target`` [rad] through the limit check, as the step of a (sub-)step of ``dt`` s; counted."""
        limited = self.limiter.limit(right=target[0], left=target[1], dt=dt)
        return (limited.right, limited.left)

    def _streamed_step(self, *, dt: float) -> tuple[float, float]:
        """This tick's step [rad] towards the held streamed pair (counted when it arrived): within the speed limit,
        counted as rate-limited once per pair, as the driver re-sends a held pair."""
        limiter = self.limiter
        with limiter.counting(nonfinite=False, angle_clamped=False, rate_limited=not self._streamed_rate_counted):
            limited = limiter.limit(right=self._streamed[0], left=self._streamed[1], dt=dt)
        self._streamed_rate_counted |= limited.rate_limited
        return (limited.right, limited.left)

    def _counts(self) -> tuple[int, int, int]:
        limiter = self.limiter
        return (limiter.nonfinite_count, limiter.angle_clamp_count, limiter.rate_limit_count)

    def _take_up(self, ticket: StrokeTicket) -> None:
        """Make ``ticket`` the active one: a trial from rest flies from the next tick; in continuous mode it flies
        once the wings are (back) at the start pose and have rested there for settle_time."""
        self._active = ticket
        if self.trial_from_rest:
            self._return_to_start()
            self._begin_down()
        else:
            self._phase, self._settled = _PREPOSITION, 0.0

    def _begin_down(self) -> None:
        self._phase, self._segment = _DOWN, self._active.stroke
        self._elapsed = 0.0
        self._schedule_dt = math.nan
        self._max_error = 0.0
        self._counts_at_start = self._counts()
        self._roll_at_start = self.rig.state.roll

    def _begin_return(self, *, dt: float, rest: float) -> None:
        """The down-stroke has just ended, ``rest`` [s] before the end of the tick: its return flies from here."""
        state = self.rig.state
        self._down = (float(state.roll - self._roll_at_start), float(state.roll_rate))
        self._roll_at_down_end = state.roll
        self._phase, self._segment = _RETURN, self._active.return_stroke
        self._elapsed = 0.0
        if rest > 1e-12:  # the return's ticks end where the caller's do: the first one `rest` from now
            self._plan_schedule(dt, origin=rest - dt)
        else:
            self._schedule_dt = math.nan

    def _drop_active(self) -> None:
        self._active, self._phase, self._segment = None, _IDLE, None

    def _outcome(self, *, status: str = FLOWN, reason: str = "") -> StrokeOutcome:
        """The active stroke's outcome so far: roll and roll rate now (or at the down-stroke's end and now, during
        its return), tracking error and setpoint counts so far."""
        state = self.rig.state
        rejected, clamped, rate_limited = (now - then for now, then in zip(self._counts(), self._counts_at_start))
        if self._phase is _RETURN:
            (flown, rate), returned = self._down, (float(state.roll - self._roll_at_down_end), float(state.roll_rate))
        else:
            flown, rate, returned = float(state.roll - self._roll_at_start), float(state.roll_rate), (math.nan,) * 2
        return StrokeOutcome(
            ticket=self._active, flown_roll=flown, final_roll_rate=rate,
            max_wing_tracking_error=self._max_error,
            setpoints_rejected=rejected, setpoints_clamped=clamped, setpoints_rate_limited=rate_limited,
            status=status, reason=reason, return_roll=returned[0], return_roll_rate=returned[1],
        )

    def _interrupted(self, *, reason: str) -> StrokeOutcome:
        duration = self._active.stroke.duration
        if self._phase is _RETURN:
            return self._outcome(status=INTERRUPTED,
                                 reason=f"interrupted by {reason} during its return, at {self._elapsed:.6g} s of the "
                                        f"{self._segment.duration:g} s return (the {duration:g} s stroke was flown)")
        return self._outcome(status=INTERRUPTED,
                             reason=f"interrupted by {reason} at {self._elapsed:.6g} s of the {duration:g} s stroke")

    def _finish(self) -> StrokeOutcome:
        outcome = self._outcome()
        if self._phase is _RETURN:
            final = (0.0, 0.0)  # a return ends at the start pose (its last sample is that up to rounding)
        else:
            final = self._segment.wings(t=self._segment.duration)
        self.limiter.reset(right=float(final[0]), left=float(final[1]))  # held from here on, inside the limits
        self._drop_active()
        return outcome

    def _return_to_start(self) -> None:
        self.rig.reset()
        self.servo_right.reset(angle=0.0)
        self.servo_left.reset(angle=0.0)
        self.limiter.reset(right=0.0, left=0.0)
        self._wings = (0.0, 0.0)


@dataclass
class RollSensor:
    """The rig's roll measurement: truth plus a constant bias and white Gaussian noise [rad]."""

    noise_stddev: float = 0.0
    bias: float = 0.0
    seed: int | None = None

    def __post_init__(self) -> None:
        checks.non_negative("noise_stddev", self.noise_stddev, unit="rad")
        checks.finite("bias", self.bias)
        self._rng = np.random.default_rng(self.seed)

    def measure(self, *, roll: float) -> float:
        """A measurement of ``roll`` [rad]."""
        noise = self._rng.normal(0.0, self.noise_stddev) if self.noise_stddev > 0.0 else 0.0
        return roll + self.bias + noise
