"""A rig that re-centres the body between strokes, told from its roll readings (issue 22 item 3).

Truth: the closed form of the coasting body (U = 0: ψ̇(t) = ψ̇₀ / (1 + k ψ̇₀ t), ψ(t) = ψ₀ + ln(1 + k ψ̇₀ t) / k,
k = 2C*/(1 + 2I*)) and a cycle flown on the paper's equation of motion (tests/paper_rig.py), sampled as a 500 Hz rig.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from paper_rig import DEG, fly_cycle
from rollflap_ros.control.continuity import RECENTRE_JUMP, recentring
from rollflap_ros.control.cycle import plan_cycle
from rollflap_ros.model.inverse import RollPlanner
from rollflap_ros.model.params import ModelParams

RATE, C_STAR, I_STAR = 500.0, 1.5, 0.1
K = 2.0 * C_STAR / (1.0 + 2.0 * I_STAR)


def coasting(*, roll: float, rate: float, seconds: float, noise: float = 0.0005, seed: int = 3) -> dict:
    t = np.arange(0.0, seconds, 1.0 / RATE)
    noisy = np.random.default_rng(seed).normal(0.0, noise, t.size)
    return dict(t=t, roll=roll + np.log1p(K * rate * t) / K + noisy, roll_rate=rate / (1.0 + K * rate * t),
                wing_right=np.zeros_like(t), wing_left=np.zeros_like(t))


def test_a_coasting_body_is_continuous_and_one_put_back_to_rest_at_zero_is_not():
    body = coasting(roll=1.2, rate=0.4, seconds=1.0)
    assert recentring(**body) == ""
    # The rig re-centres at the stroke's start (0.5 s): from there the readings are of a body at rest at 0.
    cut = body["t"] >= 0.5
    body["roll"][cut], body["roll_rate"][cut] = 0.0, 0.0
    why = recentring(**body)
    before = math.degrees(1.2 + math.log1p(K * 0.4 * 0.498) / K)
    assert f"from {before:+.2f} deg to +0.00 deg" in why and "trial_from_rest:=false" in why, why


def test_a_fast_coast_over_a_gap_is_explained_by_its_rate():
    # 3 rad/s over 15 ms of lost readings: 0.045 rad moved, explained by the rate, not a re-centring.
    body = coasting(roll=0.3, rate=3.0, seconds=0.2, noise=0.0)
    keep = (body["t"] < 0.05) | (body["t"] > 0.065)
    assert recentring(**{name: values[keep] for name, values in body.items()}) == ""


def test_a_continuous_cycle_on_the_paper_rig_is_not_taken_for_a_re_centring_even_with_readings_lost_mid_stroke():
    params = ModelParams(c_star=1.0)
    planner = RollPlanner(params=params, profile="triangular", reference_duration=0.1)
    cycle = plan_cycle(plan_down=lambda r: planner.plan(roll=r, stroke_duration=0.1), params=params,
                       stroke_duration=0.1, error=40 * DEG, roll_rate=0.0, return_duration=0.3)
    _, samples = fly_cycle(cycle, roll=0.7, roll_rate=0.05, c_star=C_STAR, i_star=I_STAR, down_duration=0.1,
                           sample_rate=RATE)
    samples["roll_rate"] = np.gradient(samples["roll"], samples["t"])
    assert recentring(**samples) == ""
    # 60 ms of readings lost across the down-stroke's peak rate: the wings move there, so nothing is judged.
    keep = (samples["t"] < 0.02) | (samples["t"] > 0.08)
    assert recentring(**{name: values[keep] for name, values in samples.items()}) == ""


def test_a_jump_with_the_wings_moving_or_across_a_long_gap_is_not_judged():
    t = np.array([0.0, 0.002, 0.004, 0.2])
    roll, rate = np.array([1.0, 1.0, 0.0, 0.9]), np.zeros(4)
    moving = np.array([0.0, 0.0, 0.3, 0.0])
    assert recentring(t=t[:3], roll=roll[:3], roll_rate=rate[:3], wing_right=moving[:3],
                      wing_left=np.zeros(3)) == ""
    assert recentring(t=t[2:], roll=roll[2:], roll_rate=rate[2:], wing_right=np.zeros(2), wing_left=np.zeros(2)) == ""
    assert "re-centres" in recentring(t=t[:3], roll=roll[:3], roll_rate=rate[:3], wing_right=np.zeros(3),
                                      wing_left=np.zeros(3))


def test_a_step_just_over_the_threshold_counts_and_one_under_it_does_not_and_nan_readings_are_left_out():
    t, zeros = np.array([0.0, 0.002, 0.004]), np.zeros(3)
    over = recentring(t=t, roll=np.array([0.0, 0.0, RECENTRE_JUMP * 1.01]), roll_rate=zeros, wing_right=zeros,
                      wing_left=zeros)
    under = recentring(t=t, roll=np.array([0.0, 0.0, RECENTRE_JUMP * 0.99]), roll_rate=zeros, wing_right=zeros,
                       wing_left=zeros)
    assert over and under == ""
    assert recentring(t=t, roll=np.array([0.0, math.nan, 0.01]), roll_rate=zeros, wing_right=zeros,
                      wing_left=zeros) == ""


@pytest.mark.parametrize("kwargs, words", [
    (dict(t=[0.0, 1.0], roll=[0.0], roll_rate=[0.0, 0.0], wing_right=[0.0, 0.0], wing_left=[0.0, 0.0]), "one length"),
    (dict(t=[0.0], roll=[0.0], roll_rate=[0.0], wing_right=[0.0], wing_left=[0.0], jump=0.0), "jump"),
    (dict(t=[0.0], roll=[0.0], roll_rate=[0.0], wing_right=[0.0], wing_left=[0.0], jump=math.nan), "jump"),
])
def test_malformed_readings_are_refused(kwargs, words):
    with pytest.raises(ValueError, match=words):
        recentring(**kwargs)
