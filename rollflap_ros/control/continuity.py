"""Whether the rig under a closed loop is continuous: a body that was put back between two roll readings.

The controller plans each cycle from where the body is. A rig that re-centres the body when a stroke starts (the sim
with ``trial_from_rest`` true, a paper-style trial rig) flies every stroke from ψ = 0 at rest, so no cycle ever brings
the body closer and the goal flies to its stroke bound. Such a rig shows itself in ``roll_state``: between two
readings with the wings at rest at the stroke-start pose, the roll moves further than the body's rate at either of them
can carry it. With the wings at rest the body only coasts, its rate falling monotonically, so the larger of the two
rates bounds the step; across a stroke (wings moving) or a gap of readings longer than ``MAX_GAP`` (a stroke may
have flown in it) nothing is judged.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rollflap_ros.base import checks

# Least unexplained roll step [rad] between two readings that counts as a re-centring (2.9 deg): well above encoder
# noise (the HIL rig's 0.0005 rad) and the rounding of a rate over a 2 ms reading interval.
RECENTRE_JUMP = 0.05
# The wings count as at rest at the stroke-start pose within this [rad] of 0 (the driver's start tolerance is 0.5 deg).
REST_POSE = 0.01
# Longest interval between two readings that is judged [s]: shorter than any stroke and its return.
MAX_GAP = 0.05


def recentring(*, t: ArrayLike, roll: ArrayLike, roll_rate: ArrayLike, wing_right: ArrayLike, wing_left: ArrayLike,
               jump: float = RECENTRE_JUMP) -> str:
    """Why the readings show a body put back between two of them, or "" when they do not.

    Two successive readings are judged when both wings are within ``REST_POSE`` of the stroke-start pose at both
    and they are at most ``MAX_GAP`` apart. Their step is explained by the coasting body when
    ``|roll[i+1] - roll[i]|`` is at most ``max(|roll_rate[i]|, |roll_rate[i+1]|) * (t[i+1] - t[i])`` plus
    ``jump``; a larger step is a re-centring.

    Parameters
    ----------
    t : array_like
        Reading stamps [s], non-decreasing.
    roll : array_like
        Body roll ψ [rad] at each reading, REP 103.
    roll_rate : array_like
        ψ̇ [rad/s] at each reading.
    wing_right, wing_left : array_like
        Wing flap angles [rad] at each reading, 0 at the stroke-start pose.
    jump : float
        Unexplained step [rad] that counts as a re-centring, > 0.

    Returns
    -------
    str
        "" or a sentence naming the largest unexplained step (from, to [deg], at which stamp).
    """
    t, roll, rate, right, left = (np.asarray(a, dtype=float).ravel()
                                  for a in (t, roll, roll_rate, wing_right, wing_left))
    if not (t.size == roll.size == rate.size == right.size == left.size):
        raise ValueError(f"t, roll, roll_rate, wing_right and wing_left must have one length, got "
                         f"{[a.size for a in (t, roll, rate, right, left)]}")
    if not (math.isfinite(jump) and jump > 0.0):
        checks.fail("jump", "a finite positive angle [rad]", jump)
    keep = np.isfinite(t) & np.isfinite(roll) & np.isfinite(rate)
    t, roll, rate = t[keep], roll[keep], rate[keep]
    rest = (np.abs(right[keep]) <= REST_POSE) & (np.abs(left[keep]) <= REST_POSE)
    if t.size < 2:
        return ""
    dt = np.diff(t)
    judged = rest[:-1] & rest[1:] & (dt >= 0.0) & (dt <= MAX_GAP)
    reach = np.maximum(np.abs(rate[:-1]), np.abs(rate[1:])) * np.maximum(dt, 0.0)
    excess = np.where(judged, np.abs(np.diff(roll)) - reach, -np.inf)
    k = int(np.argmax(excess))
    if excess[k] <= jump:
        return ""
    return (f"the rig re-centres the body between strokes: roll_state went from {math.degrees(roll[k]):+.2f} deg "
            f"to {math.degrees(roll[k + 1]):+.2f} deg between two readings ({t[k + 1] - t[k]:.4f} s apart, at "
            f"{t[k + 1]:.3f} s), further than its rate can carry it; the closed loop needs a continuous rig "
            f"(sim_node: trial_from_rest:=false)")
