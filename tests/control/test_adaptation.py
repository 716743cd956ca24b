"""The online fit of C*, I* leaves out a cycle the rig did not fly as its samples say, and only such a cycle.

The rig is the paper's equation of motion integrated by solve_ivp (tests/paper_rig.py) with C* = 1.5, I* = 0.1,
never re-centred, sampled at 500 Hz with 0.01 deg of encoder noise. The odd cycle is flown with every wing angle
20 % larger than its samples report (the emulated rig's servo stream bent a cycle that much in the HIL test, the
wings' telemetry showing the plan).
"""
from __future__ import annotations

import numpy as np
import pytest

from paper_rig import DEG, fly_cycle
from rollflap_ros.control.adaptation import OnlineIdentification
from rollflap_ros.control.cycle import plan_cycle
from rollflap_ros.model.inverse import RollPlanner
from rollflap_ros.model.params import ModelParams

T_F, T_RETURN, RATE = 0.1, 0.3, 500.0
HIDDEN = ModelParams(c_star=1.5, i_star=0.1)
ERRORS_DEG = (30.0, -20.0, 45.0, -10.0, 25.0)


@pytest.fixture(scope="module")
def cycles():
    """Five cycles planned with the true model for ERRORS_DEG in turn: (cycle, start roll, start rate)."""
    planner = RollPlanner(params=HIDDEN, profile="triangular", reference_duration=T_F)
    out, roll, rate = [], 0.0, 0.0
    for error in ERRORS_DEG:
        cycle = plan_cycle(plan_down=lambda r: planner.plan(roll=r, stroke_duration=T_F), params=HIDDEN,
                           stroke_duration=T_F, error=error * DEG, roll_rate=rate, return_duration=T_RETURN)
        assert cycle.feasible, cycle.reason
        out.append((cycle, roll, rate))
        (roll, rate), _ = fly_cycle(cycle, roll=roll, roll_rate=rate, c_star=HIDDEN.c_star, i_star=HIDDEN.i_star,
                                    down_duration=T_F, sample_rate=RATE)
    return out


def _learn(cycles, *, bent: int | None, start: ModelParams, noise_deg: float = 0.01,
           **options) -> OnlineIdentification:
    """Feed the cycles (cycle number ``bent`` flown with 20 % larger wing angles, ``noise_deg`` of encoder noise) to a
    fresh estimator, updating after each."""
    noise = np.random.default_rng(11)
    online = OnlineIdentification(c_star=start.c_star, i_star=start.i_star, u_star=0.0, stroke_duration=T_F,
                                  **options)
    for k, (cycle, roll, rate) in enumerate(cycles):
        _, samples = fly_cycle(cycle, roll=roll, roll_rate=rate, c_star=HIDDEN.c_star, i_star=HIDDEN.i_star,
                               down_duration=T_F, sample_rate=RATE, sweep_scale=1.2 if k == bent else 1.0)
        samples["roll"] = samples["roll"] + noise.normal(0.0, noise_deg * DEG, samples["roll"].size)
        online.add(**samples)
        online.update()
    return online


def test_a_cycle_flown_off_its_samples_is_left_out_and_the_estimates_stay_true(cycles):
    online = _learn(cycles, bent=1, start=ModelParams(c_star=1.0, i_star=0.0))
    assert online.rejected == 1, online.note
    assert online.estimates.c_star == pytest.approx(HIDDEN.c_star, rel=0.01), online.note
    assert online.estimates.i_star == pytest.approx(HIDDEN.i_star, abs=0.005), online.note


def test_without_the_outlier_check_the_same_cycle_biases_the_fit(cycles):
    # What the check is for: kept, the odd cycle pulls the estimates off (C* 2 % or I* 0.01 at least).
    online = _learn(cycles, bent=1, start=ModelParams(c_star=1.0, i_star=0.0), outlier_ratio=None)
    assert online.rejected == 0
    off = (abs(online.estimates.c_star / HIDDEN.c_star - 1.0), abs(online.estimates.i_star - HIDDEN.i_star))
    assert off[0] > 0.02 or off[1] > 0.01, (off, online.note)


@pytest.mark.parametrize("noise_deg", [0.01, 0.0])
def test_cycles_flown_as_sampled_are_all_kept_from_a_wrong_start_model(cycles, noise_deg):
    # A wrong start model is absorbed by the fit (every cycle shares C*, I*): nothing stands out, nothing is dropped;
    # without noise the residuals are the integrators' (1e-6 rad or less), whose ratios mean nothing.
    online = _learn(cycles, bent=None, start=ModelParams(c_star=1.0, i_star=0.0), noise_deg=noise_deg)
    assert online.rejected == 0, online.note
    assert online.estimates.c_star == pytest.approx(HIDDEN.c_star, rel=0.01), online.note


@pytest.mark.parametrize("options, match", [(dict(outlier_ratio=0.0), "outlier_ratio"),
                                            (dict(outlier_ratio=float("nan")), "outlier_ratio"),
                                            (dict(outlier_ratio=float("inf")), "outlier_ratio"),
                                            (dict(min_judged=2), "min_judged")])
def test_malformed_outlier_settings_are_refused(options, match):
    with pytest.raises(ValueError, match=match):
        OnlineIdentification(c_star=1.0, i_star=0.0, u_star=0.0, stroke_duration=T_F, **options)
