"""Roll dynamics: the adaptive reference, the fast batch RK4, and the identities and limits of docs/model.md."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rollflap_ros.model.aero import wing_torque
from rollflap_ros.model.dynamics import final_state, simulate
from rollflap_ros.model.kinematics import PROFILES, wing_motion
from rollflap_ros.model.params import ModelParams

DEG = np.pi / 180
PARAMS = [ModelParams(1.0), ModelParams(10.0, 0.5, 2.0), ModelParams(0.1, 0.2, 5.0)]


def _strokes(seed, n):
    rng = np.random.default_rng(seed)
    sr, sl = rng.uniform(0, 160 * DEG, (2, n))
    pr, pl = rng.uniform(0, 1, (2, n))
    pr[:3], pl[:3] = [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]  # the degenerate corners
    pr[3:5], pl[5:7] = 1 - np.array([1e-4, 3e-3]), np.array([2e-4, 2e-2])  # tiny branches
    return sr, sl, pr, pl


def _paper_form(params, profile, sr, sl, pr, pl):
    """Eq. 6 of the paper as written, state (ψ, ψ'), wing accelerations on the right-hand side: a second method."""
    def rhs(t, y):
        _, rate_r, acc_r = wing_motion(profile=profile, sweep=sr, peak=pr, tau=t)
        _, rate_l, acc_l = wing_motion(profile=profile, sweep=sl, peak=pl, tau=t)
        torque = wing_torque(w=y[1] + rate_r, u=params.u_star) + wing_torque(w=y[1] - rate_l, u=params.u_star)
        # body-frame flapping accelerations: φ_r'' = +q_r'', φ_l'' = −q_l''
        return [y[1], (params.c_star * torque - params.i_star * (acc_r - acc_l)) / (1 + 2 * params.i_star)]

    knots = np.unique([0.0, pr, pl, 1.0])
    y = [0.0, 0.0]
    for lo, hi in zip(knots[:-1], knots[1:]):
        y = solve_ivp(rhs, (lo, hi), y, method="DOP853", rtol=1e-11, atol=1e-13).y[:, -1]
    return y[0]


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("params", PARAMS)
def test_reference_matches_the_paper_form_of_the_equation(profile, params):
    # Interior peaks only: the paper form needs finite wing accelerations.
    for sr, sl, pr, pl in [(40 * DEG, 130 * DEG, 0.3, 0.6), (150 * DEG, 20 * DEG, 0.8, 0.15)]:
        ref = simulate(params=params, profile=profile, sweep_right=sr, sweep_left=sl, peak_right=pr, peak_left=pl)
        assert ref.roll_final == pytest.approx(_paper_form(params, profile, sr, sl, pr, pl), abs=1e-8)


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("params", PARAMS)
def test_fast_batch_integrator_matches_adaptive_reference(profile, params):
    sr, sl, pr, pl = _strokes(7, 10)
    roll, rate = final_state(params=params, profile=profile, sweep_right=sr, sweep_left=sl,
                             peak_right=pr, peak_left=pl)
    ref = [simulate(params=params, profile=profile, sweep_right=a, sweep_left=b, peak_right=c, peak_left=d, n_eval=2)
           for a, b, c, d in zip(sr, sl, pr, pl)]
    assert np.abs(roll - [t.roll_final for t in ref]).max() <= 1e-4 * DEG
    assert np.abs(rate - [t.roll_rate_final for t in ref]).max() <= 1e-4


def test_fast_integrator_is_fourth_order():
    params = ModelParams(1.0, 0.3, 1.0)
    args = dict(params=params, profile="smooth", sweep_right=70 * DEG, sweep_left=140 * DEG,
                peak_right=0.62, peak_left=0.21)
    exact = simulate(**args, n_eval=2).roll_final
    e1, e2 = (abs(final_state(**args, n_steps=n)[0] - exact) for n in (32, 64))
    assert 3.5 < np.log2(e1 / e2) < 5.5


@pytest.mark.parametrize("params", PARAMS)
@pytest.mark.parametrize("profile", PROFILES)
def test_symmetric_stroke_gives_zero_roll(params, profile):
    tr = simulate(params=params, profile=profile, sweep_right=1.9, sweep_left=1.9, peak_right=0.37,
                  peak_left=0.37)
    assert np.abs(tr.roll).max() < 1e-12 and np.abs(tr.roll_rate).max() < 1e-12
    roll, rate = final_state(params=params, profile=profile, sweep_right=[0.5, 2.7], sweep_left=[0.5, 2.7],
                             peak_right=[0.0, 0.9], peak_left=[0.0, 0.9])
    assert np.abs(roll).max() < 1e-12 and np.abs(rate).max() < 1e-12


@pytest.mark.parametrize("params", PARAMS)
def test_swapping_the_wings_flips_the_sign(params):
    sr, sl, pr, pl = _strokes(3, 10)
    a = final_state(params=params, profile="smooth", sweep_right=sr, sweep_left=sl, peak_right=pr, peak_left=pl)
    b = final_state(params=params, profile="smooth", sweep_right=sl, sweep_left=sr, peak_right=pl, peak_left=pr)
    np.testing.assert_allclose(a[0], -b[0], atol=1e-13)
    np.testing.assert_allclose(a[1], -b[1], atol=1e-13)
    t = simulate(params=params, profile="triangular", sweep_right=0.4, sweep_left=2.0, peak_right=0.7, peak_left=0.2)
    s = simulate(params=params, profile="triangular", sweep_right=2.0, sweep_left=0.4, peak_right=0.2, peak_left=0.7)
    np.testing.assert_allclose(t.roll, -s.roll, atol=1e-12)


@pytest.mark.parametrize("i_star", [0.0, 0.4])
@pytest.mark.parametrize("k", [0.5, 3.0])
def test_u_zero_scaling_law(i_star, k):
    """ψ(C*, kΔφ) = k ψ(kC*, Δφ) at U = 0: the result depends on C* only through C*·Δφ."""
    args = dict(profile="triangular", peak_right=0.65, peak_left=0.3)
    sr, sl = 30 * DEG, 50 * DEG
    big = simulate(params=ModelParams(1.0, i_star), sweep_right=k * sr, sweep_left=k * sl, **args)
    small = simulate(params=ModelParams(k, i_star), sweep_right=sr, sweep_left=sl, **args)
    assert big.roll_final == pytest.approx(k * small.roll_final, rel=1e-9)
    assert big.roll_rate_final == pytest.approx(k * small.roll_rate_final, rel=1e-8, abs=1e-12)
    # ... and breaks once U > 0, so the test above can tell.
    big_u = simulate(params=ModelParams(1.0, i_star, 2.0), sweep_right=k * sr, sweep_left=k * sl, **args)
    small_u = simulate(params=ModelParams(k, i_star, 2.0), sweep_right=sr, sweep_left=sl, **args)
    assert abs(big_u.roll_final - k * small_u.roll_final) > 1e-4


def test_large_c_star_limit_is_half_the_sweep_difference():
    sr, sl = 40 * DEG, 130 * DEG
    limit = (sl - sr) / 2
    errors = [abs(simulate(params=ModelParams(c), profile="triangular", sweep_right=sr, sweep_left=sl,
                           peak_right=0.3, peak_left=0.6, method="Radau", rtol=1e-8, atol=1e-10).roll_final - limit)
              for c in (3.0, 30.0, 300.0)]
    assert errors[0] > 3 * errors[1] > 9 * errors[2]
    assert errors[2] < 2e-3


@pytest.mark.parametrize("params", PARAMS)
def test_more_left_sweep_rolls_positive(params):
    sr = np.linspace(0, 150, 6) * DEG
    roll, _ = final_state(params=params, profile="triangular", sweep_right=sr, sweep_left=sr + 10 * DEG,
                          peak_right=0.5, peak_left=0.5)
    assert np.all(roll > 0)


def test_bad_input_rejected():
    ok = dict(params=ModelParams(1.0), profile="triangular", sweep_right=1.0, sweep_left=1.0, peak_right=0.5,
              peak_left=0.5)
    for key, bad in [("sweep_left", -0.1), ("peak_right", 1.5), ("peak_left", np.nan), ("profile", "square")]:
        with pytest.raises(ValueError, match=key.split("_")[0]):
            final_state(**{**ok, key: bad})
        with pytest.raises(ValueError, match=key.split("_")[0]):
            simulate(**{**ok, key: bad})
    with pytest.raises(ValueError, match="n_steps"):
        final_state(**ok, n_steps=2)
