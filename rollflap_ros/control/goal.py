"""A FlyRoll goal, checked, with the controller's defaults filled in (what ``controller_node`` flies)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE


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
        raise ValueError(f"target_roll must be a finite number of rad, got {target!r}")
    given = float(goal.tolerance)
    if not (math.isfinite(given) and given >= 0.0):
        raise ValueError(f"tolerance must be finite and >= 0 rad (0: the node's {tolerance:g} rad), got {given!r}")
    duration = float(goal.stroke_duration)
    low, high = STROKE_DURATION_RANGE
    if duration != 0.0 and not (low <= duration <= high):
        raise ValueError(f"stroke_duration must be 0 (the node's {stroke_duration:g} s) or within [{low:g}, {high:g}] "
                         f"s, got {duration!r}")
    return GoalSettings(target_roll=target, relative=bool(goal.relative), tolerance=given or tolerance,
                        max_strokes=int(goal.max_strokes) or max_strokes, stroke_duration=duration or stroke_duration)
