"""rollflap_ros.control.goal: a FlyRoll goal checked with the node's defaults, and when it is reached."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rollflap_ros.action import FlyRoll
from rollflap_ros.control.goal import GoalSettings, goal_settings, reached
from rollflap_ros.model.params import ModelParams

DEFAULTS = dict(tolerance=0.01, max_strokes=10, stroke_duration=0.1)


def test_goal_settings_fill_the_defaults_and_name_the_bad_field():
    goal = goal_settings(FlyRoll.Goal(target_roll=0.5), **DEFAULTS)
    assert (goal.target_roll, goal.tolerance, goal.max_strokes, goal.stroke_duration) == (0.5, 0.01, 10, 0.1)
    goal = goal_settings(FlyRoll.Goal(target_roll=-0.5, relative=True, tolerance=0.02, max_strokes=3,
                                      stroke_duration=0.2), **DEFAULTS)
    assert (goal.relative, goal.tolerance, goal.max_strokes, goal.stroke_duration) == (True, 0.02, 3, 0.2)
    edges = goal_settings(FlyRoll.Goal(tolerance=1e-6, max_strokes=10_000), **DEFAULTS)
    assert (edges.tolerance, edges.max_strokes) == (1e-6, 10_000)
    with pytest.raises(ValueError, match="stroke_duration must be 0 .* within \\[0.005, 10\\] s, got 0.001"):
        goal_settings(FlyRoll.Goal(target_roll=0.5, stroke_duration=0.001), **DEFAULTS)
    for field, value in (("target_roll", math.nan), ("target_roll", -math.inf), ("tolerance", -0.1),
                         ("tolerance", math.nan), ("tolerance", 5e-324), ("tolerance", 4.0), ("max_strokes", 10_001),
                         ("max_strokes", 2**32 - 1)):
        with pytest.raises(ValueError, match=f"^{field} must be"):
            goal_settings(FlyRoll.Goal(**{field: value}), **DEFAULTS)


GOAL = GoalSettings(target_roll=1.0, relative=False, tolerance=math.radians(0.5), max_strokes=10,
                    stroke_duration=0.1)
C, I = 1.5, 0.1


def _drift(rate: float, hold: float) -> float:
    """Closed form at U = 0, wings at rest: ψ(t) = ln(1 + kψ̇₀t)/k, k = 2C*/(1 + 2I*) (odd in ψ̇₀)."""
    k = 2 * C / (1 + 2 * I)
    return math.copysign(math.log1p(k * abs(rate) * hold) / k, rate)


@pytest.mark.parametrize("rate", [0.004, -0.004])
def test_a_goal_is_reached_only_if_the_coasting_body_stays_within_the_tolerance(rate):
    params = ModelParams(c_star=C, i_star=I)
    hold = 1.0
    drift = _drift(rate, hold)  # about 0.23 deg of coasting in 1 s
    # error = target - roll, and the drift adds to the roll: an error of the rate's sense shrinks, the other grows.
    inside = math.copysign(GOAL.tolerance - 0.5 * abs(drift), rate)
    outside = math.copysign(GOAL.tolerance - 0.5 * abs(drift), -rate)
    assert abs(outside - drift) > GOAL.tolerance >= abs(inside - drift)
    assert reached(goal=GOAL, error=inside, roll_rate=rate, rate_tolerance=0.005, hold_time=hold, params=params)
    assert not reached(goal=GOAL, error=outside, roll_rate=rate, rate_tolerance=0.005, hold_time=hold, params=params)
    # hold_time 0: the tolerance alone.
    assert reached(goal=GOAL, error=outside, roll_rate=rate, rate_tolerance=0.005, hold_time=0.0, params=params)


def test_a_goal_is_not_reached_outside_the_tolerance_or_too_fast():
    params = ModelParams(c_star=C, i_star=I)
    args = dict(goal=GOAL, rate_tolerance=0.005, hold_time=0.0, params=params)
    assert reached(error=GOAL.tolerance, roll_rate=0.0, **args)
    assert not reached(error=1.0001 * GOAL.tolerance, roll_rate=0.0, **args)
    assert not reached(error=0.0, roll_rate=0.0051, **args)
    assert not reached(error=math.nan, roll_rate=0.0, **args)
    assert not reached(error=0.0, roll_rate=math.nan, **args)


@pytest.mark.parametrize("rate", [0.004, -0.004])
def test_an_uncertain_reading_must_be_inside_the_tolerance_by_its_uncertainty_now_and_after_the_hold(rate):
    params = ModelParams(c_star=C, i_star=I)
    hold, u = 1.0, 1e-4
    drift = _drift(rate, hold)
    args = dict(goal=GOAL, roll_rate=rate, rate_tolerance=0.005, params=params, uncertainty=u)
    # now: an error of exactly tolerance - u is reached, a bit more is not (hold 0: the check now alone)
    assert reached(error=GOAL.tolerance - u, hold_time=0.0, **args)
    assert not reached(error=GOAL.tolerance - 0.9 * u, hold_time=0.0, **args)
    # after the hold: the error of the rate's sense shrinks by the drift; the other grows by it
    grows = math.copysign(GOAL.tolerance - abs(drift) - 0.5 * u, -rate)
    assert reached(error=grows, hold_time=hold, **{**args, "uncertainty": 0.0})
    assert not reached(error=grows, hold_time=hold, **args)
    assert reached(error=math.copysign(GOAL.tolerance - abs(drift) - 1.5 * u, -rate), hold_time=hold, **args)


def test_the_hold_holds_only_if_every_measured_reading_stays_within_the_tolerance_for_hold_time():
    from rollflap_ros.control.goal import hold_check

    tolerance, hold_time = math.radians(0.5), 1.0
    t = np.arange(0.0, 1.0 + 1e-9, 0.002)  # 500 Hz readings over the hold, from the instant it looked reached
    still = np.full(t.size, 0.2 * tolerance)
    assert hold_check(t=t, error=still, uncertainty=0.0, tolerance=tolerance, hold_time=hold_time).done
    # Not over yet: neither held nor left.
    part = hold_check(t=t[:100], error=still[:100], uncertainty=0.0, tolerance=tolerance, hold_time=hold_time)
    assert not part.done and not part.left and part.span == pytest.approx(0.198)
    # A drift that the model did not predict takes the roll out of the tolerance 0.6 s in: not reached.
    drift = 0.2 * tolerance + 1.3 * tolerance * t
    out = hold_check(t=t, error=drift, uncertainty=0.0, tolerance=tolerance, hold_time=hold_time)
    assert out.left and not out.done and out.worst == pytest.approx(1.5 * tolerance)
    first_out = int(np.argmax(np.abs(drift) > tolerance))
    assert 0.6 <= t[first_out] <= 0.65
    assert hold_check(t=t[:first_out + 1], error=drift[:first_out + 1], uncertainty=0.0, tolerance=tolerance,
                      hold_time=hold_time).left
    assert not hold_check(t=t[:first_out], error=drift[:first_out], uncertainty=0.0, tolerance=tolerance,
                          hold_time=hold_time).left
    # Inside only by less than its uncertainty, or not a number: left.
    near = np.full(t.size, 0.9 * tolerance)
    assert hold_check(t=t, error=near, uncertainty=0.2 * tolerance, tolerance=tolerance, hold_time=hold_time).left
    assert hold_check(t=t, error=-near, uncertainty=0.05 * tolerance, tolerance=tolerance, hold_time=hold_time).done
    spoofed = still.copy()
    spoofed[300] = -math.inf
    assert hold_check(t=t, error=spoofed, uncertainty=0.0, tolerance=tolerance, hold_time=hold_time).left
    spoofed[300] = math.nan
    assert hold_check(t=t, error=spoofed, uncertainty=0.0, tolerance=tolerance, hold_time=hold_time).left
    # A hold of 0 s: the reading the goal looked reached at is the hold.
    assert hold_check(t=t[:1], error=still[:1], uncertainty=0.0, tolerance=tolerance, hold_time=0.0).done
    empty = hold_check(t=[], error=[], uncertainty=[], tolerance=tolerance, hold_time=hold_time)
    assert not empty.done and not empty.left
