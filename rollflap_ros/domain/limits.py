"""The one limit check every wing setpoint passes on either rig, and the rig's joint range.

Both rigs build a :class:`SetpointLimiter` from two :class:`JointLimits` (right, left) and pass every setpoint pair
through :meth:`SetpointLimiter.limit`: the simulated rig (:class:`rollflap_ros.sim.flight.RigFlight`, from the sim's
``wing_min``/``wing_max``) and the hardware layer (:class:`rollflap_ros.hardware.backend.ServoBackend`, from the
calibration, :meth:`rollflap_ros.hardware.calibration.Calibration.limiter`). Device-unit rounding is not here: it is a
fact of the device (:meth:`rollflap_ros.hardware.calibration.JointCalibration.to_device`).

What the check does to a requested pair, and how it counts, is the same on both rigs. The unit is the setpoint
PAIR, as in StrokeResult:

- rejected (:attr:`SetpointLimiter.nonfinite_count`): an angle of the pair is NaN or infinite; BOTH joints hold
  their last good angle (nothing of the pair is used, nothing else is counted for it);
- clamped (:attr:`SetpointLimiter.angle_clamp_count`): an angle of the pair was outside its joint's limits and was
  clamped;
- rate-limited (:attr:`SetpointLimiter.rate_limit_count`): a joint's step exceeded ``max_speed * min(dt,
  max_step_time)`` (by more than rounding, :data:`STEP_TOLERANCE`) and was shortened (only for joints with a speed
  limit).

A pair both clamped and rate-limited counts once in each.

A pair that is held and sent again and again (a streamed setpoint, re-sent at every stream tick until the next one
arrives) counts once, when it arrives, as on the sim, which checks a streamed pair only then:
:meth:`SetpointLimiter.check` counts its angle verdict on arrival, and its re-sends pass :meth:`SetpointLimiter.limit`
inside :meth:`SetpointLimiter.counting`, which limits as always but counts only what the caller has not counted yet.

:data:`WING_RANGE` is the rig's wing joint range, the one source of it: the sim's ``wing_min``/``wing_max``
defaults, the URDF's joint limits (``launch_scripts/rollflap_rig.urdf``), ``launch_scripts/rollflap.yaml`` and the
rig's calibration (``launch_scripts/calibration/rig.yaml``) carry it; ``tests/domain/test_limits.py`` checks that
they do (docs/architecture.md, "Joint limits"). :data:`WING_MAX_SPEED` is the rig's wing speed limit, the one source
of it in the same way: the sim's ``wing_max_speed`` and ``servo_max_speed`` defaults, the URDF's joint ``velocity``,
``launch_scripts/rollflap.yaml`` and the rig's calibration ``max_speed`` carry it; ``tests/sim/test_speed_limit.py``
checks that they do.

A step longer than the speed limit allows only by rounding (:data:`STEP_TOLERANCE`) is within the limit and is taken
as asked: a planned stroke whose peak speed is the limit itself (the planner's sweep cap ``max_wing_speed * t_f /
2``) samples steps of ``max_speed * dt`` up to rounding, and a step across a kink of its speed may last a few
femtoseconds; the limiter must not bend (nor count) such a stroke for the rounding. Bent, the sim would drop the
stroke's planned rates for that step and fly another roll (up to 0.4 deg for a smooth stroke at the limit).
"""
from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

from rollflap_ros.base import checks

# The rig's wing joint range [rad], down-stroke positive from the stroke-start pose: 10 deg of room above the start
# pose, and 2.9 rad (166 deg: the largest sweep, 160 deg, plus 6) below it.
WING_RANGE: tuple[float, float] = (math.radians(-10.0), 2.9)

# The rig's wing speed limit [rad/s], each wing: above the peak joint speed 2 * sweep / t_f of the largest planned
# stroke at the default stroke duration (2 * 160 deg / 0.1 s = 55.9 rad/s).
WING_MAX_SPEED: float = 60.0

# A step at most this much longer than max_speed * dt counts as within the speed limit: floating-point rounding
# only (relative to the step allowed, and absolute [rad] for the sub-steps of a few femtoseconds that a stroke's kink
# next to a tick's end makes), never a speed a device could tell.
STEP_TOLERANCE: tuple[float, float] = (1e-13, 5e-16)

# Longest time one step may count for the speed limit [s]: 10 periods at 500 Hz.
MAX_STEP_TIME = 0.02


@dataclass(frozen=True)
class JointLimits:
    """One joint's angle range [rad] and speed limit [rad/s], or None for no speed limit in the check."""

    low: float
    high: float
    max_speed: float | None = None

    def __post_init__(self) -> None:
        if not (_real(self.low) and _real(self.high) and self.low < self.high):
            raise ValueError(f"joint limits must be finite with low < high, got [{self.low}, {self.high}]")
        if self.max_speed is not None and not (_real(self.max_speed) and self.max_speed > 0.0):
            checks.fail("joint max_speed", "finite and > 0 rad/s or None", self.max_speed)

    def clamp(self, value: float) -> float:
        """``value`` [rad] clamped into [low, high]."""
        return min(max(value, self.low), self.high)


@dataclass(frozen=True)
class LimitedSetpoint:
    """A setpoint pair that passed :class:`SetpointLimiter`: inside the limits, within the speed limit.

    Attributes
    ----------
    right, left
        Joint angles in rad (down-stroke positive), inside the limits and within the speed limit of the previous
        limited setpoint.
    nonfinite
        A requested angle was NaN or infinite: the pair was rejected, both joints held their last good angle.
    angle_clamped
        A requested angle was outside its limits and was clamped.
    rate_limited
        A joint's step exceeded ``max_speed * min(dt, max_step_time)`` (by more than rounding, :data:`STEP_TOLERANCE`)
        and was shortened.
    """

    right: float
    left: float
    nonfinite: bool = False
    angle_clamped: bool = False
    rate_limited: bool = False


def _real(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class SetpointLimiter:
    """The one limit check: angle limits, speed limit (with a stall cap), non-finite rejection, per-pair counters.

    It starts at ``safe_pose`` (call :meth:`reset` with measured positions when the servos report them), so the
    first step is rate limited too. Nothing here jumps: the only way to a new pose is :meth:`limit`, one
    speed-limited step at a time (:meth:`reset` says where the servos already are).

    Parameters
    ----------
    joints
        (right, left) :class:`JointLimits`.
    safe_pose
        (right, left) start pose [rad], inside the limits; :meth:`reset` falls back to it for a non-finite angle.
    max_step_time
        Longest time [s] that one step may count for the speed limit (default 20 ms: 10 periods at 500 Hz).

    Attributes
    ----------
    nonfinite_count, angle_clamp_count, rate_limit_count
        Setpoint pairs rejected, clamped, rate-limited since construction (see the module docstring).
    """

    def __init__(self, *, joints: tuple[JointLimits, JointLimits], safe_pose: tuple[float, float] = (0.0, 0.0),
                 max_step_time: float = MAX_STEP_TIME) -> None:
        checks.positive("SetpointLimiter: max_step_time", max_step_time, unit="s")
        if len(joints) != 2 or len(safe_pose) != 2:
            raise ValueError("SetpointLimiter: needs (right, left) joints and safe pose")
        for joint, angle in zip(joints, safe_pose):
            if not (_real(angle) and joint.low <= angle <= joint.high):
                raise ValueError(f"SetpointLimiter: safe pose {angle!r} rad is outside [{joint.low}, {joint.high}]")
        self._max_step_time = float(max_step_time)
        self._joints = tuple(joints)
        self._safe_pose = (float(safe_pose[0]), float(safe_pose[1]))
        self._last = list(self._safe_pose)
        self.nonfinite_count = 0
        self.angle_clamp_count = 0
        self.rate_limit_count = 0
        self._counting = (True, True, True)  # which of the three counters limit() counts in (see counting())

    @property
    def joints(self) -> tuple[JointLimits, JointLimits]:
        """(right, left) limits."""
        return self._joints

    def outside(self, *, low: tuple[float, float], high: tuple[float, float], speed: tuple[float, float]) -> str:
        """Why a motion whose (right, left) angles stay in [low, high] [rad] at speeds up to ``speed`` [rad/s] would
        leave these limits, in words; "" if it stays inside (then no setpoint of it would be clamped or slowed)."""
        problems = []
        for name, joint, lo, hi, top in zip(("right", "left"), self._joints, low, high, speed):
            if lo < joint.low or hi > joint.high:
                problems.append(f"{name} wing {lo:.4f}..{hi:.4f} rad leaves [{joint.low:.4f}, {joint.high:.4f}] rad")
            if joint.max_speed is not None and top > joint.max_speed * (1.0 + STEP_TOLERANCE[0]):
                problems.append(f"{name} wing at {top:.2f} rad/s beyond its {joint.max_speed:g} rad/s limit")
        return "; ".join(problems)

    @property
    def last(self) -> tuple[float, float]:
        """The last limited (right, left) setpoint in rad."""
        return (self._last[0], self._last[1])

    @property
    def max_step_time(self) -> float:
        """Longest time one step may count for the speed limit, s."""
        return self._max_step_time

    def reset(self, *, right: float, left: float) -> LimitedSetpoint:
        """Restart from a known pose (rad), e.g. the servos' measured positions. Counts nothing.

        The pose is clamped to the angle limits (not rate limited: it is where the servos are).
        Non-finite values fall back to the safe pose.
        """
        flags = {"nonfinite": False, "angle_clamped": False}
        for index, (joint, value) in enumerate(zip(self._joints, (right, left))):
            if not _real(value):
                value = self._safe_pose[index]
                flags["nonfinite"] = True
            clamped = joint.clamp(float(value))
            flags["angle_clamped"] |= clamped != value
            self._last[index] = clamped
        return LimitedSetpoint(self._last[0], self._last[1], **flags)

    def check(self, *, right: float, left: float) -> LimitedSetpoint:
        """Count a requested pair's angle verdict once, as :meth:`limit` would, without taking a step.

        For a pair that is held and re-sent (a streamed setpoint): it counts here, when it arrives, and its re-sends
        go through :meth:`limit` inside :meth:`counting` without counting again. :attr:`last` does not change.

        Parameters
        ----------
        right, left
            Requested joint angles in rad, down-stroke positive. Any float, including NaN/inf.

        Returns
        -------
        LimitedSetpoint
            ``nonfinite`` (then the angles are :attr:`last`, what the joints hold) or the angles clamped into the
            limits, ``angle_clamped`` if that changed one; never ``rate_limited`` (no step is taken).
        """
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (right, left)):
            self.nonfinite_count += 1
            return LimitedSetpoint(self._last[0], self._last[1], nonfinite=True)
        clamped = tuple(joint.clamp(float(value)) for joint, value in zip(self._joints, (right, left)))
        angle_clamped = clamped != (right, left)
        self.angle_clamp_count += angle_clamped
        return LimitedSetpoint(clamped[0], clamped[1], angle_clamped=angle_clamped)

    @contextlib.contextmanager
    def counting(self, *, nonfinite: bool = True, angle_clamped: bool = True,
                 rate_limited: bool = True) -> Iterator[SetpointLimiter]:
        """Within the ``with`` block, :meth:`limit` limits every pair as always but counts only in the counters
        asked for (True): for re-sends of a pair that was counted already (:meth:`check`). Yields the limiter."""
        before = self._counting
        self._counting = (bool(nonfinite), bool(angle_clamped), bool(rate_limited))
        try:
            yield self
        finally:
            self._counting = before

    def limit(self, *, right: float, left: float, dt: float | None = None) -> LimitedSetpoint:
        """Limit a requested setpoint pair.

        Parameters
        ----------
        right, left
            Requested joint angles in rad, down-stroke positive. Any float, including NaN/inf.
        dt
            Time since the previous limited setpoint in s (> 0, finite); sets the largest step,
            ``max_speed * min(dt, max_step_time)``. May be None only when no joint has a speed limit.

        Returns
        -------
        LimitedSetpoint
            The safe setpoint and what the limiter did to it.

        Raises
        ------
        ValueError
            If ``dt`` is not a finite positive number (or None while a joint has a speed limit).
        """
        if dt is None:
            if any(joint.max_speed is not None for joint in self._joints):
                raise ValueError("SetpointLimiter.limit: dt must be a finite number > 0 s, got None "
                                 "(a joint has a speed limit)")
        elif not (_real(dt) and dt > 0):
            checks.fail("SetpointLimiter.limit: dt", "a finite number > 0 s", dt)
        values = (right, left)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            # One bad angle and the pair means nothing: both joints hold their last good angle.
            self.nonfinite_count += self._counting[0]
            return LimitedSetpoint(self._last[0], self._last[1], nonfinite=True)
        clamped_any = rated_any = False
        for index, (joint, value) in enumerate(zip(self._joints, values)):
            previous = self._last[index]
            clamped = joint.clamp(float(value))
            clamped_any |= clamped != value
            if joint.max_speed is None:
                self._last[index] = clamped
                continue
            # A stalled stream (GC pause, reconnect) must not turn into one big jump that the servo would then make
            # at its own top speed: the step is bounded as if at most max_step_time had passed.
            max_step = joint.max_speed * min(dt, self._max_step_time)
            step = clamped - previous
            if abs(step) <= max_step * (1.0 + STEP_TOLERANCE[0]) + STEP_TOLERANCE[1]:  # within, up to rounding
                self._last[index] = clamped
                continue
            rated_any = True
            # previous and clamped are both inside the limits, so the stepped value is too.
            self._last[index] = joint.clamp(previous + math.copysign(max_step, step))
        self.angle_clamp_count += clamped_any and self._counting[1]
        self.rate_limit_count += rated_any and self._counting[2]
        return LimitedSetpoint(self._last[0], self._last[1], angle_clamped=clamped_any, rate_limited=rated_any)
