"""The planner over its whole parameter space: plan() answers every request, the table solver refuses what it cannot
solve, and stiff models get the RK4 steps they need (checked against the adaptive reference integrator)."""

from __future__ import annotations

import math
import os
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.inverse import RollPlanner
from rollflap_ros.model.plan import RollPlan
from rollflap_ros.model import inverse, reach
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.reach import MAX_STEPS, N_STEPS, STIFFNESS_PER_STEP, steps_for, stiffness
from rollflap_ros.planner_node import PLANNER_PARAMS, planner_from

ROLL_TOL = math.radians(0.01)
RATE_TOL = 1e-6
SPECS = {spec.name: spec for spec in PLANNER_PARAMS}

# Requests a peer can send: finite and not, in range and far outside it.
HOSTILE = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, 0.0, -0.0, -1.0, 1e9, 5e-324]


def _value(spec):
    """A strategy for one parameter over exactly the range (or the choices) the node declares for it."""
    if spec.choices:
        return st.sampled_from(spec.choices)
    if isinstance(spec.default, bool):
        return st.booleans()
    return st.floats(min_value=spec.low, max_value=spec.high, allow_nan=False, allow_infinity=False)


PARAM_VALUES = st.fixed_dictionaries({name: _value(spec) for name, spec in SPECS.items()})
ROLLS = st.one_of(st.sampled_from(HOSTILE), st.floats(min_value=-math.pi, max_value=math.pi),
                  st.floats(allow_nan=True, allow_infinity=True))
# Stroke durations of a request: the planner's own, one other in range (each in-range duration costs a table build,
# so an example asks for at most two), or anything else a peer can put in a float64.
DURATIONS = st.one_of(st.sampled_from(["reference", "other"]), st.sampled_from(HOSTILE + [0.004999, 10.000001]),
                      st.floats(allow_nan=True, allow_infinity=True).filter(lambda d: not 0.005 <= d <= 10.0))


def check_answer(planner: RollPlanner, plan: RollPlan, *, values: dict) -> None:
    """What every answer promises: a RollPlan, a reason exactly when infeasible, no defect, and limits held."""
    assert isinstance(plan, RollPlan)
    assert not plan.reason.startswith("internal error"), plan.reason
    assert plan.feasible == (plan.reason == ""), plan.reason
    if plan.feasible:
        assert plan.has_stroke
        assert plan.predicted_roll == pytest.approx(plan.requested_roll, abs=1e-9)
        cap = values["max_sweep"]
        if values["max_wing_speed"]:
            cap = min(cap, values["max_wing_speed"] * plan.stroke_duration / 2)
        assert -1e-12 <= plan.sweep_right <= cap + 1e-9 and -1e-12 <= plan.sweep_left <= cap + 1e-9
        for p in (plan.peak_right, plan.peak_left):
            assert values["peak_time_min"] - 1e-9 <= p <= 1 - values["peak_time_min"] + 1e-9
        _, _, _, qd_r, qd_l, qdd_r, qdd_l = plan.sample(rate_hz=200.0 / plan.stroke_duration)
        if values["max_wing_speed"]:
            assert max(np.abs(qd_r).max(), np.abs(qd_l).max()) <= values["max_wing_speed"] * (1 + 1e-9)
        if values["max_wing_accel"]:
            assert max(np.abs(qdd_r).max(), np.abs(qdd_l).max()) <= values["max_wing_accel"] * (1 + 1e-9)
    elif plan.has_stroke:  # the nearest reachable stroke of an out-of-reach request
        assert plan.reason.startswith("out of reach"), plan.reason


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("ROLLFLAP_PROPERTY_EXAMPLES", "6")), deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(values=PARAM_VALUES, requests=st.lists(st.tuples(ROLLS, DURATIONS), min_size=1, max_size=5),
       other=st.floats(min_value=0.005, max_value=10.0))
def test_plan_answers_every_request_over_the_whole_parameter_space(values, requests, other):
    # The real solver, cheaper: half the RK4 steps (and half the most, so a model is refused as too stiff at half the
    # stiffness; the stiffness per step is the real one), fewer spline nodes and scan points. Same code paths, about
    # three times faster; the property is about answering every request, accuracy is tested elsewhere. More
    # examples: ROLLFLAP_PROPERTY_EXAMPLES=200.
    with mock.patch.object(reach, "N_NODES", 9), mock.patch.object(reach, "N_SCAN", 8), \
            mock.patch.object(reach, "N_STEPS", reach.N_STEPS // 2), \
            mock.patch.object(reach, "MAX_STEPS", reach.MAX_STEPS // 2), \
            mock.patch.object(inverse, "MAX_STEPS", reach.MAX_STEPS // 2):
        try:
            planner = planner_from(values)
        except ValueError as error:  # the one combination the node rejects: nominal_sweep above max_sweep
            assert values["nominal_sweep"] > values["max_sweep"], error
            return
        named = {"reference": values["stroke_duration"], "other": other}
        for roll, duration in [*requests, (0.0, "reference"), (0.3, "reference"), (-1.0, "other")]:
            duration = named.get(duration, duration) if isinstance(duration, str) else duration
            check_answer(planner, planner.plan(roll=roll, stroke_duration=duration), values=values)


@pytest.fixture(scope="module")
def plain():
    return RollPlanner(params=ModelParams(c_star=1.0), reference_duration=0.1)


@pytest.mark.parametrize("roll, duration", [(r, d) for r in (math.nan, 1e300, 0.2) for d in HOSTILE + [1e-9, 1e4]])
def test_hostile_requests_get_an_infeasible_answer_without_a_stroke(plain, roll, duration):
    plan = plain.plan(roll=roll, stroke_duration=duration)
    assert not plan.feasible and not plan.has_stroke
    assert "stroke_duration" in plan.reason or "requested roll" in plan.reason, plan.reason


@pytest.mark.parametrize("roll, duration", [(object(), 0.1), ("abc", 0.1), (0.2, None), (10**400, 0.1)],
                         ids=["object", "text", "none", "huge-int"])
def test_requests_that_are_not_numbers_are_answered(plain, roll, duration):
    plan = plain.plan(roll=roll, stroke_duration=duration)
    assert isinstance(plan, RollPlan) and not plan.feasible and plan.reason
    assert not plan.reason.startswith("internal error"), plan.reason


def test_steps_grow_with_stiffness_and_stop_at_the_solver_limit():
    plain = ModelParams(c_star=1.0)
    assert steps_for(params=plain, sweep_cap=math.radians(160.0)) == N_STEPS
    stiff = ModelParams(c_star=50.0)
    n = steps_for(params=stiff, sweep_cap=math.radians(160.0))
    assert N_STEPS < n <= MAX_STEPS
    assert stiffness(params=stiff, sweep_cap=math.radians(160.0)) / n <= STIFFNESS_PER_STEP
    assert steps_for(params=ModelParams(c_star=100.0, u_star=1e5), sweep_cap=1.0) is None
    assert steps_for(params=ModelParams(c_star=1.0, i_star=0.0, u_star=0.0), sweep_cap=math.nan) is None


def test_a_model_too_stiff_for_the_solver_is_refused_with_the_reason_at_once():
    # U = 50 at the shortest duration: U = 1e5 at 10 s. The node's parameter ranges allow it.
    planner = RollPlanner(params=ModelParams(c_star=100.0, u_star=50.0), reference_duration=0.005)
    for duration in (0.005, 10.0):
        plan = planner.plan(roll=0.2, stroke_duration=duration)
        assert not plan.feasible and not plan.has_stroke
        assert plan.reason.startswith("cannot plan") and "too stiff" in plan.reason, plan.reason
    assert planner.counters().tables_built == 0  # refused from the stiffness bound, no build attempted
    with pytest.raises(ValueError, match="too stiff"):
        planner.reachable_range(stroke_duration=0.005)


@pytest.mark.slow
@pytest.mark.parametrize("params, duration", [
    (ModelParams(c_star=1.0, u_star=1.5), 9.9),  # issue 13 item 4: U scaled to 148.5 raised at 192 steps
    (ModelParams(c_star=60.0, i_star=0.1), 0.1),  # C* beyond where 192 steps blow up
])
def test_stiff_models_get_more_steps_and_stay_within_the_reference(params, duration):
    planner = RollPlanner(params=params, reference_duration=0.1)
    low, high = planner.reachable_range(stroke_duration=duration)
    assert high > math.radians(5.0) and low < -math.radians(5.0)
    for roll in (0.5 * high, 0.99 * low):
        plan = planner.plan(roll=roll, stroke_duration=duration)
        assert plan.feasible, plan.reason
        # rtol 1e-8: on this stiff a model Radau at 1e-8 agrees with 1e-10 to about 1e-15 rad and 1e-15 rad/s (far
        # inside ROLL_TOL, RATE_TOL) in a third of the time.
        ref = simulate(params=plan.params, profile=plan.profile, sweep_right=plan.sweep_right,
                       sweep_left=plan.sweep_left, peak_right=plan.peak_right, peak_left=plan.peak_left, n_eval=2,
                       method="Radau", rtol=1e-8, atol=1e-10)
        assert abs(ref.roll_final - roll) <= ROLL_TOL and abs(ref.roll_rate_final) <= RATE_TOL
