"""Flying strokes and streamed wing setpoints on the simulated rig: scheduling, servos, limits, per-stroke results.

Build a :class:`RigFlight` from a :class:`~rollflap_ros.sim.rig.RigSimulator`, two servo models
(:mod:`rollflap_ros.sim.servo`) and the wings' :class:`~rollflap_ros.domain.limits.JointLimits`; hand it strokes with
:meth:`RigFlight.queue` or setpoints with :meth:`RigFlight.stream`, and call :meth:`RigFlight.tick` at the physics
rate (the sim node does). Everything that a stroke does to the simulated rig is decided here.

Every setpoint, from a stroke or streamed, passes the one limit check both rigs share
(:class:`rollflap_ros.domain.limits.SetpointLimiter`, :attr:`RigFlight.limiter`): a pair with a NaN/inf angle is
rejected (both wings hold their last good angle), an out-of-range one clamped, each counted once per pair. The sim's
check has no speed limit: how fast the wings follow is the servo model's (``LagServo.max_speed``).

Trial semantics: each stroke is one trial from rest. When a stroke starts, the rig is returned to its start pose
(roll 0, wings at their stroke-start position, all at rest), as the real rig is re-centred between trials; the flown
roll is the roll at the end of the stroke. Streamed setpoints (``/wing_commands``) never reset anything.

What becomes of a stroke handed to :meth:`RigFlight.queue` (each gets exactly one :class:`StrokeOutcome`):

- FLOWN: it ran to its end (returned by :meth:`RigFlight.tick`).
- SUPERSEDED: it was still waiting when it was dropped from the queue, never started (NaN roll): a newer stroke
  arrived while ``max_queued`` strokes were waiting (the OLDEST waiting one makes room; returned by
  :meth:`RigFlight.queue`), or :meth:`RigFlight.reset` emptied the queue.
- INTERRUPTED: it had started and was cut short by :meth:`RigFlight.reset` or :meth:`RigFlight.reconfigure`; the
  roll, roll rate, tracking error and setpoint counts are those up to the cut.

A flying stroke is never cut by a newer one. (REFUSED is for profiles a rig will not take at all; they never reach
this module.)
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from rollflap_ros.domain.limits import JointLimits, SetpointLimiter
from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, SUPERSEDED, StrokeOutcome, StrokeTicket
from rollflap_ros.model import checks
from rollflap_ros.sim.rig import RigSimulator
from rollflap_ros.sim.servo import IdealServo

# A stroke's sub-step schedule is sampled this many physics ticks at a time [ticks]: bounded memory whatever the
# stroke's duration and the physics rate (a 10 s stroke at 100 kHz is 1e6 ticks), one vectorised kinematics call per
# chunk instead of one per tick.
SCHEDULE_CHUNK = 1000


def _limiter(limits: JointLimits, counted: SetpointLimiter | None = None) -> SetpointLimiter:
    """The limit check for both wings with ``limits`` (no speed limit), at the start pose; it carries on the counts
    of ``counted``, if given."""
    if limits.max_speed is not None:
        raise ValueError("RigFlight: the sim's wing limits have no speed limit (the servo model has one)")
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
        it; no ``max_speed``). Every setpoint, from a stroke or streamed, passes :attr:`limiter` with these before it
        reaches a servo.
    max_queued : int or None
        Most strokes that may wait behind the flying one (>= 1); None for no bound. A stroke queued beyond it
        supersedes the oldest waiting one.

    Attributes
    ----------
    limiter : SetpointLimiter
        The limit check; its ``nonfinite_count``, ``angle_clamp_count``, ``rate_limit_count`` are the setpoint pairs
        rejected, clamped, rate-limited (never, here) so far.
    """

    rig: RigSimulator
    servo_right: object
    servo_left: object
    limits: JointLimits
    max_queued: int | None = None
    limiter: SetpointLimiter = field(init=False)
    _queue: deque = field(default_factory=deque)
    _active: StrokeTicket | None = None
    _elapsed: float = 0.0
    _streamed: tuple[float, float] | None = None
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
            raise ValueError(f"max_queued must be an int >= 1 or None, got {self.max_queued!r}")
        self.limiter = _limiter(self.limits)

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

        They pass the limit check once, here: a pair with a NaN/inf angle is rejected (both wings hold their last good
        angle), an out-of-range one clamped.
        """
        self._streamed = self._checked((right, left))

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
        outcomes = [] if self._active is None else [self._interrupted(reason=reason)]
        outcomes += [StrokeOutcome.not_flown(ticket=t, status=SUPERSEDED,
                                             reason=f"dropped from the queue by {reason} before it started")
                     for t in self._queue]
        self._queue.clear()
        self._active = None
        self._streamed = None
        self._return_to_start()
        return outcomes

    def reconfigure(self, *, rig: RigSimulator, servo_right: object, servo_left: object, limits: JointLimits,
                    reason: str = "reconfigured") -> StrokeOutcome | None:
        """Fly from now on with another rig model, servos and wing limits; the rig is put at rest in its start pose.

        Waiting strokes stay queued (they are flown with the new rig) and the setpoint counters keep counting;
        streamed setpoints are dropped.

        Returns
        -------
        StrokeOutcome or None
            The INTERRUPTED outcome of the stroke that was flying (cut at this moment, ``reason`` saying why), or
            None if none was.
        """
        outcome = None if self._active is None else self._interrupted(reason=reason)
        limiter = _limiter(limits, counted=self.limiter)
        self.rig, self.servo_right, self.servo_left, self.limits = rig, servo_right, servo_left, limits
        self.limiter = limiter
        self._active = None
        self._streamed = None
        self._return_to_start()
        return outcome

    def tick(self, *, dt: float) -> StrokeOutcome | None:
        """Advance the rig by ``dt`` [s]; return the outcome of a stroke that ended in this tick, if any.

        A stroke's tick is split at the wings' peak-speed times, where their accelerations jump: stepping across such
        a kink costs the rig's RK4 its order (0.013 deg instead of 1e-5 deg at 1 kHz for a 50 deg roll).
        """
        if self._active is None and self._queue:
            self._start(self._queue.popleft())
        if self._active is None:
            target = self._streamed if self._streamed is not None else self.limiter.last
            self._advance(dt=dt, target=target, rates=(None, None), mid_rates=None)
            return None
        tick_end = self._elapsed + dt
        for t, q_r, q_l, qd_r, qd_l, mid_r, mid_l in self._substeps(dt):
            planned = (q_r, q_l)
            target = self._checked(planned)
            exact = target == planned  # unless the limit check changed the setpoint
            rates = (qd_r, qd_l) if exact else (None, None)
            # Ideal servos move exactly as planned, so the rig may use the plan's rates inside the step too.
            mid = (mid_r, mid_l) if exact and self._ideal_servos else None
            self._advance(dt=t - self._elapsed, target=target, rates=rates, mid_rates=mid)
            self._elapsed = t
        if self._elapsed >= self._active.stroke.duration - 1e-12:
            outcome = self._finish()  # measured at t_f, as predicted
            rest = tick_end - self._elapsed
            if rest > 1e-12:  # the rest of the tick at rest in the final pose: the rig's clock stays the caller's
                self._advance(dt=rest, target=self.limiter.last, rates=(None, None), mid_rates=None)
            return outcome
        return None

    def _substeps(self, dt: float) -> list[tuple[float, ...]]:
        """This tick's sub-steps of the stroke: (end time, both angles, both rates, both mid-step rates)."""
        if dt != self._schedule_dt:
            self._plan_schedule(dt)
        end = min(self._elapsed + dt, self._active.stroke.duration)
        rows = []
        while (self._schedule or self._extend_schedule()) and self._schedule[0][0] <= end + 1e-12:
            rows.append(self._schedule.popleft())
        return rows

    def _plan_schedule(self, dt: float) -> None:
        # The rest of the stroke at this tick size: ticks ending at origin + k dt (the last one at t_f: the flown
        # roll is measured at the end of the stroke, as predicted), split at the kinks. Sampled SCHEDULE_CHUNK ticks
        # at a time by _extend_schedule; the rows are the same whatever the chunk size.
        self._schedule, self._schedule_dt = deque(), dt
        self._schedule_origin = self._schedule_last = self._elapsed
        self._schedule_ticks = max(1, math.ceil((self._active.stroke.duration - self._elapsed) / dt - 1e-9))
        self._schedule_next = 1

    def _extend_schedule(self) -> bool:
        """Sample the schedule's next chunk of ticks (one vectorised kinematics call); False if none is left."""
        first = self._schedule_next
        if first > self._schedule_ticks:
            return False
        stroke, dt = self._active.stroke, self._schedule_dt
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

    def _checked(self, target: tuple[float, float]) -> tuple[float, float]:
        limited = self.limiter.limit(right=target[0], left=target[1])
        return (limited.right, limited.left)

    def _counts(self) -> tuple[int, int, int]:
        limiter = self.limiter
        return (limiter.nonfinite_count, limiter.angle_clamp_count, limiter.rate_limit_count)

    def _start(self, ticket: StrokeTicket) -> None:
        self._return_to_start()
        self._active = ticket
        self._elapsed = 0.0
        self._schedule_dt = math.nan
        self._max_error = 0.0
        self._counts_at_start = self._counts()

    def _outcome(self, *, status: str = FLOWN, reason: str = "") -> StrokeOutcome:
        """The active stroke's outcome so far: roll and roll rate now, tracking error and setpoint counts so far."""
        state = self.rig.state
        rejected, clamped, rate_limited = (now - then for now, then in zip(self._counts(), self._counts_at_start))
        return StrokeOutcome(
            ticket=self._active, flown_roll=float(state.roll), final_roll_rate=float(state.roll_rate),
            max_wing_tracking_error=self._max_error,
            setpoints_rejected=rejected, setpoints_clamped=clamped, setpoints_rate_limited=rate_limited,
            status=status, reason=reason,
        )

    def _interrupted(self, *, reason: str) -> StrokeOutcome:
        duration = self._active.stroke.duration
        return self._outcome(status=INTERRUPTED,
                             reason=f"interrupted by {reason} at {self._elapsed:.6g} s of the {duration:g} s stroke")

    def _finish(self) -> StrokeOutcome:
        outcome = self._outcome()
        final = self._active.stroke.wings(t=self._active.stroke.duration)
        self.limiter.reset(right=float(final[0]), left=float(final[1]))  # held from here on, inside the limits
        self._active = None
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
