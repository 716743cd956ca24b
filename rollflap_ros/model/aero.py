"""Quasi-steady blade-element roll torque of one wing, dimensionless (docs/model.md, paper eq. 7).

τ* = −sign(w) ∫₀¹ 4 sin α_e (ξ U² + ξ³ w²) dξ with sin α_e = ξ|w| / √(U² + ξ² w²), which simplifies to
τ* = −sign(w) ∫₀¹ 4 ξ² |w| √(U² + ξ² w²) dξ. ``w`` is the wing's total roll rate (body + flapping) and ``u`` the
forward-speed rate V∞/s̄, both in the same time unit: 1/τ with τ = t/t_f (then u = U), or 1/s. The torque is
homogeneous of degree 2, τ*(k w, k u) = k² τ*(w, u): with rates in 1/s, C*·τ* is the roll acceleration in rad/s²
that C*·τ* with rates in 1/τ gives in rad/τ².
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rollflap_ros.base import checks

# Below this |w|/u the closed form cancels catastrophically (it subtracts two O(u³|w|) terms); its Taylor series
# in (|w|/u)² is used instead. 12 terms leave a truncation error below 1e-25 relative there.
_SERIES_RATIO = 0.1
_SERIES_K = np.arange(12)
# The binomial coefficients C(1/2, k) = prod_{j<k} (1/2 - j)/(j + 1), from their definition (scipy.special's binom
# would cost every node half a second of import for these twelve numbers).
_BINOM_HALF = np.cumprod(np.concatenate(([1.0], (0.5 - _SERIES_K[:-1]) / (_SERIES_K[:-1] + 1.0))))
_SERIES_COEF = 4.0 * _BINOM_HALF / (2 * _SERIES_K + 3)
_SERIES_COEF_HIGH_FIRST = tuple(float(c) for c in _SERIES_COEF[::-1])


def _validate_u(u: np.ndarray) -> None:
    # Integrators call this every stage with a scalar u, hence the cheap scalar path.
    if u.ndim == 0 and 0.0 <= float(u) < np.inf:
        return
    if not np.all(np.isfinite(u)) or np.any(u < 0.0):
        checks.fail("u", "finite and >= 0", u)


def _magnitude(a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """∫₀¹ 4 ξ² a √(u² + ξ² a²) dξ for a = |w| >= 0, u >= 0, by the stable form of each regime."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s = u / a  # inf where a == 0
        # Closed form written in s = u/a: (a²/2)[(2 + s²)√(1 + s²) − s⁴ asinh(1/s)]; exact a² at s = 0.
        tail = np.where(s > 1e-100, s**4 * np.arcsinh(1.0 / s), 0.0)
        closed = 0.5 * a * a * ((2.0 + s * s) * np.sqrt(1.0 + s * s) - tail)
        r2 = np.where(a < _SERIES_RATIO * u, (a / u) ** 2, 0.0)
        series = a * u * np.polynomial.polynomial.polyval(r2, _SERIES_COEF)
    return np.where(a < _SERIES_RATIO * u, series, closed)


def wing_torque(*, w: ArrayLike, u: ArrayLike) -> np.ndarray:
    """Dimensionless aerodynamic roll torque of one wing, closed form.

    Parameters
    ----------
    w : array_like
        Total roll rate of the wing (body roll rate + flapping rate about +x), in 1/τ or 1/s. Positive = rotating
        about +x.
    u : array_like
        Forward-speed rate V∞/s̄ in the same unit as ``w`` (U in 1/τ). Must be >= 0. Broadcasts with ``w``.

    Returns
    -------
    numpy.ndarray
        τ* in the square of that unit; its sign opposes ``w`` (aerodynamic damping). At u = 0 it is −w|w|.
    """
    w = np.asarray(w, dtype=float)
    u = np.asarray(u, dtype=float)
    _validate_u(u)
    if u.ndim == 0 and u == 0.0:
        return -w * np.abs(w)
    return -np.sign(w) * _magnitude(np.abs(w), u)


def wing_torque_scalar(*, w: float, u: float) -> float:
    """:func:`wing_torque` for one float ``w`` and one float ``u`` >= 0 (``u`` not checked), in plain floats.

    The same regimes, constants and series as the array form; for callers that step one state at a time (the rig
    simulator, ~1000 steps per simulated second), where numpy's per-call overhead on 0-d arrays would be most of the
    cost. tests/sim/test_rig.py checks it against :func:`wing_torque` to 1e-15.

    Returns
    -------
    float
        τ* in the square of the rate unit, opposing ``w``; -0.0 at w = 0, NaN for NaN.
    """
    if u == 0.0:
        return -w * abs(w)
    a = abs(w)
    if a < _SERIES_RATIO * u:
        r2 = (a / u) ** 2
        poly = 0.0
        for c in _SERIES_COEF_HIGH_FIRST:  # Horner, as numpy's polyval
            poly = poly * r2 + c
        magnitude = a * u * poly
    else:
        s = u / a
        tail = s**4 * math.asinh(1.0 / s) if s > 1e-100 else 0.0
        magnitude = 0.5 * a * a * ((2.0 + s * s) * math.sqrt(1.0 + s * s) - tail)
    if w > 0.0:
        return -magnitude
    if w < 0.0:
        return magnitude
    return -0.0 * w  # -0.0 at w = 0 (numpy: -sign(0)·0), NaN for NaN


def wing_torque_quadrature(*, w: ArrayLike, u: ArrayLike, n_stripes: int = 200) -> np.ndarray:
    """Dimensionless roll torque of one wing by the paper's blade-element stripes (the reference method).

    Sums the original integrand 4 sin α_e (ξ U² + ξ³ w²) over ``n_stripes`` midpoint stripes of the unit wing.

    Parameters
    ----------
    w, u : array_like
        As in :func:`wing_torque`.
    n_stripes : int
        Number of equal-width stripes, >= 1. The midpoint error falls as 1/n_stripes².

    Returns
    -------
    numpy.ndarray
        τ*, same shape and sign convention as :func:`wing_torque`.
    """
    checks.integer("n_stripes", n_stripes, minimum=1)
    w = np.asarray(w, dtype=float)
    u = np.asarray(u, dtype=float)
    _validate_u(u)
    xi = (np.arange(n_stripes) + 0.5) / n_stripes
    wb, ub = np.broadcast_arrays(w, u)
    a = np.abs(wb)[..., None]
    ub = ub[..., None]
    speed = np.sqrt(ub**2 + (xi * a) ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        sin_alpha = np.where(speed > 0.0, xi * a / speed, 0.0)
    integrand = 4.0 * sin_alpha * (xi * ub**2 + xi**3 * a**2)
    return -np.sign(wb) * integrand.mean(axis=-1)
