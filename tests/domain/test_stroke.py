"""Stroke: both wings in physical time, consistent with the stroke-normalised kinematics."""
from __future__ import annotations

import numpy as np
import pytest

from rollflap_ros.domain.stroke import Stroke


def test_the_wings_go_from_rest_at_zero_to_rest_at_their_sweeps_and_rates_are_derivatives():
    stroke = Stroke(profile="smooth", sweep_right=1.2, sweep_left=0.7, peak_right=0.3, peak_left=0.8, duration=0.2)
    t = np.linspace(0.0, 0.2, 20001)
    q_r, q_l, qd_r, qd_l = stroke.wings(t=t)
    assert (q_r[0], q_l[0], q_r[-1], q_l[-1]) == pytest.approx((0.0, 0.0, 1.2, 0.7))
    assert (qd_r[0], qd_l[0], qd_r[-1], qd_l[-1]) == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-9)
    # Rates [rad/s] integrate back to the angles (trapezoid rule as an independent check).
    assert np.trapezoid(qd_r, t) == pytest.approx(1.2, rel=1e-6)
    assert np.trapezoid(qd_l, t) == pytest.approx(0.7, rel=1e-6)
    assert qd_r.max() == pytest.approx(2 * 1.2 / 0.2, rel=1e-6)  # peak 2Δφ/t_f at p


def test_kinks_are_the_peak_times_in_seconds_and_ends_are_not_kinks():
    stroke = Stroke(profile="triangular", sweep_right=1.0, sweep_left=1.0, peak_right=0.25, peak_left=1.0,
                    duration=0.1)
    assert stroke.kinks == pytest.approx((0.025,))


@pytest.mark.parametrize("field, value", [("sweep_right", -0.1), ("peak_left", 1.5), ("duration", 0.0),
                                          ("duration", float("nan")), ("profile", "square")])
def test_bad_strokes_are_rejected_naming_the_field(field, value):
    kwargs = dict(profile="triangular", sweep_right=1.0, sweep_left=1.0, peak_right=0.5, peak_left=0.5,
                  duration=0.1)
    kwargs[field] = value
    with pytest.raises(ValueError, match=field if field != "profile" else "profile"):
        Stroke(**kwargs)
