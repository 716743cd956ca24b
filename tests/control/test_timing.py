"""rollflap_ros.control.timing: the lead a cycle is planned with, the rig's start delay, and a rate from roll."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rollflap_ros.control.timing import (CYCLE_MARGIN, FIRST_LEAD, LEAD_MARGIN, MAX_LEAD, MAX_START_DELAY, MIN_LEAD,
                                         LINE_SAMPLES, CycleTiming, roll_line)


def test_a_plan_makes_its_start_only_within_its_lead_less_the_start_delay_and_sets_the_next_lead():
    timing = CycleTiming(start_delay=0.1)
    assert timing.lead == FIRST_LEAD
    assert timing.publish_time(measured_at=5.0, lead=2.0) == pytest.approx(6.9)
    assert timing.planned(took=1.9, lead=2.0)
    assert timing.lead == pytest.approx(LEAD_MARGIN * 1.9 + 0.1)
    assert not timing.planned(took=1.95, lead=2.0)  # past 2.0 - 0.1
    assert timing.planned(took=0.0, lead=2.0) and timing.lead == MIN_LEAD
    assert not timing.planned(took=100.0, lead=2.0) and timing.lead == MAX_LEAD


def test_the_start_delay_is_the_first_wing_motion_after_the_publication():
    t = np.arange(0.0, 1.0, 0.002)
    right = np.where(t >= 0.3, t - 0.3, 0.0)  # starts at 0.3 s, is past 1e-3 rad from 0.302 s on
    left = np.zeros_like(t)
    right[t < 0.1] = 0.5  # the last cycle's wings, before the publication: not this stroke
    timing = CycleTiming()
    begin = timing.flown(published=0.2, t=t, wing_right=right, wing_left=left)
    first = t[np.flatnonzero((t >= 0.2) & (right > 1e-3))[0]]
    assert timing.start_delay == pytest.approx(first - 0.2) and begin == pytest.approx(first - CYCLE_MARGIN)
    # Wings that never moved: the delay stays, the window starts at the publication.
    assert timing.flown(published=0.2, t=t, wing_right=left, wing_left=left) == 0.2
    assert timing.start_delay == pytest.approx(first - 0.2)
    # A rig that waits for something else: at most MAX_START_DELAY.
    late = np.where(t >= 0.9, 0.1, 0.0)
    timing = CycleTiming()
    timing.flown(published=-5.0, t=t, wing_right=late, wing_left=left)
    assert timing.start_delay == MAX_START_DELAY


def test_a_roll_line_through_a_line_is_that_line_and_nan_samples_are_left_out():
    t = np.linspace(0.0, 0.05, 26)
    roll = 0.3 - 0.7 * t
    roll[5] = math.nan
    line = roll_line(t=t, roll=roll, at=0.05, window=0.02)
    assert line.rate == pytest.approx(-0.7, rel=1e-9) and line.roll == pytest.approx(0.3 - 0.7 * 0.05, abs=1e-12)
    assert line.roll_stderr < 1e-12
    few = (LINE_SAMPLES - 1) * 0.002 - 1e-9  # one sample short
    assert roll_line(t=t, roll=roll, at=0.05, window=few) is None
    assert roll_line(t=np.full(9, 0.05), roll=np.zeros(9), at=0.05, window=0.02) is None  # no time spread
    assert roll_line(t=np.array([]), roll=np.array([]), at=0.0, window=0.02) is None


def test_a_roll_lines_standard_error_is_that_of_the_noise_at_the_lines_end():
    # 25 samples of white noise sigma at 500 Hz on a steady rate: the line's reading at its end has the standard
    # error sigma * sqrt(1/n + mean(t)^2 / sum((t - mean t)^2)) (about 2 sigma / sqrt(n)); checked over 4000 draws
    # against the spread of the readings and the newest sample's own error.
    rng = np.random.default_rng(7)
    sigma, n = 5e-4, 25
    t = np.arange(n) * 0.002
    at = t[-1]
    truth = 1.0 + 0.01 * t
    draws = [roll_line(t=t, roll=truth + rng.normal(0.0, sigma, n), at=at, window=0.05) for _ in range(4000)]
    errors = np.array([d.roll - truth[-1] for d in draws])
    spread = t - t.mean()
    expected = sigma * math.sqrt(1.0 / n + (at - t.mean()) ** 2 / float(spread @ spread))
    assert abs(errors.mean()) < 4 * expected / math.sqrt(len(draws))  # unbiased
    assert errors.std() == pytest.approx(expected, rel=0.05)
    assert np.mean([d.roll_stderr for d in draws]) == pytest.approx(expected, rel=0.05)
    assert errors.std() < 0.5 * sigma  # a better reading than one sample
    assert np.mean([d.rate for d in draws]) == pytest.approx(0.01, abs=0.02)


def test_a_stroke_result_counts_only_with_the_id_in_the_air_and_a_stamp_on_the_rigs_clock():
    from rollflap_ros.control.timing import RESULT_STAMP_MARGIN, result_problem

    ours = dict(command_id=0x40000007, expected_id=0x40000007, published=100.0)
    assert result_problem(stamp=100.8, newest=100.8, **ours) == ""
    assert result_problem(stamp=100.0, newest=100.7, **ours) == ""  # at the publication itself
    assert result_problem(stamp=100.8 + RESULT_STAMP_MARGIN, newest=100.8, **ours) == ""  # states still on their way
    assert "after the newest roll_state" in result_problem(stamp=2e9, newest=100.8, **ours)  # forged
    assert "before its profile was published" in result_problem(stamp=99.9, newest=100.8, **ours)  # an old one
    assert "before" in result_problem(stamp=0.0, newest=100.8, **ours)  # unstamped
    assert "before" in result_problem(stamp=math.nan, newest=100.8, **ours)
    assert "not the stroke in the air" in result_problem(
        command_id=0x40000006, stamp=100.5, expected_id=0x40000007, published=100.0, newest=100.8)
    assert "not the stroke in the air" in result_problem(
        command_id=0x40000007, stamp=100.5, expected_id=None, published=math.nan, newest=100.8)


def test_a_wait_for_a_stamp_lasts_its_silence_timeout_plus_the_rig_time_to_come_at_half_real_time():
    from rollflap_ros.control.timing import RIG_PACE, wait_limit

    assert wait_limit(timeout=2.0, not_before=None, newest=10.0) == 2.0
    assert wait_limit(timeout=2.0, not_before=12.0, newest=None) == 2.0
    assert wait_limit(timeout=2.0, not_before=9.0, newest=10.0) == 2.0  # already there
    assert wait_limit(timeout=2.0, not_before=13.0, newest=10.0) == pytest.approx(2.0 + 3.0 / RIG_PACE)
    assert math.isfinite(wait_limit(timeout=2.0, not_before=2e9 + 0.05, newest=10.0))  # ends, however long
