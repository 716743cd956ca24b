"""Flying strokes and streamed wing setpoints on the simulated rig: scheduling, servos, limits, per-stroke results.

The sim node calls :meth:`RigFlight.tick` at its physics rate; the rig emulator can do the same. Everything that a
stroke does to the rig is decided here, so that both fly the same thing through the same model.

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

from .rig import RigSimulator
from .servo import IdealServo
from .stroke import Stroke

# A stroke's sub-step schedule is sampled this many physics ticks at a time [ticks]: bounded memory whatever the
# stroke's duration and the physics rate (a 10 s stroke at 100 kHz is 1e6 ticks), one vectorised kinematics call per
# chunk instead of one per tick.
SCHEDULE_CHUNK = 1000


@dataclass(frozen=True)
class StrokeTicket:
    """A stroke to fly and what the planner said about it."""

    stroke: Stroke
    command_id: int = 0
    requested_roll: float = math.nan
    predicted_roll: float = math.nan


# What became of a stroke (StrokeResult.status): ran to its end, cut short, never started, replaced in the queue.
FLOWN, INTERRUPTED, REFUSED, SUPERSEDED = "flown", "interrupted", "refused", "superseded"


@dataclass(frozen=True)
class StrokeOutcome:
    """What one stroke achieved; angles in rad from the stroke start, rates in rad/s.

    ``status`` is one of FLOWN, INTERRUPTED, REFUSED, SUPERSEDED, with ``reason`` saying why when not FLOWN.
    """

    ticket: StrokeTicket
    flown_roll: float
    final_roll_rate: float
    max_wing_tracking_error: float
    setpoints_rejected: int
    setpoints_clamped: int
    setpoints_rate_limited: int = 0
    status: str = FLOWN
    reason: str = ""

    @classmethod
    def not_flown(cls, *, ticket: StrokeTicket, status: str, reason: str) -> "StrokeOutcome":
        """The outcome of a stroke that never started (REFUSED, SUPERSEDED): NaN roll, no setpoints."""
        return cls(ticket=ticket, flown_roll=math.nan, final_roll_rate=math.nan, max_wing_tracking_error=math.nan,
                   setpoints_rejected=0, setpoints_clamped=0, status=status, reason=reason)

    @property
    def roll_error(self) -> float:
        """Flown minus predicted roll [rad]."""
        return self.flown_roll - self.ticket.predicted_roll


@dataclass
class SetpointCounters:
    """Bad setpoints seen: NaN/inf ones rejected (the last good one held), out-of-range ones clamped."""

    rejected: int = 0
    clamped: int = 0


@dataclass(frozen=True)
class WingLimits:
    """Joint angle range of each wing [rad], down-stroke positive from the stroke-start position."""

    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"wing limits must be finite with low < high, got [{self.low}, {self.high}]")


@dataclass
class RigFlight:
    """The simulated rig with its two wing servos, flying queued strokes or streamed setpoints.

    Parameters
    ----------
    rig : RigSimulator
        Body roll dynamics in seconds.
    servo_right, servo_left
        Servo models with ``update(*, setpoint, dt, setpoint_rate) -> (angle, rate)`` and ``reset(angle=0.0)``.
    limits : WingLimits
        Every setpoint, from a stroke or streamed, is checked against these before it reaches a servo.
    max_queued : int or None
        Most strokes that may wait behind the flying one (>= 1); None for no bound. A stroke queued beyond it
        supersedes the oldest waiting one.
    """

    rig: RigSimulator
    servo_right: object
    servo_left: object
    limits: WingLimits
    max_queued: int | None = None
    counters: SetpointCounters = field(default_factory=SetpointCounters)
    _queue: deque = field(default_factory=deque)
    _active: StrokeTicket | None = None
    _elapsed: float = 0.0
    _streamed: tuple[float, float] | None = None
    _held: tuple[float, float] = (0.0, 0.0)
    _wings: tuple[float, float] = (0.0, 0.0)
    _max_error: float = 0.0
    _counts_at_start: tuple[int, int] = (0, 0)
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

        They pass the limit check once, here: a NaN pair is rejected, an out-of-range one clamped.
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

    def reconfigure(self, *, rig: RigSimulator, servo_right: object, servo_left: object, limits: WingLimits,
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
        self.rig, self.servo_right, self.servo_left, self.limits = rig, servo_right, servo_left, limits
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
            target = self._streamed if self._streamed is not None else self._held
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
                self._advance(dt=rest, target=self._held, rates=(None, None), mid_rates=None)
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
        # The one limit check: a NaN setpoint is rejected (the last good one is held), an out-of-range one clamped.
        if not all(math.isfinite(v) for v in target):
            self.counters.rejected += 1
            return self._held
        clamped = tuple(min(max(v, self.limits.low), self.limits.high) for v in target)
        if clamped != tuple(target):
            self.counters.clamped += 1
        self._held = clamped
        return clamped

    def _start(self, ticket: StrokeTicket) -> None:
        self._return_to_start()
        self._active = ticket
        self._elapsed = 0.0
        self._schedule_dt = math.nan
        self._max_error = 0.0
        self._counts_at_start = (self.counters.rejected, self.counters.clamped)

    def _outcome(self, *, status: str = FLOWN, reason: str = "") -> StrokeOutcome:
        """The active stroke's outcome so far: roll and roll rate now, tracking error and setpoint counts so far."""
        state = self.rig.state
        return StrokeOutcome(
            ticket=self._active, flown_roll=float(state.roll), final_roll_rate=float(state.roll_rate),
            max_wing_tracking_error=self._max_error,
            setpoints_rejected=self.counters.rejected - self._counts_at_start[0],
            setpoints_clamped=self.counters.clamped - self._counts_at_start[1],
            status=status, reason=reason,
        )

    def _interrupted(self, *, reason: str) -> StrokeOutcome:
        duration = self._active.stroke.duration
        return self._outcome(status=INTERRUPTED,
                             reason=f"interrupted by {reason} at {self._elapsed:.6g} s of the {duration:g} s stroke")

    def _finish(self) -> StrokeOutcome:
        outcome = self._outcome()
        final = self._active.stroke.wings(t=self._active.stroke.duration)
        self._held = (float(final[0]), float(final[1]))
        self._active = None
        return outcome

    def _return_to_start(self) -> None:
        self.rig.reset()
        self.servo_right.reset(angle=0.0)
        self.servo_left.reset(angle=0.0)
        self._held = (0.0, 0.0)
        self._wings = (0.0, 0.0)


@dataclass
class RollSensor:
    """The rig's roll measurement: truth plus a constant bias and white Gaussian noise [rad]."""

    noise_stddev: float = 0.0
    bias: float = 0.0
    seed: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_stddev) and self.noise_stddev >= 0.0):
            raise ValueError(f"noise_stddev must be finite and >= 0 rad, got {self.noise_stddev!r}")
        if not math.isfinite(self.bias):
            raise ValueError(f"bias must be finite, got {self.bias!r}")
        self._rng = np.random.default_rng(self.seed)

    def measure(self, *, roll: float) -> float:
        """A measurement of ``roll`` [rad]."""
        noise = self._rng.normal(0.0, self.noise_stddev) if self.noise_stddev > 0.0 else 0.0
        return roll + self.bias + noise
