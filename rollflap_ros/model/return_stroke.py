"""The return stroke: both wings back to the stroke-start pose, timed so that the body ends at rest.

A continuous rig is never put back at ψ = 0: after each down-stroke the wings come back up, and that return rolls
the body through the same blade-element torque with the wing speed reversed. Two facts of the model decide its shape
(tests/model/test_return_stroke.py checks both):

- The torque is odd in the wing's total rate, so a return flown with the down-stroke's own sweeps, peak times and
  duration rolls the body by exactly −ψ(t_f) of that down-stroke: the same-shape return undoes the roll.
- At U = 0 the dynamics have no time scale: a return's roll does not depend on how slowly it is flown.

So the return used here moves each wing back over its *own* duration (right T_r, left T_l, both starting together,
each a symmetric stroke of the profile's family with its peak speed at half its duration), the longer of the two
equal to the requested ``duration``. The ratio of the two is the one free choice; :func:`plan_return` picks it so
that the body's momentum at the end is zero, and predicts the roll the return adds (at C* = 1, I* = 0, U = 0 the
return after a 30° down-stroke adds about −41.6°). A stroke and its return together roll the body by the sum.

Free variable x ∈ (−1, 1): x <= 0 shortens the right wing's return, T_r = (1 + x)·T, T_l = T; x >= 0 the left's.
ψ̇ at the end is scanned over x (both durations kept within the planner's stroke-duration range and, if given, the
wing speed limit: the peak speed of a return is 2Δφ_i/T_i); of the sign changes, the root nearest x = 0 is taken
(the least unequal durations). No sign change: the return with the smallest final |ψ̇| is returned, infeasible.

:func:`predict` flies any stroke (a down-stroke or a return, anything with ``duration``, ``kinks`` and
``wings(t=...)``) from a given body rate by fixed-step RK4 in seconds, split at the kinks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.optimize import brentq

from rollflap_ros.base import checks

from .aero import wing_torque_scalar
from .dynamics import rk4_momentum_step
from .kinematics import MAX_SWEEP, STROKE_DURATION_RANGE, return_kinks, return_motion, validate_profile
from .params import ModelParams

# Fixed RK4 steps of predict(): at least this many over a stroke, and more for stiff ones (see _n_steps).
MIN_STEPS = 160
# Steps per unit of the stroke's stiffness C*·(largest wing sweep [rad]) / (1 + 2I*): explicit RK4 resolves the
# aerodynamic damping time scale with about this many steps per unit (ψ within 1e-6 rad of solve_ivp at 160°).
STEPS_PER_STIFFNESS = 60
# Samples of the free variable x over (−1, 1) that bracket the zero-momentum root.
N_SCAN = 17


class _Flown(Protocol):
    duration: float
    kinks: tuple[float, ...]

    def wings(self, *, t): ...


@dataclass(frozen=True)
class ReturnPlan:
    """The return stroke :func:`plan_return` chose, and what the model predicts it does.

    Attributes
    ----------
    feasible : bool
        True when a return that leaves the body at rest (zero momentum at its end) was found; False: ``reason``
        says why, and the durations are those of the return that comes closest.
    reason : str
        Empty when feasible.
    profile : str
        Kinematics family of both wings' return (the down-stroke's).
    sweep_right, sweep_left : float
        Sweeps Δφ [rad] the wings come back over.
    duration_right, duration_left : float
        Each wing's return duration [s].
    predicted_roll : float
        Roll the return adds [rad], REP 103 (+ right bank).
    predicted_roll_rate : float
        Body roll rate at its end [rad/s] (0 when feasible).
    """

    feasible: bool
    reason: str
    profile: str
    sweep_right: float
    sweep_left: float
    duration_right: float
    duration_left: float
    predicted_roll: float
    predicted_roll_rate: float

    def stroke_args(self) -> dict:
        """The keyword arguments of :class:`rollflap_ros.domain.stroke.ReturnStroke` for this return."""
        return {"profile": self.profile, "sweep_right": self.sweep_right, "sweep_left": self.sweep_left,
                "duration_right": self.duration_right, "duration_left": self.duration_left}


@dataclass(frozen=True)
class _Return:
    """A return stroke in the model's terms (model/ may not import domain/): the same kinematics,
    :func:`.kinematics.return_motion`, as :class:`rollflap_ros.domain.stroke.ReturnStroke`, which the rigs fly."""

    profile: str
    sweeps: tuple[float, float]
    durations: tuple[float, float]

    @property
    def duration(self) -> float:
        return max(self.durations)

    @property
    def kinks(self) -> tuple[float, ...]:
        return return_kinks(duration_right=self.durations[0], duration_left=self.durations[1])

    def wings(self, *, t):
        (q_r, r_r), (q_l, r_l) = (return_motion(profile=self.profile, sweep=sweep, duration=duration, t=t)
                                  for sweep, duration in zip(self.sweeps, self.durations))
        return q_r, q_l, r_r, r_l


def _n_steps(params: ModelParams, stroke: _Flown) -> int:
    q_r, q_l, _, _ = stroke.wings(t=np.linspace(0.0, stroke.duration, 9))
    sweep = float(max(np.ptp(q_r), np.ptp(q_l)))
    return max(MIN_STEPS, math.ceil(STEPS_PER_STIFFNESS * params.c_star * max(sweep, 1e-3) / (1.0 + 2.0 * params.i_star)))


def _nodes(stroke: _Flown, n_steps: int) -> np.ndarray:
    """Step nodes over [0, duration] with every kink on a node, steps shared in proportion to the pieces' lengths."""
    edges = np.array([0.0, *stroke.kinks, stroke.duration])
    lengths = np.diff(edges)
    counts = np.maximum(3, np.round(n_steps * lengths / stroke.duration)).astype(int)
    return np.concatenate([np.linspace(a, b, n + 1)[:-1] for a, b, n in zip(edges[:-1], edges[1:], counts)]
                          + [edges[-1:]])


def predict(*, params: ModelParams, stroke_duration: float, stroke: _Flown,
            initial_roll_rate: float = 0.0) -> tuple[float, float]:
    """Roll a stroke adds and the roll rate it leaves, flown from a body roll rate with the wings at rest.

    Parameters
    ----------
    params : ModelParams
        C*, I*, U, with U referring to ``stroke_duration`` (u = U / stroke_duration in 1/s).
    stroke_duration : float
        The down-stroke duration t_f [s] the model's U refers to.
    stroke
        A :class:`rollflap_ros.domain.stroke.Stroke` or ``ReturnStroke`` (anything with ``duration`` [s],
        ``kinks`` [s] and ``wings(t=...)`` giving both joint angles [rad] and rates [rad/s]).
    initial_roll_rate : float
        ψ̇ [rad/s] when the stroke starts (REP 103), the wings at rest.

    Returns
    -------
    roll, roll_rate : float
        ψ(end) − ψ(start) [rad] and ψ̇(end) [rad/s], the wings at rest again.
    """
    checks.positive("stroke_duration", stroke_duration, unit="s")
    checks.finite("initial_roll_rate", initial_roll_rate)
    u = params.u_star / stroke_duration
    c, i = params.c_star, params.i_star
    den = 1.0 + 2.0 * i
    nodes = _nodes(stroke, _n_steps(params, stroke))
    h = np.diff(nodes)
    # Rates from inside each step: a wing's speed may jump at a stroke's ends (peak time 0 or 1) or at a kink.
    inside = 1e-9 * stroke.duration
    _, _, r0, l0 = stroke.wings(t=nodes[:-1] + inside)
    _, _, rm, lm = stroke.wings(t=nodes[:-1] + 0.5 * h)
    _, _, r1, l1 = stroke.wings(t=nodes[1:] - inside)
    stages = [(a.tolist(), b.tolist()) for a, b in ((r0, l0), (rm, lm), (r1, l1))]

    roll, momentum = 0.0, den * float(initial_roll_rate)
    for k, hk in enumerate(h.tolist()):
        def derivs(mom: float, stage: int) -> tuple[float, float]:
            rate_r, rate_l = stages[stage][0][k], stages[stage][1][k]
            roll_rate = (mom - i * (rate_r - rate_l)) / den
            return roll_rate, c * (wing_torque_scalar(w=roll_rate + rate_r, u=u)
                                   + wing_torque_scalar(w=roll_rate - rate_l, u=u))

        roll, momentum = rk4_momentum_step(derivs=derivs, roll=roll, momentum=momentum, h=hk)
    return roll, momentum / den


def plan_return(*, params: ModelParams, stroke_duration: float, profile: str, sweep_right: float, sweep_left: float,
                duration: float, initial_roll_rate: float = 0.0,
                max_wing_speed: float | None = None) -> ReturnPlan:
    """The return stroke after a down-stroke that leaves the body at rest, and the roll it adds.

    Parameters
    ----------
    params : ModelParams
        C*, I*, U of the planning model, U referring to ``stroke_duration``.
    stroke_duration : float
        The down-stroke duration t_f [s] the model's U refers to.
    profile : str
        Kinematics family ("triangular" or "smooth"), the down-stroke's.
    sweep_right, sweep_left : float
        Sweeps Δφ [rad] of the down-stroke, in [0, MAX_SWEEP]: where the wings start back from.
    duration : float
        The longer wing's return duration [s], within STROKE_DURATION_RANGE.
    initial_roll_rate : float
        ψ̇ [rad/s] when the return starts (the down-stroke's predicted end rate: 0 for a zero-momentum stroke).
    max_wing_speed : float or None
        Largest joint speed [rad/s]; a wing's return is never shorter than 2Δφ_i / max_wing_speed.

    Returns
    -------
    ReturnPlan

    Raises
    ------
    ValueError
        An argument is out of its range (the message names it).
    """
    validate_profile(profile)
    for name, value in (("sweep_right", sweep_right), ("sweep_left", sweep_left)):
        checks.within(name, value, 0.0, MAX_SWEEP, unit="rad")
    checks.within("return duration", duration, *STROKE_DURATION_RANGE, unit="s")
    checks.positive("stroke_duration", stroke_duration, unit="s")
    checks.finite("initial_roll_rate", initial_roll_rate)
    checks.positive_or_none("max_wing_speed", max_wing_speed, unit="rad/s")
    sweeps = (float(sweep_right), float(sweep_left))
    shortest = [STROKE_DURATION_RANGE[0]] * 2
    if max_wing_speed is not None:
        shortest = [max(s, 2.0 * sweep / max_wing_speed) for s, sweep in zip(shortest, sweeps)]
        slowest = [2.0 * sweep / duration for sweep in sweeps]
        if max(slowest) > max_wing_speed:
            raise ValueError(f"return duration {duration:g} s is too short for max_wing_speed {max_wing_speed:g} "
                             f"rad/s: a {math.degrees(max(sweeps)):.1f} deg return needs at least "
                             f"{2.0 * max(sweeps) / max_wing_speed:.4g} s")
    # x over (−1, 1), limited so that neither wing's return is shorter than it may be.
    x_lo = -(1.0 - shortest[0] / duration)
    x_hi = 1.0 - shortest[1] / duration

    def durations(x: float) -> tuple[float, float]:
        return ((1.0 + min(x, 0.0)) * duration, (1.0 - max(x, 0.0)) * duration)

    def flown(x: float) -> tuple[float, float]:
        return predict(params=params, stroke_duration=stroke_duration,
                       stroke=_Return(profile=profile, sweeps=sweeps, durations=durations(x)),
                       initial_roll_rate=initial_roll_rate)

    def plan(x: float, *, feasible: bool, reason: str = "") -> ReturnPlan:
        roll, rate = flown(x)
        d_r, d_l = durations(x)
        return ReturnPlan(feasible=feasible, reason=reason, profile=profile, sweep_right=sweeps[0],
                          sweep_left=sweeps[1], duration_right=d_r, duration_left=d_l, predicted_roll=roll,
                          predicted_roll_rate=rate)

    xs = np.linspace(x_lo, x_hi, N_SCAN)
    if 0.0 not in xs and x_lo < 0.0 < x_hi:
        xs = np.sort(np.append(xs, 0.0))
    rates = np.array([flown(float(x))[1] for x in xs])
    roots = [(xs[k], xs[k + 1]) for k in range(len(xs) - 1) if rates[k] == 0.0 or rates[k] * rates[k + 1] < 0.0]
    if not roots:
        best = float(xs[int(np.argmin(np.abs(rates)))])
        return plan(best, feasible=False, reason=(
            f"no return of {math.degrees(sweeps[0]):.1f}/{math.degrees(sweeps[1]):.1f} deg within "
            f"{duration:g} s leaves the body at rest; the closest leaves {abs(float(np.min(np.abs(rates)))):.3g} rad/s"))
    lo, hi = min(roots, key=lambda r: abs(0.5 * (r[0] + r[1])))
    if rates[list(xs).index(lo)] == 0.0:
        return plan(float(lo), feasible=True)
    x = brentq(lambda x: flown(x)[1], float(lo), float(hi), xtol=1e-12, rtol=1e-12)
    return plan(float(x), feasible=True)
