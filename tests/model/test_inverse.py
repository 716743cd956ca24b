"""The inverse solve against independent truth: the adaptive reference integrator and the reference zero-momentum solve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.inverse import MAX_TRAJECTORY_POINTS, PlannerLimits, PlannerPolicy, RollPlanner, trajectory_rate
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.zero_momentum import solve_peak_times_reference

ROLL_TOL = math.radians(0.01)  # rad, the planner's promise on ψ(t_f)
RATE_TOL = 1e-6  # dψ/dτ at t_f

CASES = {
    "tri-plain": dict(params=ModelParams(c_star=1.0), profile="triangular"),
    "smooth-inertia-speed": dict(params=ModelParams(c_star=2.0, i_star=0.3, u_star=1.5), profile="smooth"),
    "tri-inertia-speed": dict(params=ModelParams(c_star=0.6, i_star=0.1, u_star=2.5), profile="triangular"),
    "smooth-stiff": dict(params=ModelParams(c_star=5.0, i_star=0.05), profile="smooth"),
}
REFERENCE_DURATION = 0.1


@pytest.fixture(scope="module")
def planners():
    return {name: RollPlanner(reference_duration=REFERENCE_DURATION, **kw) for name, kw in CASES.items()}


def reference(plan):
    """ψ(t_f) [rad] and dψ/dτ(t_f) of a plan's stroke by the adaptive reference integrator."""
    traj = simulate(params=plan.params, profile=plan.profile, sweep_right=plan.sweep_right,
                    sweep_left=plan.sweep_left, peak_right=plan.peak_right, peak_left=plan.peak_left, n_eval=2)
    return traj.roll_final, traj.roll_rate_final


def assert_within_limits(plan, *, max_sweep=math.radians(160.0), peak_min=0.05):
    assert 0.0 <= plan.sweep_right <= max_sweep + 1e-12 and 0.0 <= plan.sweep_left <= max_sweep + 1e-12
    for p in (plan.peak_right, plan.peak_left):
        assert peak_min - 1e-12 <= p <= 1.0 - peak_min + 1e-12


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("duration", [REFERENCE_DURATION, 0.17])
def test_inverse_matches_reference_integrator(planners, name, duration):
    planner = planners[name]
    low, high = planner.reachable_range(stroke_duration=duration)
    assert low < -math.radians(20.0) and high > math.radians(20.0)
    rng = np.random.default_rng(abs(hash((name, duration))) % 2**32)
    # Both ends of the range are included on purpose: near them the policy has widened the mean sweep.
    for roll in [*rng.uniform(low, high, 5), 0.999 * low, 0.999 * high, 0.0]:
        plan = planner.plan(roll=roll, stroke_duration=duration)
        assert plan.feasible, plan.reason
        assert plan.params.u_star == pytest.approx(CASES[name]["params"].u_star * duration / REFERENCE_DURATION)
        assert_within_limits(plan)
        final_roll, final_rate = reference(plan)
        assert abs(final_roll - roll) <= ROLL_TOL, (roll, final_roll)
        assert abs(final_rate) <= RATE_TOL, final_rate
        assert plan.predicted_roll == pytest.approx(roll, abs=1e-9)


def test_policy_holds_the_nominal_mean_sweep_until_it_must_widen(planners):
    planner = RollPlanner(reference_duration=0.1, **CASES["tri-plain"],
                          policy=PlannerPolicy(widen=False))
    _, line_top = planner.reachable_range(stroke_duration=0.1)
    widened = planners["tri-plain"]
    _, top = widened.reachable_range(stroke_duration=0.1)
    assert top > line_top + math.radians(5.0)
    inside = widened.plan(roll=0.7 * line_top, stroke_duration=0.1)
    assert (inside.sweep_right + inside.sweep_left) / 2 == pytest.approx(math.radians(90.0), abs=1e-12)
    beyond = widened.plan(roll=0.5 * (line_top + top), stroke_duration=0.1)
    assert beyond.feasible and (beyond.sweep_right + beyond.sweep_left) / 2 > math.radians(90.0)


@pytest.mark.parametrize("widen", [False, True])
def test_reach_boundary(widen):
    planner = RollPlanner(reference_duration=0.1, params=ModelParams(c_star=1.0, i_star=0.1, u_star=1.0),
                          policy=PlannerPolicy(widen=widen))
    low, high = planner.reachable_range(stroke_duration=0.1)
    assert low == pytest.approx(-high, rel=1e-9)  # mirror rule: swapping the wings flips the roll
    assert planner.plan(roll=high - 1e-7, stroke_duration=0.1).feasible
    outside = planner.plan(roll=high + math.radians(0.05), stroke_duration=0.1)
    assert not outside.feasible and outside.reason.startswith("out of reach: requested")
    assert f"[{math.degrees(low):.1f}, {math.degrees(high):.1f}] deg" in outside.reason
    assert outside.predicted_roll == pytest.approx(high, abs=1e-12)
    final_roll, final_rate = reference(outside)
    assert abs(final_roll - high) <= ROLL_TOL and abs(final_rate) <= RATE_TOL
    assert_within_limits(outside)
    # Independent check that the edge is real: the reference zero-momentum solve finds no admissible peak time for
    # a slightly larger differential sweep at the same mean sweep, and one for a slightly smaller one.
    mean, diff = (outside.sweep_right + outside.sweep_left) / 2, (outside.sweep_left - outside.sweep_right) / 2
    at_cap = outside.sweep_left >= math.radians(160.0) - 1e-9
    if not at_cap:
        for step, expect in ((-2e-3, True), (2e-3, False)):
            sol = solve_peak_times_reference(params=outside.params, profile="triangular", sweep_right=mean - diff - step,
                                             sweep_left=mean + diff + step, peak_min=0.05)
            assert bool(sol.feasible) is expect


@pytest.mark.parametrize("roll", [math.nan, math.inf, -math.inf, 3.5, -100.0])
def test_invalid_requests_answer_without_a_stroke(planners, roll):
    plan = planners["tri-plain"].plan(roll=roll, stroke_duration=0.1)
    assert not plan.feasible and "requested roll" in plan.reason
    assert math.isnan(plan.predicted_roll) and math.isnan(plan.sweep_right) and not plan.has_stroke


@pytest.mark.parametrize("duration", [0.0, -0.1, math.nan, math.inf, 1e9, 1e-9, 10.5, 0.004])
def test_invalid_stroke_duration_is_infeasible(planners, duration):
    plan = planners["tri-plain"].plan(roll=0.2, stroke_duration=duration)
    assert not plan.feasible and "stroke_duration" in plan.reason and not plan.has_stroke
    with pytest.raises(ValueError, match="stroke_duration"):
        planners["tri-plain"].reachable_range(stroke_duration=duration)


@pytest.mark.parametrize("kwargs, name", [
    (dict(limits=PlannerLimits(max_sweep=math.radians(80.0))), "nominal_sweep"),
    (dict(reference_duration=0.0), "reference_duration"),
    (dict(profile="square"), "profile"),
])
def test_bad_configuration_raises_naming_the_parameter(kwargs, name):
    args = dict(params=ModelParams(c_star=1.0), reference_duration=0.1) | kwargs
    with pytest.raises(ValueError, match=name):
        RollPlanner(**args)


@pytest.mark.parametrize("factory, name", [
    (lambda: PlannerLimits(peak_time_min=0.5), "peak_time_min"),
    (lambda: PlannerLimits(max_sweep=-1.0), "max_sweep"),
    (lambda: PlannerLimits(max_wing_speed=0.0), "max_wing_speed"),
    (lambda: PlannerLimits(max_wing_accel=math.nan), "max_wing_accel"),
    (lambda: PlannerPolicy(rule="random"), "rule"),
    (lambda: PlannerPolicy(nominal_sweep=0.0), "nominal_sweep"),
])
def test_bad_limits_and_policy_raise(factory, name):
    with pytest.raises(ValueError, match=name):
        factory()


def test_deterministic_and_u0_independent_of_duration(planners):
    again = RollPlanner(reference_duration=REFERENCE_DURATION, **CASES["tri-plain"])
    first = planners["tri-plain"].plan(roll=0.4, stroke_duration=0.1)
    assert again.plan(roll=0.4, stroke_duration=0.1) == first
    # At U = 0 the dimensionless problem does not involve t_f at all.
    slow = again.plan(roll=0.4, stroke_duration=0.4)
    assert (slow.sweep_right, slow.peak_left) == (first.sweep_right, first.peak_left)


def test_wing_speed_and_acceleration_limits_are_respected():
    duration, speed, accel = 0.1, 40.0, 2500.0
    planner = RollPlanner(params=ModelParams(c_star=1.0, i_star=0.1), profile="smooth", reference_duration=duration,
                          limits=PlannerLimits(max_wing_speed=speed, max_wing_accel=accel))
    low, high = planner.reachable_range(stroke_duration=duration)
    assert high > 0.1
    for roll in np.linspace(low, high, 7):
        plan = planner.plan(roll=roll, stroke_duration=duration)
        assert plan.feasible, plan.reason
        _, _, _, qd_r, qd_l, qdd_r, qdd_l = plan.sample(rate_hz=20000.0)
        assert max(np.abs(qd_r).max(), np.abs(qd_l).max()) <= speed * (1 + 1e-9)
        assert max(np.abs(qdd_r).max(), np.abs(qdd_l).max()) <= accel * (1 + 1e-9)
        final_roll, final_rate = reference(plan)
        assert abs(final_roll - roll) <= ROLL_TOL and abs(final_rate) <= RATE_TOL
    # The limits cost reach, and the answer says so.
    _, free_high = RollPlanner(params=ModelParams(c_star=1.0, i_star=0.1), profile="smooth",
                               reference_duration=duration).reachable_range(stroke_duration=duration)
    assert high < free_high
    assert not planner.plan(roll=free_high, stroke_duration=duration).feasible


def test_sample_covers_the_stroke_in_si_units(planners):
    plan = planners["smooth-inertia-speed"].plan(roll=-0.3, stroke_duration=0.1)
    t, q_r, q_l, qd_r, qd_l, qdd_r, qdd_l = plan.sample(rate_hz=1000.0)
    assert t[0] == 0.0 and t[-1] == pytest.approx(0.1) and np.all(np.diff(t) <= 1e-3 + 1e-12)
    assert (q_r[0], q_l[0]) == (0.0, 0.0)
    assert q_r[-1] == pytest.approx(plan.sweep_right) and q_l[-1] == pytest.approx(plan.sweep_left)
    # Rates in rad/s: their time integral is the sweep (trapezoid on a smooth profile).
    assert np.trapezoid(qd_l, t) == pytest.approx(plan.sweep_left, rel=1e-4)
    assert abs(qd_r[0]) + abs(qd_r[-1]) < 1e-12
    with pytest.raises(ValueError, match="rate_hz"):
        plan.sample(rate_hz=0.0)


# --- issue 13 item 4: limits that leave no stroke are out of reach, with the reason (they raised before)
@pytest.mark.parametrize("speed", [8.0, 5.0])  # the shipped Maestro and Dynamixel calibrations' max_speed [rad/s]
@pytest.mark.parametrize("duration", [0.1, 0.15, 0.2])
def test_a_speed_limit_that_leaves_no_differential_sweep_is_out_of_reach_with_the_reason(speed, duration):
    planner = RollPlanner(params=ModelParams(c_star=1.0), limits=PlannerLimits(max_wing_speed=speed),
                          reference_duration=0.1)
    assert planner.reachable_range(stroke_duration=duration) == (0.0, 0.0)
    cap = speed * duration / 2
    for roll in (0.2, -0.5):
        plan = planner.plan(roll=roll, stroke_duration=duration)
        assert not plan.feasible
        assert plan.reason.startswith("out of reach: requested"), plan.reason
        limit = f"max_wing_speed {speed:g} rad/s allows sweeps up to {math.degrees(cap):.1f} deg at t_f = {duration:g} s"
        assert limit in plan.reason and "reachable [0.0, 0.0] deg" in plan.reason
        assert f"longer than {2 * math.radians(90.0) / speed:.3g} s" in plan.reason  # where the cap is nominal_sweep
        # The nearest reachable stroke is the symmetric one: no roll, within the speed limit.
        assert plan.has_stroke and plan.sweep_right == plan.sweep_left == pytest.approx(cap)
        assert plan.predicted_roll == 0.0
    level = planner.plan(roll=0.0, stroke_duration=duration)
    assert level.feasible and level.sweep_right == level.sweep_left and level.peak_right == level.peak_left == 0.5
    assert abs(reference(level)[0]) <= ROLL_TOL and abs(reference(level)[1]) <= RATE_TOL
    _, _, _, qd_r, qd_l, _, _ = level.sample(rate_hz=10000.0)
    assert max(np.abs(qd_r).max(), np.abs(qd_l).max()) <= speed * (1 + 1e-9)


def test_the_same_speed_limit_flies_longer_strokes():
    planner = RollPlanner(params=ModelParams(c_star=1.0), limits=PlannerLimits(max_wing_speed=5.0),
                          reference_duration=0.1)
    low, high = planner.reachable_range(stroke_duration=1.0)
    assert high > math.radians(10.0) and low < -math.radians(10.0)
    plan = planner.plan(roll=0.5 * high, stroke_duration=1.0)
    assert plan.feasible, plan.reason
    _, _, _, qd_r, qd_l, _, _ = plan.sample(rate_hz=10000.0)
    assert max(np.abs(qd_r).max(), np.abs(qd_l).max()) <= 5.0 * (1 + 1e-9)


def test_max_sweep_equal_to_the_nominal_sweep_leaves_only_the_level_stroke():
    planner = RollPlanner(params=ModelParams(c_star=1.0), limits=PlannerLimits(max_sweep=math.radians(90.0)),
                          reference_duration=0.1)
    assert planner.reachable_range(stroke_duration=0.1) == (0.0, 0.0)
    plan = planner.plan(roll=0.3, stroke_duration=0.1)
    assert not plan.feasible and "max_sweep 90.0 deg" in plan.reason and "nominal_sweep below max_sweep" in plan.reason
    assert planner.plan(roll=0.0, stroke_duration=0.1).feasible


def test_an_acceleration_limit_that_leaves_no_peak_time_is_out_of_reach_with_the_reason():
    planner = RollPlanner(params=ModelParams(c_star=1.0), limits=PlannerLimits(max_wing_accel=50.0),
                          reference_duration=0.1)
    assert planner.reachable_range(stroke_duration=0.1) == (0.0, 0.0)
    for roll in (0.0, 0.2):
        plan = planner.plan(roll=roll, stroke_duration=0.1)
        assert not plan.feasible and not plan.has_stroke
        assert plan.reason.startswith("out of reach") and "max_wing_accel 50 rad/s^2 allows no stroke" in plan.reason
    # The reason's way out holds: past the duration it names, there are strokes again.
    longer = float(plan.reason.split("a stroke longer than ")[1].split(" s")[0])
    assert planner.reachable_range(stroke_duration=1.5 * longer)[1] > 0.0


# --- issue 13 item 6: a pinned reference table, a real LRU, and builds off the answering path
def _limited(**kwargs):
    """A planner whose every stroke duration needs its own table (the speed limit depends on t_f), cheap to build."""
    return RollPlanner(params=ModelParams(c_star=1.0), limits=PlannerLimits(max_wing_speed=35.0),
                       reference_duration=0.1, **kwargs)


def test_the_cache_is_lru_and_never_evicts_the_reference_duration():
    planner = _limited(cache_size=2)
    built = lambda: planner.counters().tables_built  # noqa: E731
    assert built() == 1  # the reference duration's, at construction
    for duration in (0.11, 0.12):
        assert planner.plan(roll=0.1, stroke_duration=duration).feasible
    assert built() == 3
    assert planner.plan(roll=0.1, stroke_duration=0.11).feasible  # 0.11 is now the most recently used
    assert planner.plan(roll=0.1, stroke_duration=0.13).feasible  # evicts 0.12, the least recently used
    assert built() == 4 and planner.counters().tables_cached == 2
    assert planner.plan(roll=0.1, stroke_duration=0.11).feasible and built() == 4  # kept
    assert planner.plan(roll=0.1, stroke_duration=0.1).feasible and built() == 4  # pinned, never rebuilt
    assert planner.plan(roll=0.1, stroke_duration=0.12).feasible and built() == 5  # evicted before


def test_background_builds_never_block_an_answer_and_the_queue_is_bounded():
    planner = _limited(background_builds=True, build_queue_size=2)
    try:
        first = planner.plan(roll=0.1, stroke_duration=0.11)
        assert not first.feasible and not first.has_stroke
        assert "table for t_f = 0.11 s is being built" in first.reason and "retry" in first.reason
        assert "being built" in planner.plan(roll=0.1, stroke_duration=0.12).reason
        full = planner.plan(roll=0.1, stroke_duration=0.13)
        assert full.reason.startswith("table build queue full") and "retry" in full.reason, full.reason
        # While those builds are waiting, the built (reference) duration is answered at once.
        assert planner.counters().builds_waiting >= 1
        assert planner.plan(roll=0.1, stroke_duration=0.1).feasible
        assert planner.counters().builds_waiting >= 1  # ... and was not queued behind them
        assert planner.wait_for_builds(timeout=120.0)
        counters = planner.counters()
        assert (counters.builds_queued, counters.builds_refused, counters.tables_built) == (2, 1, 3)
        for duration in (0.11, 0.12):
            assert planner.plan(roll=0.1, stroke_duration=duration).feasible
        assert "being built" in planner.plan(roll=0.1, stroke_duration=0.13).reason  # room again: queued now
    finally:
        planner.close()
    assert "shutting down" in planner.plan(roll=0.1, stroke_duration=0.14).reason


# --- issue 13 item 9: a bounded answer
@pytest.mark.parametrize("duration, rate, points", [(0.1, 500.0, 51), (10.0, 500.0, 1001), (10.0, 20000.0, 1001),
                                                    (0.1, 20000.0, 1001), (0.005, 20000.0, 101), (1.0, 1000.0, 1001)])
def test_the_trajectory_rate_is_lowered_so_that_a_stroke_has_at_most_max_points(planners, duration, rate, points):
    plan = planners["tri-plain"].plan(roll=0.2, stroke_duration=duration)
    assert plan.feasible, plan.reason
    t, q_r, *_ = plan.sample(rate_hz=trajectory_rate(stroke_duration=duration, rate_hz=rate))
    assert t.size == points <= MAX_TRAJECTORY_POINTS
    assert t[-1] == pytest.approx(duration) and q_r[-1] == pytest.approx(plan.sweep_right)
    with pytest.raises(ValueError, match="max_points"):
        trajectory_rate(stroke_duration=duration, rate_hz=rate, max_points=1)
