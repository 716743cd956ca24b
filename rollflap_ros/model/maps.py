"""Feasibility maps: final roll over a grid of sweep pairs (Δφ_r, Δφ_L), the infeasible mask and its boundary."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from rollflap_ros.base import checks

from .kinematics import validate_profile
from .params import ModelParams
from .zero_momentum import DEFAULT_N_SCAN, solve_peak_times, validate_rule

# Sweep pairs solved per call of the batch solver: bounds the work arrays and paces the progress bar.
_CHUNK = 4096
# RK4 steps for maps: 48 keeps ψ(1) within ~1e-4° at C* = 1; the error grows with C*, the steps with √C*.
_MAP_STEPS_AT_C1 = 48


def map_n_steps(params: ModelParams) -> int:
    """RK4 steps per stroke used by :func:`roll_map` by default: 48·√max(1, C*), for ≤ 1e-3° at any C* ≤ 100."""
    return math.ceil(_MAP_STEPS_AT_C1 * math.sqrt(max(1.0, params.c_star)))


@dataclass(frozen=True)
class RollMap:
    """Final roll over a square grid of sweeps.

    Attributes
    ----------
    sweeps : numpy.ndarray
        Grid of sweeps in rad (1-D), the same for both wings.
    roll : numpy.ndarray
        ψ(1) in rad, shape (n, n) indexed [i_right, j_left]; NaN where infeasible.
    feasible : numpy.ndarray of bool
        Where some peak times in range arrest the roll rate.
    peak_right, peak_left : numpy.ndarray
        The zero-momentum peak times (fractions of the stroke); NaN where infeasible.
    params : ModelParams
    profile, rule : str
    peak_min : float
        Peak times were limited to [peak_min, 1 − peak_min].
    """

    sweeps: np.ndarray
    roll: np.ndarray
    feasible: np.ndarray
    peak_right: np.ndarray
    peak_left: np.ndarray
    params: ModelParams
    profile: str
    rule: str
    peak_min: float

    def max_abs_roll(self) -> tuple[float, float, float]:
        """Largest |ψ(1)| in rad and where it is, (|ψ|, Δφ_r, Δφ_L) in rad; NaNs if nothing is feasible."""
        if not self.feasible.any():
            return math.nan, math.nan, math.nan
        i, j = np.unravel_index(np.nanargmax(np.abs(self.roll)), self.roll.shape)
        return float(abs(self.roll[i, j])), float(self.sweeps[i]), float(self.sweeps[j])


@dataclass(frozen=True)
class FeasibleBoundary:
    """Both edges of the feasible band around the 45° line, on the map's grid (rad; NaN where there is no band).

    Attributes
    ----------
    sweeps : numpy.ndarray
        The sweep grid.
    right_min : numpy.ndarray
        For Δφ_L = sweeps[j]: the smallest Δφ_r <= Δφ_L still feasible walking down from the diagonal — the edge
        on the ψ > 0 side.
    left_min : numpy.ndarray
        For Δφ_r = sweeps[i]: the smallest such Δφ_L <= Δφ_r — the edge on the ψ < 0 side.
    """

    sweeps: np.ndarray
    right_min: np.ndarray
    left_min: np.ndarray


def _validate_sweep_grid(resolution: float, max_sweep: float) -> None:
    checks.positive("max_sweep", max_sweep, unit="rad")
    if not (math.isfinite(resolution) and 0.0 < resolution <= max_sweep):
        checks.fail("resolution", "in (0, max_sweep] rad", resolution)


def roll_map(
    *,
    params: ModelParams,
    profile: str = "triangular",
    resolution: float,
    max_sweep: float = float(np.deg2rad(160.0)),
    rule: str = "mirror",
    peak_min: float = 0.0,
    progress: bool = False,
    n_steps: int | None = None,
    n_scan: int = DEFAULT_N_SCAN,
) -> RollMap:
    """Zero-momentum final roll over the square of sweep pairs [0, max_sweep]².

    Parameters
    ----------
    params : ModelParams
        C*, I*, U.
    profile : str
        Kinematic family.
    resolution : float
        Grid spacing in rad (> 0); the grid has round(max_sweep / resolution) + 1 points from 0 to max_sweep.
    max_sweep : float
        Largest sweep in rad (the paper: 160°).
    rule : str
        Zero-momentum rule, see :mod:`.zero_momentum`.
    peak_min : float
        Peak times limited to [peak_min, 1 − peak_min].
    progress : bool
        Show a tqdm progress bar on stderr once the run has taken over a second.
    n_steps : int or None
        RK4 steps per stroke; None for :func:`map_n_steps`.
    n_scan : int
        Samples of the rule's free fraction for bracketing.

    Returns
    -------
    RollMap

    Notes
    -----
    For the mirror rule, swapping the wings maps (Δφ_r, Δφ_L, p_r, p_L) to (Δφ_L, Δφ_r, p_L, p_r) and ψ to −ψ
    (an exact symmetry of the equations and of the root choice), so only the pairs with Δφ_r <= Δφ_L are solved.
    """
    validate_profile(profile)
    validate_rule(rule)
    _validate_sweep_grid(resolution, max_sweep)
    steps = map_n_steps(params) if n_steps is None else n_steps
    sweeps = np.linspace(0.0, max_sweep, int(round(max_sweep / resolution)) + 1)
    n = sweeps.size
    i, j = np.triu_indices(n) if rule == "mirror" else np.indices((n, n)).reshape(2, -1)
    out = {key: np.full((n, n), np.nan) for key in ("roll", "peak_right", "peak_left")}
    feasible = np.zeros((n, n), dtype=bool)
    with tqdm(total=i.size, desc="roll map", unit="pair", delay=1.0, disable=not progress) as bar:
        for lo in range(0, i.size, _CHUNK):
            ii, jj = i[lo : lo + _CHUNK], j[lo : lo + _CHUNK]
            sol = solve_peak_times(params=params, profile=profile, sweep_right=sweeps[ii], sweep_left=sweeps[jj],
                                   rule=rule, peak_min=peak_min, n_steps=steps, n_scan=n_scan)
            feasible[ii, jj] = sol.feasible
            out["roll"][ii, jj] = sol.roll_final
            out["peak_right"][ii, jj] = sol.peak_right
            out["peak_left"][ii, jj] = sol.peak_left
            bar.update(ii.size)
    if rule == "mirror":
        below = np.tril_indices(n, -1)
        feasible[below] = feasible.T[below]
        out["roll"][below] = -out["roll"].T[below]
        out["peak_right"][below] = out["peak_left"].T[below]
        out["peak_left"][below] = out["peak_right"].T[below]
    return RollMap(sweeps=sweeps, feasible=feasible, params=params, profile=profile, rule=rule, peak_min=peak_min,
                   **out)


def _walk_down(feasible: np.ndarray, sweeps: np.ndarray) -> np.ndarray:
    """Per row i: the smallest sweeps[k], k <= i, with feasible[i, k..i] all True (NaN if feasible[i, i] is not)."""
    edge = np.full(sweeps.size, np.nan)
    for i in range(sweeps.size):
        run = feasible[i, i::-1]
        if run[0]:
            edge[i] = sweeps[i - (run.size - 1 if run.all() else np.argmin(run) - 1)]
    return edge


def feasible_boundary(*, roll_map: RollMap) -> FeasibleBoundary:
    """Edges of the feasible band that contains the 45° line, resolution-limited to the map's grid.

    Each edge is found by walking away from the diagonal until the first infeasible cell.
    """
    return FeasibleBoundary(
        sweeps=roll_map.sweeps.copy(),
        right_min=_walk_down(roll_map.feasible.T, roll_map.sweeps),
        left_min=_walk_down(roll_map.feasible, roll_map.sweeps),
    )
