"""Closed-form wing torque against the paper's stripe quadrature and an adaptive quadrature (scipy.quad)."""

import numpy as np
import pytest
from scipy.integrate import quad

from rollflap_ros.model.aero import wing_torque, wing_torque_quadrature


def _quad(w, u):
    """Adaptive quadrature of the original integrand 4 sin α_e (ξU² + ξ³w²), an independent third method."""
    def integrand(xi):
        speed = np.hypot(u, xi * w)
        return 0.0 if speed == 0 else 4.0 * xi * abs(w) / speed * (xi * u**2 + xi**3 * w**2)
    return -np.sign(w) * quad(integrand, 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200)[0]


CASES = [(1.0, 0.0), (-3.0, 0.0), (1.0, 1.0), (-2.0, 3.0), (0.3, 5.0), (7.0, 0.01), (1e-4, 1.0), (-1e-8, 2.0),
         (0.099, 1.0), (0.101, 1.0), (5.0, 1e-7), (0.0, 1.0)]


@pytest.mark.parametrize("w, u", CASES)
def test_closed_form_matches_adaptive_quadrature(w, u):
    assert wing_torque(w=w, u=u) == pytest.approx(_quad(w, u), rel=1e-11, abs=1e-300)


def test_closed_form_matches_stripe_method_with_second_order_convergence():
    w = np.array([-2.0, -0.4, 0.05, 1.0, 3.0])[:, None]
    u = np.array([0.0, 0.5, 2.0, 5.0])[None, :]
    exact = wing_torque(w=w, u=u)
    err = [np.abs(wing_torque_quadrature(w=w, u=u, n_stripes=n) - exact).max() for n in (100, 200)]
    assert err[1] < 1e-4 * np.abs(exact).max()
    assert err[0] / err[1] == pytest.approx(4.0, rel=0.05)  # midpoint rule: error ∝ 1/n²


def test_u_zero_is_minus_w_abs_w_and_limit_u_to_zero_is_continuous():
    w = np.linspace(-4, 4, 17)
    np.testing.assert_array_equal(wing_torque(w=w, u=0.0), -w * np.abs(w))
    np.testing.assert_allclose(wing_torque(w=w, u=1e-9), -w * np.abs(w), rtol=1e-12, atol=1e-15)


def test_small_w_limit_is_linear_damping():
    # |w| << U: √(U² + ξ²w²) ≈ U so τ* ≈ −(4/3) U w, independent of the closed form's cancellation.
    u = 2.0
    w = np.array([1e-12, 1e-9, -1e-6])
    np.testing.assert_allclose(wing_torque(w=w, u=u), -4.0 / 3.0 * u * w, rtol=1e-10)


def test_homogeneous_of_degree_two():
    w, u = np.array([-1.5, 0.2, 2.5]), 1.3
    np.testing.assert_allclose(wing_torque(w=7 * w, u=7 * u), 49 * wing_torque(w=w, u=u), rtol=1e-13)


def test_broadcasts_and_rejects_negative_u():
    assert wing_torque(w=np.ones((3, 1)), u=np.ones(4)).shape == (3, 4)
    with pytest.raises(ValueError, match="u must"):
        wing_torque(w=1.0, u=-1.0)
    with pytest.raises(ValueError, match="n_stripes"):
        wing_torque_quadrature(w=1.0, u=1.0, n_stripes=0)


def test_the_small_ratio_series_uses_the_binomial_coefficients_of_one_half():
    from scipy.special import binom

    from rollflap_ros.model import aero

    assert np.allclose(aero._BINOM_HALF, binom(0.5, aero._SERIES_K), rtol=1e-15, atol=0.0)
    # and the series meets the closed form where the torque switches between them (|w|/u = _SERIES_RATIO)
    u = 2.0
    for w in (aero._SERIES_RATIO * u * (1 - 1e-9), aero._SERIES_RATIO * u * (1 + 1e-9)):
        assert wing_torque(w=w, u=u) == pytest.approx(_quad(w, u), rel=1e-11)
