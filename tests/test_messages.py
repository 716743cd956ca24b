"""rollflap_ros.messages: one place that knows the messages' layout. The DownstrokeProfile's stroke fields are what
both rigs fly; its trajectory must be those same kinematics, sampled (so a trajectory consumer flies what the rigs do).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rollflap_ros.messages import profile_msg, stroke_from_msg
from rollflap_ros.model.inverse import RollPlanner
from rollflap_ros.model.params import ModelParams


@pytest.mark.parametrize("profile, roll, duration", [("triangular", 0.3, 0.1), ("smooth", -0.5, 0.25)])
def test_the_trajectory_is_the_stroke_the_rigs_rebuild_from_the_profile_fields(profile, roll, duration):
    planner = RollPlanner(params=ModelParams(c_star=1.2, i_star=0.05), reference_duration=0.1, profile=profile)
    msg = profile_msg(planner.plan(roll=roll, stroke_duration=duration), command_id=3, trajectory_rate=500.0)
    stroke = stroke_from_msg(msg)  # what sim_node and driver_node fly
    points = msg.trajectory.points
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in points])
    assert t[0] == 0.0 and t[-1] == pytest.approx(duration, abs=1e-9) and len(points) == round(500 * duration) + 1
    q_r, q_l, rate_r, rate_l = stroke.wings(t=t)
    assert [p.positions[0] for p in points] == pytest.approx(q_r, abs=1e-12)
    assert [p.positions[1] for p in points] == pytest.approx(q_l, abs=1e-12)
    assert [p.velocities[0] for p in points] == pytest.approx(rate_r, abs=1e-9)
    assert [p.velocities[1] for p in points] == pytest.approx(rate_l, abs=1e-9)
    assert msg.trajectory.joint_names == ["right_wing_flap", "left_wing_flap"]
    assert math.isclose(points[-1].positions[0], msg.sweep_right, abs_tol=1e-12)


def test_a_planner_answer_reads_back_as_its_plan_and_a_cycle_profile_carries_the_return():
    from rollflap_ros.messages import cycle_profile, plan_from_profile, profile_msg, return_from_msg
    from rollflap_ros.model.inverse import PlannerLimits, PlannerPolicy, RollPlanner
    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.model.return_stroke import plan_return

    params = ModelParams(c_star=1.0)  # the planner's default model: its table is quick to build
    planner = RollPlanner(params=params, profile="triangular", limits=PlannerLimits(), policy=PlannerPolicy(),
                          reference_duration=0.1)
    plan = planner.plan(roll=math.radians(25.0), stroke_duration=0.1)
    msg = profile_msg(plan, command_id=7, trajectory_rate=500.0)
    assert plan_from_profile(msg) == plan
    back = plan_return(params=params, stroke_duration=0.1, profile=plan.profile, sweep_right=plan.sweep_right,
                       sweep_left=plan.sweep_left, duration=0.3)
    cycle = cycle_profile(msg, return_plan=back, command_id=0x40000003)
    assert cycle.command_id == 0x40000003 and msg.command_id == 7  # a copy; the answer is left alone
    assert math.isnan(msg.predicted_return_roll) and return_from_msg(msg) is None
    stroke = return_from_msg(cycle)
    assert (stroke.duration_right, stroke.duration_left) == (back.duration_right, back.duration_left)
    assert max(stroke.duration_right, stroke.duration_left) == pytest.approx(0.3)
    assert (cycle.predicted_return_roll, cycle.predicted_return_roll_rate) == (back.predicted_roll,
                                                                               back.predicted_roll_rate)
    assert len(cycle.trajectory.points) == len(msg.trajectory.points) > 0
