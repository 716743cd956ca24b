"""Down-stroke kinematics of one wing (docs/model.md, the paper's Fig. 5), in normalised time τ = t/t_f ∈ [0, 1].

Each wing sweeps Δφ >= 0 (rad, down-stroke positive) starting and ending at rest, with its peak speed 2Δφ (rad per
unit τ) at the peak time p ∈ [0, 1], where the acceleration changes sign. The stroke has two branches: the rising
one on [0, p) and the falling one on [p, 1].

- ``triangular``: piecewise-constant acceleration (linear velocity up to the peak, then linear down).
- ``smooth``: two half-cosine velocity lobes meeting at p, so the acceleration is continuous and zero at both ends.

p = 0 or p = 1 is a jump in wing speed. Convention there: at τ = p the value after the jump is returned (τ = 0 with
p = 0 is already moving at 2Δφ), except at τ = 1 where the wing has stopped; the infinite acceleration of the jump
is not represented (the finite one-sided acceleration is).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rollflap_ros.base import checks

PROFILES = ("triangular", "smooth")
# Stroke durations t_f [s] that any part of the package plans or flies: the planner answers a request outside this
# range infeasible, and the rigs (sim, driver, emulator) refuse a profile outside it. A 1e9 s stroke would need
# 5e11 trajectory points; a 1e-9 s one wing speeds of 1e9 rad/s.
STROKE_DURATION_RANGE = (0.005, 10.0)
# Largest sweep Δφ of either wing [rad]: half a turn, what the planner's max_sweep allows at most.
MAX_SWEEP = math.pi


def validate_profile(profile: str) -> str:
    """Return ``profile`` if it names a known family, else raise ValueError listing :data:`PROFILES`."""
    if profile not in PROFILES:
        checks.fail("profile", f"one of {PROFILES}", profile)
    return profile


def _rate_shape(profile: str, x: np.ndarray, rising: np.ndarray) -> np.ndarray:
    """Rate at the branch fraction x ∈ [0, 1] in units of Δφ per τ (0 → 2 on the rising branch, 2 → 0 falling)."""
    if profile == "triangular":
        return 2.0 * np.where(rising, x, 1.0 - x)
    return 1.0 - np.where(rising, 1.0, -1.0) * np.cos(np.pi * x)


def _shape(profile: str, x: np.ndarray, rising: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit-sweep branch shapes at the branch fraction x ∈ [0, 1].

    Returns the swept fraction of the branch's own share (0 → 1), the rate as :func:`_rate_shape`, and the
    acceleration in units of Δφ per τ² times the branch length.
    """
    rate = _rate_shape(profile, x, rising)
    if profile == "triangular":
        frac = np.where(rising, x * x, 1.0 - (1.0 - x) ** 2)
        accel = np.where(rising, 2.0, -2.0)
    else:
        s = np.sin(np.pi * x) / np.pi
        frac = np.where(rising, x - s, x + s)
        accel = np.pi * np.where(rising, np.pi * s, -np.pi * s)
    return frac, rate, accel


def _branch_coordinates(
    peak: np.ndarray, tau: np.ndarray, rising: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Branch start, branch length and the fraction x ∈ [0, 1] of the branch at τ."""
    length = np.where(rising, peak, 1.0 - peak)
    start = np.where(rising, 0.0, peak)
    with np.errstate(divide="ignore", invalid="ignore"):
        # A zero-length branch is only ever evaluated at its single point, which is its end when rising and its
        # start when falling (the value after a jump at p = 0, the end at p = 1).
        x = np.where(length > 0.0, (tau - start) / length, np.where(rising, 1.0, 0.0))
    return start, length, np.clip(x, 0.0, 1.0)


def wing_rate_on_branch(
    *, profile: str, sweep: ArrayLike, peak: ArrayLike, tau: ArrayLike, rising: ArrayLike
) -> np.ndarray:
    """Joint rate dφ/dτ (rad per τ) alone, as :func:`wing_motion_on_branch` computes it; for the integrators."""
    validate_profile(profile)
    rising = np.asarray(rising, dtype=bool)
    _, _, x = _branch_coordinates(np.asarray(peak, dtype=float), np.asarray(tau, dtype=float), rising)
    return np.asarray(sweep, dtype=float) * _rate_shape(profile, x, rising)


def wing_motion_on_branch(
    *, profile: str, sweep: ArrayLike, peak: ArrayLike, tau: ArrayLike, rising: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wing motion evaluated on a chosen branch, continuous up to and including the branch's ends.

    Integrators call this over a time interval that lies within one branch, so that the end points of the
    interval get that branch's one-sided limits (this matters at the jumps of p = 0 and p = 1).

    Parameters
    ----------
    profile : str
        One of :data:`PROFILES`.
    sweep : array_like
        Δφ in rad, >= 0.
    peak : array_like
        Peak time p as a fraction of the stroke, in [0, 1].
    tau : array_like
        Normalised time τ, expected within the branch ([0, p] rising, [p, 1] falling).
    rising : array_like of bool
        True for the rising branch [0, p], False for the falling branch [p, 1].

    Returns
    -------
    angle, rate, accel : numpy.ndarray
        Joint angle (rad), rate dφ/dτ (rad per τ) and acceleration d²φ/dτ² (rad per τ²), down-stroke positive.
    """
    validate_profile(profile)
    sweep = np.asarray(sweep, dtype=float)
    rising = np.asarray(rising, dtype=bool)
    start, length, x = _branch_coordinates(np.asarray(peak, dtype=float), np.asarray(tau, dtype=float), rising)
    frac, rate, accel = _shape(profile, x, rising)
    with np.errstate(divide="ignore", invalid="ignore"):
        accel = np.where(length > 0.0, accel / length, accel)
    angle = sweep * (start + length * frac)
    return angle, sweep * rate, sweep * accel


def wing_motion(
    *, profile: str, sweep: ArrayLike, peak: ArrayLike, tau: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint angle, rate and acceleration of one wing's down-stroke; broadcasts over all arguments.

    Parameters
    ----------
    profile : str
        One of :data:`PROFILES`.
    sweep : array_like
        Sweep Δφ in rad, >= 0.
    peak : array_like
        Peak time p in [0, 1] (fraction of the stroke).
    tau : array_like
        Normalised time τ = t/t_f in [0, 1].

    Returns
    -------
    angle, rate, accel : numpy.ndarray
        φ(τ) − φ(0) in rad (0 → Δφ), dφ/dτ in rad per τ (peak 2Δφ at p), d²φ/dτ² in rad per τ²; down-stroke
        positive. See the module docstring for the values at the jumps of p = 0 and p = 1.
    """
    validate_profile(profile)
    sweep = np.asarray(sweep, dtype=float)
    peak = np.asarray(peak, dtype=float)
    tau = np.asarray(tau, dtype=float)
    checks.all_non_negative("sweep", sweep, unit="rad")
    checks.fractions("peak", peak)
    if np.any((tau < 0.0) | (tau > 1.0)):
        checks.fail("tau", "in [0, 1]")
    rising = tau < peak
    angle, rate, accel = wing_motion_on_branch(profile=profile, sweep=sweep, peak=peak, tau=tau, rising=rising)
    # The falling branch of p = 1 is the single point τ = 1, where the wing has stopped.
    rate = np.where((peak == 1.0) & (tau == 1.0), 0.0, rate)
    return angle, rate, accel


# Peak-speed time of a wing's return stroke, as a fraction of its own return duration: a symmetric stroke.
RETURN_PEAK = 0.5


def return_motion(*, profile: str, sweep: ArrayLike, duration: ArrayLike, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Joint angle and rate of one wing's return stroke, from its sweep back to the stroke-start pose.

    The down-stroke's shape flown backwards with its peak speed at :data:`RETURN_PEAK` of ``duration``; broadcasts
    over all arguments.

    Parameters
    ----------
    profile : str
        One of :data:`PROFILES`.
    sweep : array_like
        Sweep Δφ in rad, >= 0: where the wing starts back from.
    duration : array_like
        The wing's return duration in s, > 0.
    t : array_like
        Times in s from the return's start; held at the ends outside [0, duration].

    Returns
    -------
    angle, rate : numpy.ndarray
        Joint angle from the stroke-start pose in rad (Δφ at t = 0, 0 from ``duration`` on) and its rate in rad/s
        (negative on the way back).
    """
    sweep = np.asarray(sweep, dtype=float)
    duration = np.asarray(duration, dtype=float)
    tau = np.clip(np.asarray(t, dtype=float) / duration, 0.0, 1.0)
    angle, rate, _ = wing_motion(profile=profile, sweep=sweep, peak=RETURN_PEAK, tau=tau)
    return sweep - angle, -rate / duration


def return_kinks(*, duration_right: float, duration_left: float) -> tuple[float, ...]:
    """Times [s] inside a return stroke where a wing's acceleration jumps: each wing's peak speed and the shorter
    wing's stop; sorted. A fixed-step integrator steps onto them to keep its order."""
    durations = (float(duration_right), float(duration_left))
    times = {RETURN_PEAK * d for d in durations} | {min(durations)}
    return tuple(sorted(t for t in times if 0.0 < t < max(durations)))
