"""The return stroke: zero momentum, the roll it adds, and the identities behind its shape."""
from __future__ import annotations

import math

import numpy as np
import pytest

from paper_rig import DEG, down_motion, fly, kinks_of_down, kinks_of_return, return_motion
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.inverse import RollPlanner
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.return_stroke import plan_return, predict

T_F = 0.1


class _Reversed:
    """A down-stroke flown backwards in angle: the same sweeps, peak times and duration, wings going up."""

    def __init__(self, stroke: Stroke) -> None:
        self.stroke, self.duration, self.kinks = stroke, stroke.duration, stroke.kinks

    def wings(self, *, t):
        q_r, q_l, r_r, r_l = self.stroke.wings(t=t)
        return self.stroke.sweep_right - q_r, self.stroke.sweep_left - q_l, -r_r, -r_l


def _planned(params, roll):
    plan = RollPlanner(params=params, profile="triangular", reference_duration=T_F).plan(roll=roll,
                                                                                         stroke_duration=T_F)
    return Stroke(profile="triangular", sweep_right=plan.sweep_right, sweep_left=plan.sweep_left,
                  peak_right=plan.peak_right, peak_left=plan.peak_left, duration=T_F)


@pytest.mark.parametrize("c_star, i_star, u_star", [(1.0, 0.0, 0.0), (1.5, 0.1, 0.0), (3.0, 0.2, 0.8)])
def test_predict_agrees_with_the_adaptive_reference(c_star, i_star, u_star):
    params = ModelParams(c_star=c_star, i_star=i_star, u_star=u_star)
    stroke = Stroke(profile="triangular", sweep_right=1.1, sweep_left=2.3, peak_right=0.7, peak_left=0.2,
                    duration=T_F)
    roll, rate = predict(params=params, stroke_duration=T_F, stroke=stroke)
    ref = simulate(params=params, profile="triangular", sweep_right=1.1, sweep_left=2.3, peak_right=0.7,
                   peak_left=0.2)
    assert roll == pytest.approx(ref.roll_final, abs=1e-7)
    # 160 fixed steps: the rate within 2e-6 rad/s of DOP853 at rtol 1e-10 (wing speeds up to 46 rad/s here)
    assert rate == pytest.approx(ref.roll_rate_final / T_F, abs=5e-6)


@pytest.mark.parametrize("u_star", [0.0, 0.8])
def test_a_return_of_the_down_strokes_own_shape_undoes_its_roll(u_star):
    # The torque is odd in the wing's total rate: flying the same stroke upwards mirrors ψ exactly.
    params = ModelParams(c_star=1.5, i_star=0.1, u_star=u_star)
    stroke = Stroke(profile="smooth", sweep_right=0.9, sweep_left=2.1, peak_right=0.62, peak_left=0.38,
                    duration=T_F)
    down = predict(params=params, stroke_duration=T_F, stroke=stroke)
    up = predict(params=params, stroke_duration=T_F, stroke=_Reversed(stroke))
    assert up[0] == pytest.approx(-down[0], abs=1e-12)
    assert up[1] == pytest.approx(-down[1], abs=1e-12)


def test_a_return_adds_the_same_roll_however_slowly_it_is_flown_at_zero_forward_speed():
    params = ModelParams(c_star=1.0)
    rolls = [predict(params=params, stroke_duration=T_F,
                     stroke=ReturnStroke(profile="triangular", sweep_right=1.0, sweep_left=2.0,
                                         duration_right=0.6 * d, duration_left=d))[0] for d in (0.1, 0.4, 2.0)]
    assert np.ptp(rolls) < 1e-9
    assert abs(rolls[0]) > 0.1  # and that roll is not small


@pytest.mark.parametrize("c_star, i_star, roll_deg", [(1.0, 0.0, 30.0), (1.0, 0.0, -60.0), (1.5, 0.1, 10.0),
                                                      (1.5, 0.1, -45.0)])
def test_the_planned_return_leaves_the_body_at_rest_and_rolls_it_as_predicted(c_star, i_star, roll_deg):
    params = ModelParams(c_star=c_star, i_star=i_star)
    down = _planned(params, roll_deg * DEG)
    back = plan_return(params=params, stroke_duration=T_F, profile="triangular", sweep_right=down.sweep_right,
                       sweep_left=down.sweep_left, duration=0.3)
    assert back.feasible, back.reason
    assert max(back.duration_right, back.duration_left) == pytest.approx(0.3)
    # The truth: the paper's equation of motion, flown from rest through the down-stroke, then the return.
    (roll, rate), _ = fly(c_star=c_star, i_star=i_star, duration=T_F,
                          motion=down_motion(sweep_right=down.sweep_right, sweep_left=down.sweep_left,
                                             peak_right=down.peak_right, peak_left=down.peak_left, duration=T_F),
                          kinks=kinks_of_down(peak_right=down.peak_right, peak_left=down.peak_left, duration=T_F))
    assert roll == pytest.approx(roll_deg * DEG, abs=2e-6) and abs(rate) < 1e-4
    (end, end_rate), _ = fly(c_star=c_star, i_star=i_star, duration=0.3, roll=roll, roll_rate=rate,
                             motion=return_motion(sweep_right=down.sweep_right, sweep_left=down.sweep_left,
                                                  duration_right=back.duration_right,
                                                  duration_left=back.duration_left),
                             kinks=kinks_of_return(duration_right=back.duration_right,
                                                   duration_left=back.duration_left))
    assert end - roll == pytest.approx(back.predicted_roll, abs=2e-5)
    assert abs(end_rate) < 2e-4  # rad/s: at rest (wing speeds reach 50 rad/s)
    # and the return undoes much of the down-stroke: the cycle nets less, in the other sense
    assert abs(roll + back.predicted_roll) < abs(roll) and (roll + back.predicted_roll) * roll < 0


def test_a_return_planned_from_a_rolling_body_arrests_it():
    params = ModelParams(c_star=1.5, i_star=0.1)
    back = plan_return(params=params, stroke_duration=T_F, profile="triangular", sweep_right=1.2, sweep_left=2.0,
                       duration=0.3, initial_roll_rate=0.4)
    assert back.feasible, back.reason
    (_, end_rate), _ = fly(c_star=1.5, i_star=0.1, duration=0.3, roll_rate=0.4,
                           motion=return_motion(sweep_right=1.2, sweep_left=2.0, duration_right=back.duration_right,
                                                duration_left=back.duration_left),
                           kinks=kinks_of_return(duration_right=back.duration_right,
                                                 duration_left=back.duration_left))
    assert abs(end_rate) < 2e-4
    # planned from rest instead, the same sweeps leave the rate that was not accounted for
    rest = plan_return(params=params, stroke_duration=T_F, profile="triangular", sweep_right=1.2, sweep_left=2.0,
                       duration=0.3)
    assert (rest.duration_right, rest.duration_left) != pytest.approx((back.duration_right, back.duration_left))


def test_equal_sweeps_return_together_and_add_no_roll():
    back = plan_return(params=ModelParams(c_star=1.0, i_star=0.1), stroke_duration=T_F, profile="smooth",
                       sweep_right=1.5, sweep_left=1.5, duration=0.2)
    assert back.feasible and back.duration_right == back.duration_left == pytest.approx(0.2)
    assert abs(back.predicted_roll) < 1e-12


def test_the_model_and_the_rigs_fly_the_same_return():
    # plan_return's own kinematics and domain.stroke.ReturnStroke (what the rigs fly) are one motion.
    params = ModelParams(c_star=1.5, i_star=0.1)
    back = plan_return(params=params, stroke_duration=T_F, profile="triangular", sweep_right=0.8, sweep_left=2.6,
                       duration=0.3)
    flown = predict(params=params, stroke_duration=T_F, stroke=ReturnStroke(**back.stroke_args()))
    assert flown == pytest.approx((back.predicted_roll, back.predicted_roll_rate), abs=1e-12)


def test_a_wing_that_did_not_move_leaves_no_return_that_stops_the_body():
    # At U = 0 a single wing's return has no time scale to trade: whatever its duration, it leaves a rate.
    back = plan_return(params=ModelParams(c_star=1.0), stroke_duration=T_F, profile="triangular", sweep_right=0.0,
                       sweep_left=2.0, duration=0.3)
    assert not back.feasible and "leaves the body at rest" in back.reason
    assert abs(back.predicted_roll_rate) > 0.1


def test_the_wing_speed_limit_bounds_the_shorter_return():
    back = plan_return(params=ModelParams(c_star=1.0), stroke_duration=T_F, profile="triangular", sweep_right=0.5,
                       sweep_left=2.5, duration=0.3, max_wing_speed=30.0)
    for sweep, duration in ((0.5, back.duration_right), (2.5, back.duration_left)):
        assert 2.0 * sweep / duration <= 30.0 + 1e-9


@pytest.mark.parametrize("change, field", [({"sweep_right": math.nan}, "sweep_right"),
                                           ({"sweep_left": 4.0}, "sweep_left"),
                                           ({"duration": 1e9}, "return duration"),
                                           ({"duration": math.inf}, "return duration"),
                                           ({"initial_roll_rate": math.inf}, "initial_roll_rate"),
                                           ({"profile": "square"}, "profile"),
                                           ({"max_wing_speed": 5.0}, "max_wing_speed")])
def test_bad_arguments_are_named(change, field):
    args = dict(params=ModelParams(c_star=1.0), stroke_duration=T_F, profile="triangular", sweep_right=1.0,
                sweep_left=2.0, duration=0.3)
    args.update(change)
    with pytest.raises(ValueError, match=field):
        plan_return(**args)
