"""One cycle of the closed loop: the down-stroke and its return that roll the body by the remaining error.

A continuous rig rolls by the down-stroke *and* the return that brings the wings back (see
:mod:`rollflap_ros.model.return_stroke`): the return undoes much of the down-stroke's roll and the cycle nets the
difference, in the opposite sense to the down-stroke's and largest for the largest down-stroke (±40.8° per cycle at
C* = 1, I* = 0, U = 0 with the planner's defaults). ψ does not enter the dynamics, so each cycle is planned for the
remaining error alone, from the measured roll rate:

1. ``net(r)``: the planner's down-stroke for a requested roll r, flown (in the controller's model) from the measured
   rate, then the return that leaves the body at rest from the rate the down-stroke leaves; ``net`` is the sum of
   their rolls.
2. The request r is the root of ``net(r) = error`` over the reachable range (``scipy.optimize.brentq``); an error
   beyond the largest net roll gets the largest cycle towards it (the rest is left for the next cycle).

Each evaluation costs one planner call and about 50–130 ms of return planning.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import brentq

from rollflap_ros.base import checks
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.model.plan import RollPlan
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.return_stroke import ReturnPlan, plan_return, predict

# Tolerance of the request r [rad]: 1e-5 rad of request moves the cycle's net roll by less than 1e-5 rad.
REQUEST_TOLERANCE = 1e-5


@dataclass(frozen=True)
class CyclePlan:
    """The down-stroke and return to fly next, and what the controller's model predicts of them.

    Attributes
    ----------
    feasible : bool
        False when no cycle could be planned (``reason`` says why; nothing to fly).
    reason : str
        Empty when feasible; a cycle that cannot cover the whole error says so here and is still feasible.
    down : RollPlan or None
        The planner's down-stroke.
    return_plan : ReturnPlan or None
        Its return (``return_plan.feasible`` False: no return leaves the body at rest; the closest is flown).
    requested_roll : float
        What was asked of the planner for the down-stroke [rad].
    predicted_roll : float
        Roll of the down-stroke and its return together [rad], from the measured start rate.
    predicted_roll_rate : float
        Roll rate after the return [rad/s] (0 when the return is feasible).
    """

    feasible: bool
    reason: str
    down: RollPlan | None
    return_plan: ReturnPlan | None
    requested_roll: float
    predicted_roll: float
    predicted_roll_rate: float


def _stroke(plan: RollPlan) -> Stroke:
    return Stroke(profile=plan.profile, sweep_right=plan.sweep_right, sweep_left=plan.sweep_left,
                  peak_right=plan.peak_right, peak_left=plan.peak_left, duration=plan.stroke_duration)


def plan_cycle(*, plan_down: Callable[[float], RollPlan], params: ModelParams, stroke_duration: float, error: float,
               roll_rate: float, return_duration: float, max_wing_speed: float | None = None) -> CyclePlan:
    """Plan the next down-stroke and return for the remaining roll ``error``.

    Parameters
    ----------
    plan_down : callable
        ``plan_down(roll)`` → the planner's :class:`~rollflap_ros.model.plan.RollPlan` for a down-stroke of
        ``roll`` [rad] at ``stroke_duration`` (feasible, or infeasible with the nearest reachable stroke).
    params : ModelParams
        The controller's model (C*, I*, U referring to ``stroke_duration``).
    stroke_duration : float
        Down-stroke duration t_f [s].
    error : float
        Target minus measured roll [rad], REP 103.
    roll_rate : float
        Measured body roll rate [rad/s] when the cycle starts.
    return_duration : float
        The longer wing's return duration [s].
    max_wing_speed : float or None
        Largest joint speed [rad/s] a return may use (None: no limit).

    Returns
    -------
    CyclePlan
    """
    checks.finite("error", error)
    checks.finite("roll_rate", roll_rate)
    cache: dict[float, tuple[RollPlan, ReturnPlan, float, float]] = {}

    def cycle(r: float) -> tuple[RollPlan, ReturnPlan, float, float]:
        if r not in cache:
            down = plan_down(r)
            if not down.has_stroke:
                raise _NoStroke(down.reason)
            roll, rate = predict(params=params, stroke_duration=stroke_duration, stroke=_stroke(down),
                                 initial_roll_rate=roll_rate)
            back = plan_return(params=params, stroke_duration=stroke_duration, profile=down.profile,
                               sweep_right=down.sweep_right, sweep_left=down.sweep_left, duration=return_duration,
                               initial_roll_rate=rate, max_wing_speed=max_wing_speed)
            cache[r] = (down, back, roll + back.predicted_roll, back.predicted_roll_rate)
        return cache[r]

    def result(r: float, reason: str = "") -> CyclePlan:
        down, back, net, rate = cycle(r)
        return CyclePlan(feasible=True, reason=reason or back.reason, down=down, return_plan=back,
                         requested_roll=r, predicted_roll=net, predicted_roll_rate=rate)

    try:
        # The reachable down-strokes' edges: the planner answers ±π with the nearest reachable stroke.
        low, high = plan_down(-math.pi), plan_down(math.pi)
        if not (low.has_stroke and high.has_stroke):
            return _infeasible(f"the planner has no stroke: {low.reason or high.reason}")
        r_lo, r_hi = float(low.predicted_roll), float(high.predicted_roll)
        net_lo, net_hi = cycle(r_lo)[2], cycle(r_hi)[2]
        if not (min(net_lo, net_hi) < error < max(net_lo, net_hi)):
            edge = r_lo if abs(net_lo - error) < abs(net_hi - error) else r_hi
            net = cycle(edge)[2]
            if abs(net - error) >= abs(error):
                return _infeasible(f"no stroke and return brings the body closer: the largest cycle nets "
                                   f"{math.degrees(net):+.2f} deg against an error of {math.degrees(error):+.2f} deg")
            return result(edge, reason=f"one cycle nets at most {math.degrees(net):+.2f} deg of the "
                                       f"{math.degrees(error):+.2f} deg error; the rest is left for the next")
        r = brentq(lambda r: cycle(r)[2] - error, r_lo, r_hi, xtol=REQUEST_TOLERANCE)
        return result(float(r))
    except _NoStroke as problem:
        return _infeasible(f"the planner has no stroke: {problem}")


class _NoStroke(Exception):
    pass


def _infeasible(reason: str) -> CyclePlan:
    return CyclePlan(feasible=False, reason=reason, down=None, return_plan=None, requested_roll=math.nan,
                     predicted_roll=math.nan, predicted_roll_rate=math.nan)


def return_stroke(plan: CyclePlan) -> ReturnStroke:
    """The :class:`ReturnStroke` of a feasible cycle (what the rig flies after its down-stroke)."""
    return ReturnStroke(**plan.return_plan.stroke_args())


class _Rest:
    """Both wings held at the stroke-start pose for ``duration`` [s]: a stroke for return_stroke.predict."""

    kinks: tuple[float, ...] = ()

    def __init__(self, duration: float) -> None:
        self.duration = duration

    def wings(self, *, t):
        zero = np.zeros_like(np.asarray(t, dtype=float))
        return zero, zero, zero, zero


def coast(*, params: ModelParams, stroke_duration: float, roll_rate: float, duration: float) -> tuple[float, float]:
    """What the body does with the wings at rest at the stroke-start pose for ``duration`` [s], in the model.

    Parameters
    ----------
    params : ModelParams
        C*, I*, U, U referring to ``stroke_duration`` [s].
    roll_rate : float
        ψ̇ [rad/s] at the start.
    duration : float
        How long it coasts [s], >= 0.

    Returns
    -------
    roll, roll_rate : float
        The roll it adds [rad] and its rate at the end [rad/s] (both wings damp it: at U = 0, ψ̇(t) = ψ̇₀/(1 + kψ̇₀t)
        with k = 2C*/(1 + 2I*) for ψ̇₀ > 0).
    """
    if duration <= 0.0 or roll_rate == 0.0:
        return 0.0, float(roll_rate)
    return predict(params=params, stroke_duration=stroke_duration, stroke=_Rest(duration), initial_roll_rate=roll_rate)
