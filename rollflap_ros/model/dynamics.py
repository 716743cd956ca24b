"""Roll dynamics of the body on the rig in the momentum formulation of docs/model.md.

State: roll ψ and the roll momentum Ω = (1 + 2I*) ψ' + I* (φ_r' + φ_l'), which obeys Ω' = C* (τ_r* + τ_l*) with no
wing accelerations on the right-hand side. Wing rates enter as joint rates q' (down-stroke positive): the body-frame
flapping rates about +x are φ_r' = +q_r' and φ_l' = −q_l'. Time is τ = t/t_f unless a caller passes rates in 1/s
(the right-hand side is the same, see :mod:`.aero`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike

from rollflap_ros.base import checks

from .aero import wing_torque
from .kinematics import validate_profile, wing_motion, wing_rate_on_branch
from .params import ModelParams

# Fixed steps of final_state over the unit stroke (plus the two peak-time kinks): ψ(1) within 1e-4° of the adaptive
# reference for C* <= 10 and sweeps up to 160° (tests/model/test_dynamics.py checks it).
DEFAULT_N_STEPS = 128


def momentum_rate(
    *, c_star: float, u: ArrayLike, roll_rate: ArrayLike, wing_rate_right: ArrayLike, wing_rate_left: ArrayLike
) -> np.ndarray:
    """Rate of change of the roll momentum, Ω' = C* (τ*(ψ' + q_r') + τ*(ψ' − q_l')).

    Parameters
    ----------
    c_star : float
        Aerodynamic parameter C* (dimensionless, > 0).
    u : array_like
        Forward-speed rate V∞/s̄ in the time unit of the rates (U per τ, or 1/s).
    roll_rate : array_like
        Body roll rate ψ' about +x.
    wing_rate_right, wing_rate_left : array_like
        Joint rates q' of each wing, down-stroke positive.

    Returns
    -------
    numpy.ndarray
        Ω' in rad per time unit squared (ψ'' units), positive about +x.
    """
    roll_rate = np.asarray(roll_rate, dtype=float)
    return c_star * (
        wing_torque(w=roll_rate + wing_rate_right, u=u) + wing_torque(w=roll_rate - np.asarray(wing_rate_left), u=u)
    )


def roll_rate_from_momentum(
    *, momentum: ArrayLike, i_star: float, wing_rate_right: ArrayLike, wing_rate_left: ArrayLike
) -> np.ndarray:
    """Body roll rate ψ' = (Ω − I* (q_r' − q_l')) / (1 + 2I*) from the momentum and the joint rates.

    Parameters
    ----------
    momentum : array_like
        Ω, in the rate unit of ψ'.
    i_star : float
        Relative wing inertia I* >= 0.
    wing_rate_right, wing_rate_left : array_like
        Joint rates q' of each wing, down-stroke positive.

    Returns
    -------
    numpy.ndarray
        ψ' about +x, in the unit of ``momentum``.
    """
    return (np.asarray(momentum) - i_star * (np.asarray(wing_rate_right) - wing_rate_left)) / (1.0 + 2.0 * i_star)


@dataclass(frozen=True)
class Trajectory:
    """Time history of one down-stroke, τ = t/t_f.

    Attributes
    ----------
    tau : numpy.ndarray
        Normalised times in [0, 1].
    roll : numpy.ndarray
        ψ in rad.
    roll_rate : numpy.ndarray
        dψ/dτ in rad per unit τ.
    wing_right, wing_left : numpy.ndarray
        Joint angles q in rad from the start of the stroke, down-stroke positive.
    profile : str
        Kinematic family used.
    """

    tau: np.ndarray
    roll: np.ndarray
    roll_rate: np.ndarray
    wing_right: np.ndarray
    wing_left: np.ndarray
    profile: str

    @property
    def roll_final(self) -> float:
        """ψ(1) in rad."""
        return float(self.roll[-1])

    @property
    def roll_rate_final(self) -> float:
        """dψ/dτ at τ = 1 with the wings at rest, rad per unit τ."""
        return float(self.roll_rate[-1])


def _validate_strokes(sweeps: tuple[np.ndarray, ...], peaks: tuple[np.ndarray, ...]) -> None:
    for name, value in zip(("sweep_right", "sweep_left"), sweeps):
        checks.all_non_negative(name, value, unit="rad")
    for name, value in zip(("peak_right", "peak_left"), peaks):
        checks.fractions(name, value)


def simulate(
    *,
    params: ModelParams,
    profile: str,
    sweep_right: float,
    sweep_left: float,
    peak_right: float,
    peak_left: float,
    n_eval: int = 201,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "DOP853",
) -> Trajectory:
    """Integrate one down-stroke with an adaptive solver (DOP853 by default), the reference method.

    The stroke is integrated piecewise between the kinks at the peak times so that each piece has a smooth
    right-hand side. Initial state ψ(0) = ψ'(0) = 0 (Ω(0) = 0).

    Parameters
    ----------
    params : ModelParams
        C*, I*, U.
    profile : str
        Kinematic family, one of ``kinematics.PROFILES``.
    sweep_right, sweep_left : float
        Sweeps Δφ_r, Δφ_L in rad, >= 0.
    peak_right, peak_left : float
        Peak times p_r, p_L in [0, 1].
    n_eval : int
        Number of equally spaced output times (>= 2).
    rtol, atol : float
        Solver tolerances.
    method : str
        ``solve_ivp`` method; "Radau" suits large C* (the aerodynamic damping makes the problem stiff).

    Returns
    -------
    Trajectory
    """
    # Imported here: scipy.integrate takes about a second to import, and the nodes that only step the fixed-step
    # integrator (the sim, the emulated rig) start that much sooner without it.
    from scipy.integrate import solve_ivp

    validate_profile(profile)
    if n_eval < 2:
        checks.fail("n_eval", ">= 2", n_eval)
    sweeps = (float(sweep_right), float(sweep_left))
    peaks = (float(peak_right), float(peak_left))
    _validate_strokes(tuple(map(np.asarray, sweeps)), tuple(map(np.asarray, peaks)))
    tau_out = np.linspace(0.0, 1.0, n_eval)
    knots = np.unique(np.clip([0.0, *peaks, 1.0], 0.0, 1.0))
    rolls = np.empty(n_eval)
    momenta = np.empty(n_eval)
    y = np.zeros(2)
    for lo, hi in zip(knots[:-1], knots[1:]):
        mid = 0.5 * (lo + hi)
        rising = tuple(mid < p for p in peaks)

        def rhs(t: float, state: np.ndarray, rising: tuple[bool, bool] = rising) -> np.ndarray:
            rate_r, rate_l = (
                wing_rate_on_branch(profile=profile, sweep=s, peak=p, tau=t, rising=r)
                for s, p, r in zip(sweeps, peaks, rising)
            )
            roll_rate = roll_rate_from_momentum(
                momentum=state[1], i_star=params.i_star, wing_rate_right=rate_r, wing_rate_left=rate_l
            )
            d_momentum = momentum_rate(
                c_star=params.c_star, u=params.u_star, roll_rate=roll_rate,
                wing_rate_right=rate_r, wing_rate_left=rate_l,
            )
            return np.array([roll_rate, d_momentum])

        # Each output time belongs to the piece that starts at or before it (the last piece also takes τ = 1).
        take = (tau_out >= lo) & ((tau_out < hi) | (hi == knots[-1]))
        sol = solve_ivp(rhs, (lo, hi), y, method=method, dense_output=True, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on [{lo}, {hi}]: {sol.message}")
        if take.any():
            rolls[take], momenta[take] = sol.sol(tau_out[take])
        y = sol.y[:, -1]
    wing_r, rate_r, _ = wing_motion(profile=profile, sweep=sweeps[0], peak=peaks[0], tau=tau_out)
    wing_l, rate_l, _ = wing_motion(profile=profile, sweep=sweeps[1], peak=peaks[1], tau=tau_out)
    roll_rate = roll_rate_from_momentum(
        momentum=momenta, i_star=params.i_star, wing_rate_right=rate_r, wing_rate_left=rate_l
    )
    return Trajectory(
        tau=tau_out, roll=rolls, roll_rate=roll_rate, wing_right=wing_r, wing_left=wing_l, profile=profile
    )


def _node_rates(profile: str, sweep: np.ndarray, peak: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Joint rates at step nodes: the limit from inside the step that ends there, except at τ = 0."""
    # A jump (p = 0 or 1) sits at τ = 0 or τ = 1. At τ = 0 the step starting there needs the value after the jump,
    # which the rising test tau < p gives; at τ = 1 with p = 1 the last step needs the value before the stop.
    rising = (nodes < peak) | (peak >= 1.0)
    return wing_rate_on_branch(profile=profile, sweep=sweep, peak=peak, tau=nodes, rising=rising)


# Steps are shared among the three pieces [0, p1], [p1, p2], [p2, 1] of a stroke in proportion to
# length**_PIECE_EXPONENT on top of _MIN_PIECE_STEPS each: a short piece carries a correspondingly fast wing
# acceleration, so a share proportional to its length would starve it.
_PIECE_EXPONENT = 0.5
_MIN_PIECE_STEPS = 3


def _step_nodes(early: np.ndarray, late: np.ndarray, n_steps: int) -> np.ndarray:
    """Step nodes (n_steps + 1, n) over [0, 1] with both peak times on nodes (early <= late)."""
    weights = np.stack([early, late - early, 1.0 - late]) ** _PIECE_EXPONENT
    share = np.cumsum(weights, axis=0)[:2] / weights.sum(axis=0)
    m = min(_MIN_PIECE_STEPS, n_steps // 3)
    free = n_steps - 3 * m
    c1 = m + np.floor(free * share[0])
    c2 = 2 * m + np.floor(free * share[1])
    k = np.arange(n_steps + 1, dtype=float)[:, None]
    return np.where(
        k <= c1,
        early * k / c1,
        np.where(k <= c2, early + (late - early) * (k - c1) / (c2 - c1), late + (1.0 - late) * (k - c2) / (n_steps - c2)),
    )


def rk4_momentum_step(*, derivs: Callable[[Any, int], tuple[Any, Any]], roll: Any, momentum: Any,
                      h: Any) -> tuple[Any, Any]:
    """One classical RK4 step of the momentum form, for floats or arrays of strokes alike.

    Parameters
    ----------
    derivs : callable
        ``derivs(momentum, stage) -> (roll_rate, momentum_rate)``: ψ' and Ω' at momentum Ω with the wing rates of
        ``stage`` 0 (the step's start), 1 (its middle) or 2 (its end). The wing rates enter as known functions of
        time, so both midpoint stages use stage 1.
    roll, momentum
        ψ [rad] and Ω at the step's start (rate units of the caller: 1/τ or 1/s).
    h
        Step size in the same time unit.

    Returns
    -------
    roll, momentum
        ψ and Ω at the step's end. ψ' is affine in Ω, so ψ is a quadrature over the same stages.
    """
    v1, a1 = derivs(momentum, 0)
    v2, a2 = derivs(momentum + 0.5 * h * a1, 1)
    v3, a3 = derivs(momentum + 0.5 * h * a2, 1)
    v4, a4 = derivs(momentum + h * a3, 2)
    return roll + h / 6.0 * (v1 + 2.0 * (v2 + v3) + v4), momentum + h / 6.0 * (a1 + 2.0 * (a2 + a3) + a4)


def _final_state_chunk(
    params: ModelParams, profile: str, sweeps: tuple[np.ndarray, np.ndarray], peaks: tuple[np.ndarray, np.ndarray],
    n_steps: int,
) -> tuple[np.ndarray, np.ndarray]:
    n = sweeps[0].size
    nodes = _step_nodes(np.minimum(*peaks), np.maximum(*peaks), n_steps)
    h = np.diff(nodes, axis=0)
    mids = nodes[:-1] + 0.5 * h
    node_rate = [_node_rates(profile, s, p, nodes) for s, p in zip(sweeps, peaks)]
    mid_rate = [
        wing_rate_on_branch(profile=profile, sweep=s, peak=p, tau=mids, rising=mids < p) for s, p in zip(sweeps, peaks)
    ]
    inv = 1.0 / (1.0 + 2.0 * params.i_star)
    c_star, u = params.c_star, params.u_star
    # RK4 stages per step: (right rate, left rate, inertial offset of ψ') at the step's start, middle and end.
    # ψ' = inv·Ω − inv·I*(q_r' − q_l') is affine in Ω, so ψ is a quadrature over the same stages.
    stages = [
        (rate_r, rate_l, inv * params.i_star * (rate_r - rate_l))
        for rate_r, rate_l in (
            (node_rate[0][:-1], node_rate[1][:-1]),
            (mid_rate[0], mid_rate[1]),
            (node_rate[0][1:], node_rate[1][1:]),
        )
    ]
    momentum = np.zeros(n)
    roll = np.zeros(n)

    def derivs(mom: np.ndarray, k: int, stage: int) -> tuple[np.ndarray, np.ndarray]:
        rate_r, rate_l, offset = stages[stage]
        roll_rate = inv * mom - offset[k]
        torque = wing_torque(w=roll_rate + rate_r[k], u=u) + wing_torque(w=roll_rate - rate_l[k], u=u)
        return roll_rate, c_star * torque

    for k, hk in enumerate(h):
        roll, momentum = rk4_momentum_step(derivs=lambda mom, stage, k=k: derivs(mom, k, stage), roll=roll,
                                           momentum=momentum, h=hk)
    return roll, inv * momentum


# Strokes integrated together; keeps the (steps × strokes) work arrays in the low megabytes.
_CHUNK = 4096


def final_state(
    *,
    params: ModelParams,
    profile: str,
    sweep_right: ArrayLike,
    sweep_left: ArrayLike,
    peak_right: ArrayLike,
    peak_left: ArrayLike,
    n_steps: int = DEFAULT_N_STEPS,
) -> tuple[np.ndarray, np.ndarray]:
    """Final roll and roll rate of many down-strokes at once, by fixed-step RK4 (the fast integrator).

    The peak times sit on step nodes, so every step has a smooth right-hand side and the method keeps fourth order.

    Parameters
    ----------
    params : ModelParams
        C*, I*, U.
    profile : str
        Kinematic family, one of ``kinematics.PROFILES``.
    sweep_right, sweep_left : array_like
        Sweeps Δφ_r, Δφ_L in rad, >= 0; all four stroke arguments broadcast together.
    peak_right, peak_left : array_like
        Peak times p_r, p_L in [0, 1].
    n_steps : int
        Number of RK4 steps per stroke (>= 3). They are shared among the pieces [0, p1], [p1, p2], [p2, 1]
        (p1 <= p2 the two peak times) in proportion to the square roots of their lengths, so every step lies
        inside one kinematic branch of each wing. Explicit RK4 needs roughly n_steps >> 10 C* Δφ for stability.

    Returns
    -------
    roll_final, roll_rate_final : numpy.ndarray
        ψ(1) in rad and dψ/dτ(1) in rad per unit τ with the wings at rest, in the broadcast shape.
    """
    validate_profile(profile)
    checks.integer("n_steps", n_steps, minimum=3)
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (sweep_right, sweep_left, peak_right, peak_left)))
    _validate_strokes(tuple(arrays[:2]), tuple(arrays[2:]))
    shape = arrays[0].shape
    flat = [a.ravel() for a in arrays]
    roll = np.empty(flat[0].size)
    rate = np.empty(flat[0].size)
    for lo in range(0, roll.size, _CHUNK):
        part = [a[lo : lo + _CHUNK] for a in flat]
        roll[lo : lo + _CHUNK], rate[lo : lo + _CHUNK] = _final_state_chunk(
            params, profile, (part[0], part[1]), (part[2], part[3]), n_steps
        )
    return roll.reshape(shape), rate.reshape(shape)
