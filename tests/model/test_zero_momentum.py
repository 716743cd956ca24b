"""Zero-momentum solve: batch solver against per-point brentq on the adaptive reference, and its invariants."""

import numpy as np
import pytest

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.zero_momentum import RULES, solve_peak_times, solve_peak_times_reference

DEG = np.pi / 180
SWEEPS = np.array([(60, 120), (20, 140), (100, 160), (80, 90), (150, 60), (0, 30), (45, 45)]) * DEG


@pytest.mark.parametrize(
    "rule, params, profile",
    [("mirror", ModelParams(1.0), "triangular"), ("mirror", ModelParams(2.0, 0.3, 1.5), "smooth"),
     ("left_fixed", ModelParams(1.0), "triangular"), ("right_fixed", ModelParams(0.5, 0.1, 3.0), "smooth")],
)
def test_batch_matches_brentq_on_the_adaptive_reference(rule, params, profile):
    sweeps = SWEEPS[[0, 1, 4]]  # both signs of the roll and a near-limit sweep: each reference is a costly brentq
    fast = solve_peak_times(params=params, profile=profile, sweep_right=sweeps[:, 0], sweep_left=sweeps[:, 1],
                            rule=rule, peak_min=0.05)
    assert rule in RULES
    for i, (sr, sl) in enumerate(sweeps):
        ref = solve_peak_times_reference(params=params, profile=profile, sweep_right=sr, sweep_left=sl, rule=rule,
                                         peak_min=0.05)
        assert fast.feasible[i] == ref.feasible
        if ref.feasible:
            assert fast.roll_final[i] == pytest.approx(float(ref.roll_final), abs=1e-4 * DEG)
            assert fast.peak_left[i] == pytest.approx(float(ref.peak_left), abs=1e-5)
            assert 0.05 <= fast.peak_right[i] <= 0.95 and 0.05 <= fast.peak_left[i] <= 0.95
        else:
            assert np.isnan(fast.roll_final[i]) and np.isnan(fast.peak_right[i])


def test_solution_arrests_the_roll_rate_when_resimulated():
    params = ModelParams(1.0)
    sol = solve_peak_times(params=params, profile="triangular", sweep_right=SWEEPS[:, 0], sweep_left=SWEEPS[:, 1])
    assert sol.feasible.sum() >= 4
    for i in np.flatnonzero(sol.feasible):
        tr = simulate(params=params, profile="triangular", sweep_right=SWEEPS[i, 0], sweep_left=SWEEPS[i, 1],
                      peak_right=sol.peak_right[i], peak_left=sol.peak_left[i], n_eval=2)
        assert abs(tr.roll_rate_final) < 1e-5
        assert tr.roll_final == pytest.approx(sol.roll_final[i], abs=1e-4 * DEG)
        assert sol.peak_right[i] == pytest.approx(1 - sol.peak_left[i], abs=1e-15)  # mirror rule


def test_symmetric_sweeps_need_symmetric_peaks_and_give_zero_roll():
    sol = solve_peak_times(params=ModelParams(0.7, 0.2, 1.0), profile="smooth", sweep_right=[0.3, 2.5],
                           sweep_left=[0.3, 2.5])
    assert sol.feasible.all()
    np.testing.assert_allclose(sol.peak_left, 0.5, atol=1e-8)
    np.testing.assert_allclose(sol.roll_final, 0.0, atol=1e-9)


def test_sign_follows_the_larger_sweep_and_flips_with_the_wings():
    grid = np.deg2rad(np.arange(0, 161, 20.0))
    sr, sl = np.meshgrid(grid, grid, indexing="ij")
    a = solve_peak_times(params=ModelParams(1.0), profile="triangular", sweep_right=sr, sweep_left=sl)
    b = solve_peak_times(params=ModelParams(1.0), profile="triangular", sweep_right=sl, sweep_left=sr)
    np.testing.assert_array_equal(a.feasible, b.feasible)
    np.testing.assert_allclose(a.roll_final, -b.roll_final, atol=1e-12)
    assert np.all(a.roll_final[a.feasible & (sl > sr)] > 0)
    assert np.all(a.roll_final[a.feasible & (sl < sr)] < 0)


def test_tighter_peak_limits_never_add_feasible_points():
    grid = np.deg2rad(np.arange(0, 161, 20.0))
    sr, sl = np.meshgrid(grid, grid, indexing="ij")
    free = solve_peak_times(params=ModelParams(1.0), profile="triangular", sweep_right=sr, sweep_left=sl)
    bound = solve_peak_times(params=ModelParams(1.0), profile="triangular", sweep_right=sr, sweep_left=sl,
                             peak_min=0.15)
    assert np.all(free.feasible[bound.feasible]) and bound.feasible.sum() < free.feasible.sum()


def test_bad_input_rejected():
    with pytest.raises(ValueError, match="rule"):
        solve_peak_times(params=ModelParams(1.0), profile="smooth", sweep_right=1, sweep_left=1, rule="equal")
    with pytest.raises(ValueError, match="peak_min"):
        solve_peak_times(params=ModelParams(1.0), profile="smooth", sweep_right=1, sweep_left=1, peak_min=0.5)
    with pytest.raises(ValueError, match="sweep"):
        solve_peak_times(params=ModelParams(1.0), profile="smooth", sweep_right=-1, sweep_left=1)
