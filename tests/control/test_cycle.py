"""The closed loop without ROS: plan a cycle for the remaining error, fly it on an independent rig, correct C*, I*.

The rig is the paper's equation of motion integrated by solve_ivp (tests/paper_rig.py) with C* = 1.5, I* = 0.1,
never re-centred; the controller starts from C* = 1, I* = 0 (the issue's figures: 30° within 0.5° in at most 3
cycles, 120° in at most 6, the residual rate falling).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from paper_rig import DEG, fly_cycle
from rollflap_ros.control.adaptation import OnlineIdentification
from rollflap_ros.control.cycle import coast, plan_cycle
from rollflap_ros.model.inverse import RollPlanner
from rollflap_ros.model.params import ModelParams

T_F, T_RETURN, RATE = 0.1, 0.3, 500.0
HIDDEN = ModelParams(c_star=1.5, i_star=0.1)


def _closed_loop(target, max_cycles):
    estimates = ModelParams(c_star=1.0, i_star=0.0)
    adaptation = OnlineIdentification(c_star=1.0, i_star=0.0, u_star=0.0, stroke_duration=T_F)
    roll, rate, log = 0.0, 0.0, []
    noise = np.random.default_rng(7)
    for _ in range(max_cycles):
        if abs(target - roll) <= 0.5 * DEG:
            break
        planner = RollPlanner(params=estimates, profile="triangular", reference_duration=T_F)
        cycle = plan_cycle(plan_down=lambda r: planner.plan(roll=r, stroke_duration=T_F), params=estimates,
                           stroke_duration=T_F, error=target - roll, roll_rate=rate, return_duration=T_RETURN)
        assert cycle.feasible, cycle.reason
        (roll, rate), samples = fly_cycle(cycle, roll=roll, roll_rate=rate, c_star=HIDDEN.c_star, i_star=HIDDEN.i_star,
                                          down_duration=T_F, sample_rate=RATE)
        samples["roll"] = samples["roll"] + noise.normal(0.0, 0.01 * DEG, samples["roll"].size)  # the encoder
        adaptation.add(**samples)
        estimates = adaptation.update()
        log.append((roll, rate, cycle.predicted_roll, estimates))
    return log


@pytest.mark.parametrize("target_deg, max_cycles", [(30.0, 3), (120.0, 6)])
def test_the_loop_reaches_the_target_on_a_rig_it_does_not_know(target_deg, max_cycles):
    log = _closed_loop(target_deg * DEG, max_cycles)
    roll, rate, _, estimates = log[-1]
    assert abs(roll - target_deg * DEG) <= 0.5 * DEG, [math.degrees(r[0]) for r in log]
    assert abs(rate) < abs(log[0][1]) / 10  # the residual rate falls as the model is corrected
    assert estimates.c_star == pytest.approx(HIDDEN.c_star, rel=0.03)
    assert estimates.i_star == pytest.approx(HIDDEN.i_star, abs=0.02)


@pytest.fixture(scope="module")
def planner():
    return RollPlanner(params=ModelParams(c_star=1.0), profile="triangular", reference_duration=T_F)


def test_an_error_beyond_one_cycle_gets_the_largest_cycle_towards_it(planner):
    params = ModelParams(c_star=1.0)
    cycle = plan_cycle(plan_down=lambda r: planner.plan(roll=r, stroke_duration=T_F), params=params,
                       stroke_duration=T_F, error=170 * DEG, roll_rate=0.0, return_duration=T_RETURN)
    assert cycle.feasible and "left for the next" in cycle.reason
    assert 30 * DEG < cycle.predicted_roll < 170 * DEG
    # the cycle that nets a positive roll starts with the largest down-stroke the other way
    low, _ = planner.reachable_range(stroke_duration=T_F)
    assert cycle.requested_roll == pytest.approx(low)


@pytest.mark.parametrize("error", [math.nan, math.inf])
def test_a_malformed_error_is_refused(planner, error):
    params = ModelParams(c_star=1.0)
    with pytest.raises(ValueError, match="error"):
        plan_cycle(plan_down=lambda r: planner.plan(roll=r, stroke_duration=T_F), params=params,
                   stroke_duration=T_F, error=error, roll_rate=0.0, return_duration=T_RETURN)


@pytest.mark.parametrize("rate", [0.3, -0.05, 1e-3])
def test_coast_is_the_closed_form_of_a_body_damped_by_both_resting_wings(rate):
    """At U = 0 with the wings at rest, (1 + 2I*) ψ̈ = -2C* ψ̇|ψ̇|: ψ̇(t) = ψ̇₀/(1 + kψ̇₀t), ψ = ln(1 + kψ̇₀t)/k
    (k = 2C*/(1 + 2I*), for ψ̇₀ > 0, and odd in ψ̇₀)."""
    k, t = 2 * HIDDEN.c_star / (1 + 2 * HIDDEN.i_star), 2.5
    a = abs(rate)
    expected = math.copysign(math.log1p(k * a * t) / k, rate), math.copysign(a / (1 + k * a * t), rate)
    got = coast(params=HIDDEN, stroke_duration=0.1, roll_rate=rate, duration=t)
    assert got == pytest.approx(expected, rel=1e-6, abs=1e-12)
    assert coast(params=ModelParams(c_star=1.0), stroke_duration=0.1, roll_rate=rate, duration=0.0) == (0.0, rate)


def _return_speeds(cycle) -> list[float]:
    back = cycle.return_plan  # peak joint speed 2 dphi / d of both profiles (model.inverse)
    return [2.0 * back.sweep_right / back.duration_right, 2.0 * back.sweep_left / back.duration_left]


def test_a_speed_limit_keeps_every_return_within_it_and_a_return_too_short_for_it_is_refused(planner):
    """Issue 22 item 2: unlimited, the 120 deg error's first cycle returns its long wing at 69 rad/s (the
    rig allows 60); limited to 60 rad/s no wing returns faster, and the cycle still brings the body closer. A
    return duration the limit cannot fly the sweep in is refused with the reason, never planned slowed."""
    params = ModelParams(c_star=1.0)

    def cycle(**limit):
        return plan_cycle(plan_down=lambda r: planner.plan(roll=r, stroke_duration=T_F), params=params,
                          stroke_duration=T_F, error=120 * DEG, roll_rate=0.0, return_duration=T_RETURN, **limit)

    free, limited = cycle(), cycle(max_wing_speed=60.0)
    assert free.feasible and limited.feasible
    assert max(_return_speeds(free)) > 60.0, _return_speeds(free)
    assert max(_return_speeds(limited)) <= 60.0 * (1.0 + 1e-12), _return_speeds(limited)
    assert 0.0 < limited.predicted_roll < 120 * DEG
    with pytest.raises(ValueError, match="too short for max_wing_speed 5 rad/s"):
        cycle(max_wing_speed=5.0)  # a 90 deg return at 5 rad/s needs 0.63 s, more than T_RETURN
