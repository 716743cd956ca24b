"""Zero-momentum solve: the peak times that arrest the body's roll rate at the end of the down-stroke.

With two peak times and one condition (ψ'(1) = 0) there is a one-parameter family; a *rule* ties both peak times
to one free fraction x ∈ [peak_min, 1 − peak_min]:

- ``mirror`` (default, the paper's): p_L = x, p_r = 1 − x.
- ``left_fixed``: p_L = 1/2, p_r = x (the left wing keeps a symmetric stroke, the right one shapes the roll).
- ``right_fixed``: p_r = 1/2, p_L = x.

Root choice: ψ'(1) is sampled at ``n_scan`` equally spaced x (both ends included); among the intervals where it
changes sign (or a sample where it vanishes), the one whose centre is nearest x = 1/2 is taken (ties: the smaller x),
i.e. the least extreme peak times. That choice is symmetric under swapping the wings for the mirror rule. No sign
change means infeasible. ψ'(1) was monotonic in x in every case we sampled, so the scan rarely matters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq
from scipy.optimize.elementwise import find_root

from rollflap_ros.base import checks

from .dynamics import DEFAULT_N_STEPS, final_state, simulate
from .kinematics import validate_profile
from .params import ModelParams

RULES = ("mirror", "left_fixed", "right_fixed")
DEFAULT_N_SCAN = 5
# Root tolerance on x: with |dψ(1)/dx| of order 1 rad it keeps the root's share of the ψ error below 1e-7 rad.
_X_TOL = 1e-9


def validate_rule(rule: str) -> str:
    """Return ``rule`` if known, else raise ValueError listing :data:`RULES`."""
    if rule not in RULES:
        checks.fail("rule", f"one of {RULES}", rule)
    return rule


def peaks_from_rule(*, rule: str, x: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Map the rule's free fraction x ∈ [0, 1] to (peak_right, peak_left), fractions of the stroke."""
    validate_rule(rule)
    x = np.asarray(x, dtype=float)
    half = np.where(np.isnan(x), np.nan, 0.5)  # no solution means no peak time for either wing
    if rule == "mirror":
        return 1.0 - x, x
    if rule == "left_fixed":
        return x, half
    return half, x


def _validate_peak_min(peak_min: float) -> None:
    if not (0.0 <= peak_min < 0.5):
        checks.fail("peak_min", "in [0, 0.5)", peak_min)


@dataclass(frozen=True)
class ZeroMomentumSolution:
    """Zero-momentum peak times for an array of sweep pairs (all arrays share the sweeps' broadcast shape).

    Attributes
    ----------
    feasible : numpy.ndarray of bool
        True where some peak times in the allowed range give ψ'(1) = 0.
    peak_right, peak_left : numpy.ndarray
        Peak times p_r, p_L as fractions of the stroke; NaN where infeasible.
    roll_final : numpy.ndarray
        ψ(1) in rad at those peak times; NaN where infeasible.
    roll_rate_final : numpy.ndarray
        Residual dψ/dτ(1) in rad per unit τ at those peak times (≈ 0); NaN where infeasible.
    rule, profile : str
        The rule and kinematic family used.
    """

    feasible: np.ndarray
    peak_right: np.ndarray
    peak_left: np.ndarray
    roll_final: np.ndarray
    roll_rate_final: np.ndarray
    rule: str
    profile: str


def _choose_bracket(x_scan: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bracket [lo, hi] per point (last axis of g is the scan) by the module's root choice, and a feasible mask."""
    sign_change = np.signbit(g[..., :-1]) != np.signbit(g[..., 1:])
    zero = g == 0.0
    # A sample that is exactly zero is its own (degenerate) bracket.
    lo = np.concatenate([x_scan[:-1], x_scan])
    hi = np.concatenate([x_scan[1:], x_scan])
    candidate = np.concatenate([sign_change & ~zero[..., :-1] & ~zero[..., 1:], zero], axis=-1)
    distance = np.abs(0.5 * (lo + hi) - 0.5) + 1e-12 * lo  # the tiny term breaks ties towards the smaller x
    score = np.where(candidate, distance, np.inf)
    best = np.argmin(score, axis=-1)
    feasible = np.isfinite(np.take_along_axis(score, best[..., None], axis=-1)[..., 0])
    return lo[best], hi[best], feasible


def solve_peak_times(
    *,
    params: ModelParams,
    profile: str,
    sweep_right: ArrayLike,
    sweep_left: ArrayLike,
    rule: str = "mirror",
    peak_min: float = 0.0,
    n_steps: int = DEFAULT_N_STEPS,
    n_scan: int = DEFAULT_N_SCAN,
) -> ZeroMomentumSolution:
    """Peak times with ψ'(1) = 0 for many sweep pairs at once (fast: batch RK4 and a vectorised bracketing solver).

    Parameters
    ----------
    params : ModelParams
        C*, I*, U.
    profile : str
        Kinematic family, one of ``kinematics.PROFILES``.
    sweep_right, sweep_left : array_like
        Sweeps Δφ_r, Δφ_L in rad, >= 0; broadcast together.
    rule : str
        One of :data:`RULES` (see the module docstring).
    peak_min : float
        Peak times are kept in [peak_min, 1 − peak_min]; 0 <= peak_min < 0.5.
    n_steps : int
        RK4 steps per stroke, see :func:`.dynamics.final_state`.
    n_scan : int
        Number of samples of the free fraction used to bracket the root (>= 2).

    Returns
    -------
    ZeroMomentumSolution
    """
    validate_profile(profile)
    validate_rule(rule)
    _validate_peak_min(peak_min)
    checks.integer("n_scan", n_scan, minimum=2)
    sweep_r, sweep_l = np.broadcast_arrays(np.asarray(sweep_right, dtype=float), np.asarray(sweep_left, dtype=float))
    shape = sweep_r.shape
    sweep_r, sweep_l = sweep_r.ravel(), sweep_l.ravel()

    def rate(x: np.ndarray, s_r: np.ndarray, s_l: np.ndarray) -> np.ndarray:
        p_r, p_l = peaks_from_rule(rule=rule, x=x)
        return final_state(
            params=params, profile=profile, sweep_right=s_r, sweep_left=s_l, peak_right=p_r, peak_left=p_l,
            n_steps=n_steps,
        )[1]

    x_scan = np.linspace(peak_min, 1.0 - peak_min, n_scan)
    g = rate(x_scan[None, :], sweep_r[:, None], sweep_l[:, None])
    lo, hi, feasible = _choose_bracket(x_scan, g)
    x_root = np.full(sweep_r.size, np.nan)
    degenerate = feasible & (lo == hi)
    x_root[degenerate] = lo[degenerate]
    open_ = feasible & ~degenerate
    if open_.any():
        res = find_root(
            rate, (lo[open_], hi[open_]), args=(sweep_r[open_], sweep_l[open_]),
            tolerances={"xatol": _X_TOL, "xrtol": 0.0, "fatol": 0.0, "frtol": 0.0},
        )
        x_root[open_] = res.x
    peak_r, peak_l = peaks_from_rule(rule=rule, x=x_root)
    roll = np.full(sweep_r.size, np.nan)
    residual = np.full(sweep_r.size, np.nan)
    if feasible.any():
        roll[feasible], residual[feasible] = final_state(
            params=params, profile=profile, sweep_right=sweep_r[feasible], sweep_left=sweep_l[feasible],
            peak_right=peak_r[feasible], peak_left=peak_l[feasible], n_steps=n_steps,
        )
    return ZeroMomentumSolution(
        feasible=feasible.reshape(shape),
        peak_right=peak_r.reshape(shape),
        peak_left=peak_l.reshape(shape),
        roll_final=roll.reshape(shape),
        roll_rate_final=residual.reshape(shape),
        rule=rule,
        profile=profile,
    )


def solve_peak_times_reference(
    *,
    params: ModelParams,
    profile: str,
    sweep_right: float,
    sweep_left: float,
    rule: str = "mirror",
    peak_min: float = 0.0,
    n_scan: int = DEFAULT_N_SCAN,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> ZeroMomentumSolution:
    """The straightforward method for one sweep pair: adaptive :func:`.dynamics.simulate` inside ``brentq``.

    Same rule, scan and root choice as :func:`solve_peak_times`; slow, used as the reference in tests and bench.
    Parameters as in :func:`solve_peak_times`, plus the solver tolerances ``rtol``, ``atol``.
    """
    validate_rule(rule)
    _validate_peak_min(peak_min)

    def run(x: float):
        p_r, p_l = peaks_from_rule(rule=rule, x=x)
        return simulate(
            params=params, profile=profile, sweep_right=sweep_right, sweep_left=sweep_left,
            peak_right=float(p_r), peak_left=float(p_l), n_eval=2, rtol=rtol, atol=atol,
        )

    x_scan = np.linspace(peak_min, 1.0 - peak_min, n_scan)
    g = np.array([run(x).roll_rate_final for x in x_scan])
    lo, hi, feasible = _choose_bracket(x_scan, g)
    nan = np.array(np.nan)
    if not feasible:
        return ZeroMomentumSolution(np.array(False), nan, nan, nan, nan, rule, profile)
    x_root = float(lo) if lo == hi else brentq(
        lambda x: run(x).roll_rate_final, float(lo), float(hi), xtol=_X_TOL, rtol=4 * np.finfo(float).eps
    )
    traj = run(x_root)
    peak_r, peak_l = peaks_from_rule(rule=rule, x=x_root)
    return ZeroMomentumSolution(
        np.array(True), peak_r, peak_l, np.array(traj.roll_final), np.array(traj.roll_rate_final), rule, profile
    )
