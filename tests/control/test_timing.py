"""rollflap_ros.control.timing: the lead a cycle is planned with, the rig's start delay, and a rate from roll."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rollflap_ros.control.timing import (CYCLE_MARGIN, FIRST_LEAD, LEAD_MARGIN, MAX_LEAD, MAX_START_DELAY, MIN_LEAD,
                                         CycleTiming, slope_rate)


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


def test_the_slope_rate_of_a_line_is_its_slope_and_nan_samples_are_left_out():
    t = np.linspace(0.0, 0.05, 26)
    roll = 0.3 - 0.7 * t
    roll[5] = math.nan
    assert slope_rate(t=t, roll=roll, at=0.05, window=0.02) == pytest.approx(-0.7, rel=1e-9)
    assert slope_rate(t=t, roll=roll, at=0.05, window=0.003) is None  # 2 samples
    assert slope_rate(t=np.full(5, 0.05), roll=np.zeros(5), at=0.05, window=0.02) is None  # no time spread
    assert slope_rate(t=np.array([]), roll=np.array([]), at=0.0, window=0.02) is None
