"""``rollflap plan --roll-deg X``: the down-stroke for a requested roll, checked by the adaptive reference integrator."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.inverse import PlannerLimits, PlannerPolicy, RollPlanner
from rollflap_ros.model.plan import RollPlan
from rollflap_ros.cli import ranged
from rollflap_ros.model.kinematics import MAX_SWEEP, PROFILES, STROKE_DURATION_RANGE
from rollflap_ros.model.params import C_STAR_RANGE, I_STAR_RANGE, U_STAR_RANGE, ModelParams
from rollflap_ros.model.zero_momentum import RULES

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``plan`` on an argparse sub-parser collection and return its parser."""
    parser = subparsers.add_parser("plan", help="plan the down-stroke for a requested roll angle", description=__doc__)
    sweep = ranged(0.0, math.degrees(MAX_SWEEP), above=True, unit="deg")
    # One down-stroke: half a turn at most either way (a campaign plan's roll_deg range too).
    parser.add_argument("--roll-deg", action=ranged(-180.0, 180.0, unit="deg"),
                        help="requested roll angle psi_des in deg (> 0: right bank)")
    parser.add_argument("--range", action="store_true", help="print the reachable roll range")
    parser.add_argument("--c-star", action=ranged(*C_STAR_RANGE), default=1.0,
                        help="aerodynamic parameter C* (default 1)")
    parser.add_argument("--i-star", action=ranged(*I_STAR_RANGE), default=0.0,
                        help="relative wing inertia I* (default 0)")
    parser.add_argument("--u", action=ranged(*U_STAR_RANGE), default=0.0,
                        help="forward-speed parameter U at --stroke-duration")
    parser.add_argument("--profile", choices=PROFILES, default="triangular")
    parser.add_argument("--stroke-duration", action=ranged(*STROKE_DURATION_RANGE, unit="s"), default=0.1,
                        help="down-stroke duration t_f in s")
    parser.add_argument("--max-sweep-deg", action=sweep, default=160.0, help="largest sweep of either wing, deg")
    parser.add_argument("--peak-time-min", action=ranged(0.0, 0.5, below=True), default=0.05,
                        help="peak times in [p, 1 - p]")
    parser.add_argument("--nominal-sweep-deg", action=sweep, default=90.0, help="mean sweep held when possible, deg")
    parser.add_argument("--no-widen", action="store_true", help="never raise the mean sweep")
    parser.add_argument("--rule", choices=RULES, default="mirror", help="peak-time rule")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.set_defaults(func=run)
    return parser


def _check(plan: RollPlan) -> dict[str, float]:
    """ψ(t_f) and dψ/dτ(t_f) of the plan's stroke by the adaptive reference integrator."""
    trajectory = simulate(params=plan.params, profile=plan.profile, sweep_right=plan.sweep_right,
                          sweep_left=plan.sweep_left, peak_right=plan.peak_right, peak_left=plan.peak_left)
    return {"check_roll_deg": math.degrees(trajectory.roll_final),
            "check_error_deg": math.degrees(trajectory.roll_final - plan.requested_roll),
            "check_roll_rate_per_tau": trajectory.roll_rate_final}


def run(args: argparse.Namespace) -> int:
    """Print the plan (and/or the reachable range); exit status 0 when feasible, 1 when not, 2 on bad flags."""
    if args.roll_deg is None and not args.range:
        print("rollflap plan: give --roll-deg X and/or --range")
        return 2
    try:
        planner = RollPlanner(
            params=ModelParams(c_star=args.c_star, i_star=args.i_star, u_star=args.u), profile=args.profile,
            limits=PlannerLimits(max_sweep=math.radians(args.max_sweep_deg), peak_time_min=args.peak_time_min),
            policy=PlannerPolicy(rule=args.rule, nominal_sweep=math.radians(args.nominal_sweep_deg),
                                 widen=not args.no_widen),
            reference_duration=args.stroke_duration,
        )
    except ValueError as error:
        print(f"rollflap plan: {error}")
        return 2
    out: dict[str, Any] = {}
    if args.range:
        low, high = planner.reachable_range(stroke_duration=args.stroke_duration)
        out["reachable_min_deg"], out["reachable_max_deg"] = math.degrees(low), math.degrees(high)
    status = 0
    if args.roll_deg is not None:
        plan = planner.plan(roll=math.radians(args.roll_deg), stroke_duration=args.stroke_duration)
        status = 0 if plan.feasible else 1
        out.update({
            "feasible": plan.feasible, "reason": plan.reason, "profile": plan.profile, "rule": args.rule,
            "c_star": plan.params.c_star, "i_star": plan.params.i_star, "u_star": plan.params.u_star,
            "stroke_duration": plan.stroke_duration, "requested_roll_deg": args.roll_deg,
            "sweep_right_deg": math.degrees(plan.sweep_right), "sweep_left_deg": math.degrees(plan.sweep_left),
            "peak_right": plan.peak_right, "peak_left": plan.peak_left,
            "predicted_roll_deg": math.degrees(plan.predicted_roll),
            "predicted_roll_rate": plan.predicted_roll_rate,
        })
        if plan.has_stroke:
            out.update(_check(plan))
    if args.json:
        print(json.dumps(out, indent=2, allow_nan=True))
    else:
        width = max(map(len, out))
        for key, value in out.items():
            print(f"{key:<{width}}  {value:.6g}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    return status
