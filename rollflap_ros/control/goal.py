"""A FlyRoll goal, checked, with the controller's defaults filled in (what ``controller_node`` flies)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rollflap_ros.base import checks
from rollflap_ros.control.cycle import coast
from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE
from rollflap_ros.model.params import ModelParams

# What a goal (and the node's defaults for a goal that gives 0) may ask for: tolerance [rad], most strokes.
TOLERANCE_RANGE = (1e-6, math.pi)
MAX_STROKES_RANGE = (1, 10_000)


@dataclass(frozen=True)
class GoalSettings:
    """A FlyRoll goal with its defaults filled in: target roll [rad] (relative not yet added), tolerance [rad], most
    strokes, down-stroke duration [s]."""

    target_roll: float
    relative: bool
    tolerance: float
    max_strokes: int
    stroke_duration: float


def goal_settings(goal, *, tolerance: float, max_strokes: int, stroke_duration: float) -> GoalSettings:
    """A FlyRoll goal checked, with 0 fields replaced by the defaults given (rad, count, s).

    Raises
    ------
    ValueError
        The goal is malformed; the message says which field and why.
    """
    target = float(goal.target_roll)
    if not math.isfinite(target):
        checks.fail("target_roll", "a finite number of rad", target)
    given = float(goal.tolerance)
    low, high = TOLERANCE_RANGE
    if given != 0.0 and not (low <= given <= high):
        checks.fail("tolerance", f"0 (the node's {tolerance:g} rad) or within [{low:g}, {high:g}] rad", given)
    strokes = int(goal.max_strokes)
    low, high = MAX_STROKES_RANGE
    if strokes != 0 and not (low <= strokes <= high):
        checks.fail("max_strokes", f"0 (the node's {max_strokes}) or within [{low}, {high}]", strokes)
    duration = float(goal.stroke_duration)
    low, high = STROKE_DURATION_RANGE
    if duration != 0.0 and not (low <= duration <= high):
        checks.fail("stroke_duration", f"0 (the node's {stroke_duration:g} s) or within [{low:g}, {high:g}] s",
                    duration)
    return GoalSettings(target_roll=target, relative=bool(goal.relative), tolerance=given or tolerance,
                        max_strokes=strokes or max_strokes, stroke_duration=duration or stroke_duration)


def reached(*, goal: GoalSettings, error: float, roll_rate: float, rate_tolerance: float, hold_time: float,
            params: ModelParams, uncertainty: float = 0.0) -> bool:
    """Whether a goal is reached: abs(``error``) [rad] within its tolerance, abs(``roll_rate``) [rad/s] within
    ``rate_tolerance``, and the body, coasting on at that rate (at U = 0 it never quite stops), still within the
    tolerance ``hold_time`` [s] later in the model ``params`` (C*, I*, U referring to the goal's stroke_duration).

    ``uncertainty`` [rad] is how far the error itself may be off (a margin of a few standard errors of the measured
    roll): both the error now and the error after ``hold_time`` must be within the tolerance by that much more, so a
    noisy reading at the edge of the tolerance is not taken for a reached goal.
    """
    margin = goal.tolerance - uncertainty
    if not (abs(error) <= margin and abs(roll_rate) <= rate_tolerance):
        return False
    drift, _ = coast(params=params, stroke_duration=goal.stroke_duration, roll_rate=roll_rate, duration=hold_time)
    return abs(error - drift) <= margin


@dataclass(frozen=True)
class Hold:
    """What the measured readings over a goal's hold say (:func:`hold_check`).

    Attributes
    ----------
    left : bool
        A reading left the tolerance (by its uncertainty): the goal is not reached.
    done : bool
        The readings span ``hold_time`` and none left the tolerance: the goal held.
    worst : float
        Largest abs(error) [rad] among the readings (NaN without any).
    span : float
        Rig time [s] the readings cover, from the first to the last.
    """

    left: bool
    done: bool
    worst: float
    span: float


def hold_check(*, t: np.ndarray, error: np.ndarray, uncertainty: np.ndarray, tolerance: float,
               hold_time: float) -> Hold:
    """Whether the measured roll stayed within the tolerance over the hold, from the readings so far.

    Parameters
    ----------
    t : numpy.ndarray
        Rig times [s] of the readings (roll_state stamps), the first at the instant the goal looked reached.
    error : numpy.ndarray
        Target minus the roll read at each of them [rad].
    uncertainty : numpy.ndarray
        How far each error itself may be off [rad] (a few standard errors of its reading): each must be within
        ``tolerance`` by that much more, as for :func:`reached`.
    tolerance : float
        The goal's tolerance [rad].
    hold_time : float
        Rig time [s] the roll must stay within the tolerance.

    Returns
    -------
    Hold
        ``left`` as soon as one reading is outside (or not finite); ``done`` once the readings span ``hold_time``
        with none outside; neither while the hold goes on.
    """
    t, error = np.asarray(t, dtype=float), np.asarray(error, dtype=float)
    uncertainty = np.broadcast_to(np.asarray(uncertainty, dtype=float), error.shape)
    if error.size == 0:
        return Hold(left=False, done=False, worst=math.nan, span=0.0)
    inside = np.isfinite(error) & (np.abs(error) <= tolerance - uncertainty)
    worst = float(np.max(np.abs(error)))
    span = float(t[-1] - t[0])
    left = not bool(np.all(inside))
    return Hold(left=left, done=not left and span >= hold_time, worst=worst, span=span)
