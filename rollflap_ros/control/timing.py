"""When a cycle starts, in rig time: the lead it is planned with and the delay the rig takes to start it.

At U = 0 a body's rate decays only as 1/t, so the body coasts on while the controller fits and plans (seconds). A
cycle is therefore planned for the state the model predicts (:func:`rollflap_ros.control.cycle.coast`) at a start
:attr:`CycleTiming.lead` seconds of rig time after its measurement, and its profile is published that long after the
measurement less the rig's start delay (publication to the wings leaving the stroke-start pose), which the last
flown cycle measured. A plan that took longer than its lead missed its start and is planned again, with the lead its
planning time calls for.

What the roll is at an instant comes from the samples before it (:func:`roll_line`): a line through them, not one
noisy sample.

All times are rig time [s]: the stamps of ``roll_state``, so a busy host delays the controller's view but not the
clock it plans on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The lead at first, at least, at most [s]; and the factor over the last planning time it keeps.
FIRST_LEAD, MIN_LEAD, MAX_LEAD, LEAD_MARGIN = 2.0, 0.2, 10.0, 1.5
# A wing this far from the stroke-start pose [rad] has started its stroke (how the start delay is measured).
WING_MOVED = 1e-3
# Largest start delay [s] believed (a rig that waits longer is waiting for something else).
MAX_START_DELAY = 1.0
# Rig time [s] of roll_state kept before a cycle's wings move and after its result: the rest around the cycle that
# the identification sees.
CYCLE_MARGIN = 0.05
# Fewest samples a roll line is fitted through (its standard error needs some residual degrees of freedom).
LINE_SAMPLES = 5


@dataclass
class CycleTiming:
    """The lead and start delay the controller has learnt so far.

    Attributes
    ----------
    lead : float
        Rig time [s] from a cycle's measurement to its planned start.
    start_delay : float
        Rig time [s] from publishing a profile to its stroke's start, as last measured.
    """

    lead: float = FIRST_LEAD
    start_delay: float = 0.0

    def publish_time(self, *, measured_at: float, lead: float) -> float:
        """When [s of rig time] to publish a cycle measured at ``measured_at`` and planned ``lead`` s ahead."""
        return measured_at + lead - self.start_delay

    def planned(self, *, took: float, lead: float) -> bool:
        """Record that planning a cycle for ``lead`` s ahead took ``took`` s of rig time; whether it made its start.

        The next lead is :data:`LEAD_MARGIN` times the planning time plus the start delay, within
        [:data:`MIN_LEAD`, :data:`MAX_LEAD`].
        """
        self.lead = min(MAX_LEAD, max(MIN_LEAD, LEAD_MARGIN * took + self.start_delay))
        return took <= lead - self.start_delay

    def flown(self, *, published: float, t: np.ndarray, wing_right: np.ndarray, wing_left: np.ndarray) -> float:
        """Record a flown cycle from its samples (rig times ``t`` [s], wing angles [rad] from the stroke-start pose)
        from its publication at ``published`` [s] on; the start of the samples the identification is given [s].

        The start delay becomes the time from ``published`` to the first sample with a wing more than
        :data:`WING_MOVED` from the start pose (at most :data:`MAX_START_DELAY`); the fit's window begins
        :data:`CYCLE_MARGIN` before it (at ``published`` when no wing moved).
        """
        t = np.asarray(t, dtype=float)
        moved = np.maximum(np.abs(np.asarray(wing_right, dtype=float)), np.abs(np.asarray(wing_left, dtype=float)))
        moving = np.flatnonzero((t >= published) & (moved > WING_MOVED))
        if moving.size == 0:
            return published
        first = float(t[moving[0]])
        self.start_delay = min(MAX_START_DELAY, max(0.0, first - published))
        return first - CYCLE_MARGIN


@dataclass(frozen=True)
class RollLine:
    """A least-squares line through recent roll samples, read at its newest instant: the roll [rad] there, the slope
    [rad/s], and the standard error of that roll [rad] (from the line's residuals: encoder noise, and any curvature
    of the roll over the window)."""

    roll: float
    rate: float
    roll_stderr: float


def roll_line(*, t: np.ndarray, roll: np.ndarray, at: float, window: float) -> RollLine | None:
    """The least-squares line through the finite ``roll`` [rad] samples at times ``t`` [s] within ``window`` s before
    ``at`` [s], read at ``at``; None with fewer than :data:`LINE_SAMPLES` samples or no time spread.

    Read at its end, a line through n samples of white noise sigma has a roll error of about 2 sigma / sqrt(n): a
    better reading of the body's roll than the newest sample alone (sigma), for a body that moves at a steady rate
    over the window. Its slope is the rate of a rig that measures none.
    """
    t, roll = np.asarray(t, dtype=float), np.asarray(roll, dtype=float)
    keep = (t >= at - window) & (t <= at) & np.isfinite(roll) & np.isfinite(t)
    n = int(np.count_nonzero(keep))
    if n < LINE_SAMPLES or np.ptp(t[keep]) <= 0.0:
        return None
    dt, y = t[keep] - at, roll[keep]
    (rate, value), residuals, *_ = np.polyfit(dt, y, 1, full=True)
    spread = dt - dt.mean()
    variance = (float(residuals[0]) if residuals.size else 0.0) / (n - 2)
    stderr = math.sqrt(variance * (1.0 / n + dt.mean() ** 2 / float(spread @ spread)))
    return RollLine(roll=float(value), rate=float(rate), roll_stderr=stderr)


# A StrokeResult may be stamped this much rig time [s] after the newest roll_state the controller has when it comes:
# the rigs stamp it with their clock when they publish it (the sim its physics time, the driver its clock now), and
# roll_state, on another topic and reader, may still be on its way.
RESULT_STAMP_MARGIN = 1.0
# Slowest pace of rig time against wall time [rig s / wall s] a wait allows for (a fast sim on a loaded machine
# runs slower than real time): a wait for a roll_state stamped a gap ahead lasts at most gap / RIG_PACE wall seconds
# more than its silence timeout.
RIG_PACE = 0.5


def result_problem(*, command_id: int, stamp: float, expected_id: int | None, published: float,
                   newest: float) -> str:
    """Why a StrokeResult does not fit the stroke the controller published ("" if it does).

    Parameters
    ----------
    command_id : int
        The result's command id.
    stamp : float
        Its header stamp [s of rig time].
    expected_id : int or None
        The id of the profile the controller published and waits for (None: it waits for none).
    published : float
        Rig time [s] at which that profile was published (the newest roll_state stamp then).
    newest : float
        The newest roll_state stamp [s] when the result came.

    Returns
    -------
    str
        "" for the result of the stroke in the air, stamped on the rig's clock between its publication and
        :data:`RESULT_STAMP_MARGIN` after the newest roll_state; otherwise what is wrong with it.
    """
    if expected_id is None or command_id != expected_id:
        return f"command {command_id} is not the stroke in the air ({expected_id})"
    if not math.isfinite(stamp) or stamp < published:
        return f"stamped {stamp:.3f} s, before its profile was published at {published:.3f} s of rig time"
    if stamp > newest + RESULT_STAMP_MARGIN:
        return (f"stamped {stamp:.3f} s, more than {RESULT_STAMP_MARGIN:g} s after the newest roll_state "
                f"({newest:.3f} s)")
    return ""


def wait_limit(*, timeout: float, not_before: float | None, newest: float | None) -> float:
    """Longest wall time [s] a wait for a roll_state stamped at or after ``not_before`` [s] may last.

    ``timeout`` [s] (the longest silence allowed) plus the rig time still to come, ``not_before`` less the
    ``newest`` stamp [s] when the wait begins, at the pace :data:`RIG_PACE`: so a rig that keeps publishing but
    never reaches the stamp (or a stamp nothing will reach) cannot make the wait last for ever.
    """
    gap = 0.0 if not_before is None or newest is None else max(0.0, not_before - newest)
    return timeout + gap / RIG_PACE
