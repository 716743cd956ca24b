"""One planned down-stroke of both wings in physical time: what the sim, the driver and the emulator fly.

Build a :class:`Stroke` from a plan (it refuses any field out of its range, naming the field) and ask it for both
wings' angles and rates at any times with :meth:`Stroke.wings`. Its ranges, ``STROKE_DURATION_RANGE`` and
``MAX_SWEEP``, are the planner's too and live with the kinematics (:mod:`rollflap_ros.model.kinematics`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rollflap_ros.base import checks
from rollflap_ros.model.kinematics import (MAX_SWEEP, STROKE_DURATION_RANGE, return_kinks, return_motion,
                                          validate_profile, wing_motion)


def _check_family_and_sweeps(stroke: "Stroke | ReturnStroke") -> None:
    """Raise ValueError unless the stroke's profile is a known family and both sweeps are in [0, MAX_SWEEP] rad."""
    validate_profile(stroke.profile)
    for name in ("sweep_right", "sweep_left"):
        checks.within(name, getattr(stroke, name), 0.0, MAX_SWEEP, unit="rad")


@dataclass(frozen=True)
class Stroke:
    """An asymmetric down-stroke of both wings, started at t = 0 from the wings' start position.

    Attributes
    ----------
    profile : str
        Kinematics family ("triangular" or "smooth").
    sweep_right, sweep_left : float
        Sweeps Δφ in rad, in [0, MAX_SWEEP] (down-stroke positive).
    peak_right, peak_left : float
        Peak-speed times as fractions of the stroke, in [0, 1].
    duration : float
        Stroke duration t_f in s, within STROKE_DURATION_RANGE.

    Raises
    ------
    ValueError
        A field is out of its range (the message names the field, its range and the value).
    """

    profile: str
    sweep_right: float
    sweep_left: float
    peak_right: float
    peak_left: float
    duration: float

    def __post_init__(self) -> None:
        _check_family_and_sweeps(self)
        for name in ("peak_right", "peak_left"):
            checks.fraction(name, getattr(self, name))
        checks.within("stroke duration", self.duration, *STROKE_DURATION_RANGE, unit="s")
        object.__setattr__(self, "_sweeps", np.array([self.sweep_right, self.sweep_left]))
        object.__setattr__(self, "_peaks", np.array([self.peak_right, self.peak_left]))

    @property
    def kinks(self) -> tuple[float, ...]:
        """Times [s] inside the stroke where a wing's acceleration jumps (its peak-speed times), sorted.

        A fixed-step integrator that steps across one of these loses its order;
        :class:`rollflap_ros.sim.flight.RigFlight` steps onto them.
        """
        times = {p * self.duration for p in (self.peak_right, self.peak_left) if 0.0 < p < 1.0}
        return tuple(sorted(times))

    def wings(self, *, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Both wings' joint angles [rad] and rates [rad/s] at times ``t`` [s] from the stroke start.

        Times outside [0, duration] are held at the nearest end (the wings rest there).

        Returns
        -------
        q_right, q_left, rate_right, rate_left : numpy.ndarray
            Down-stroke positive joint angles from the start position and their rates.
        """
        tau = np.clip(np.asarray(t, dtype=float) / self.duration, 0.0, 1.0)
        # Both wings in one broadcast call: the per-call overhead dominates for the few times a tick asks for.
        angle, rate, _ = wing_motion(profile=self.profile, sweep=self._sweeps.reshape((2,) + (1,) * tau.ndim),
                                     peak=self._peaks.reshape((2,) + (1,) * tau.ndim), tau=tau)
        return angle[0], angle[1], rate[0] / self.duration, rate[1] / self.duration


@dataclass(frozen=True)
class ReturnStroke:
    """Both wings back from a down-stroke's end pose to the stroke-start pose, each over its own duration.

    Wing i moves from its sweep Δφ_i back to 0 over ``duration_i`` seconds with the kinematics family's shape and its
    peak speed at ``kinematics.RETURN_PEAK`` (half) of that duration; both start at t = 0 and the shorter one then rests at 0. Which
    durations leave the body at rest is the model's business (:mod:`rollflap_ros.model.return_stroke`).

    Attributes
    ----------
    profile : str
        Kinematics family ("triangular" or "smooth"), as the down-stroke's.
    sweep_right, sweep_left : float
        Sweeps Δφ in rad of the down-stroke this returns from, in [0, MAX_SWEEP].
    duration_right, duration_left : float
        Each wing's return duration in s, within STROKE_DURATION_RANGE.

    Raises
    ------
    ValueError
        A field is out of its range (the message names the field, its range and the value).
    """

    profile: str
    sweep_right: float
    sweep_left: float
    duration_right: float
    duration_left: float

    def __post_init__(self) -> None:
        _check_family_and_sweeps(self)
        for name in ("duration_right", "duration_left"):
            checks.within(f"return {name}", getattr(self, name), *STROKE_DURATION_RANGE, unit="s")
        object.__setattr__(self, "_sweeps", np.array([self.sweep_right, self.sweep_left]))
        object.__setattr__(self, "_durations", np.array([self.duration_right, self.duration_left]))

    @property
    def duration(self) -> float:
        """Time [s] until both wings are back: the longer of the two return durations."""
        return max(self.duration_right, self.duration_left)

    @property
    def kinks(self) -> tuple[float, ...]:
        """Times [s] inside the return where a wing's acceleration jumps (peak speed, the shorter wing's stop)."""
        return return_kinks(duration_right=self.duration_right, duration_left=self.duration_left)

    def wings(self, *, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Both wings' joint angles [rad] and rates [rad/s] at times ``t`` [s] from the return's start.

        Angles are from the stroke-start pose (the down-stroke's convention): Δφ_i at t = 0, 0 once wing i is back;
        rates are negative on the way back. Times outside a wing's [0, duration_i] are held at the nearest end.
        """
        t = np.asarray(t, dtype=float)
        shape = (2,) + (1,) * t.ndim
        angle, rate = return_motion(profile=self.profile, sweep=self._sweeps.reshape(shape),
                                    duration=self._durations.reshape(shape), t=t)
        return angle[0], angle[1], rate[0], rate[1]


# Samples per stroke part for :func:`motion_bounds` (besides both ends and every kink).
BOUND_SAMPLES = 400


@dataclass(frozen=True)
class MotionBounds:
    """Where a stroke and its return take each wing: (right, left) lowest and highest angle [rad] and top speed
    [rad/s], sampled (:func:`motion_bounds`)."""

    low: tuple[float, float]
    high: tuple[float, float]
    speed: tuple[float, float]


def motion_bounds(*, stroke: Stroke, return_stroke: ReturnStroke | None = None) -> MotionBounds:
    """Both wings' angle range and top speed over ``stroke`` and its return (and the start pose 0).

    Sampled at :data:`BOUND_SAMPLES` evenly spaced times per part plus its ends and kinks (where a family's speed
    peaks), so the top speed of both families is found exactly at the peak-speed kink.
    """
    low, high, speed = np.zeros(2), np.zeros(2), np.zeros(2)
    for part in (stroke, return_stroke):
        if part is None:
            continue
        times = np.union1d(np.linspace(0.0, part.duration, BOUND_SAMPLES), np.asarray(part.kinks, dtype=float))
        q_r, q_l, rate_r, rate_l = part.wings(t=times)
        angles, rates = np.vstack([q_r, q_l]), np.abs(np.vstack([rate_r, rate_l]))
        low, high = np.minimum(low, angles.min(axis=1)), np.maximum(high, angles.max(axis=1))
        speed = np.maximum(speed, rates.max(axis=1))
    return MotionBounds(low=(float(low[0]), float(low[1])), high=(float(high[0]), float(high[1])),
                        speed=(float(speed[0]), float(speed[1])))
