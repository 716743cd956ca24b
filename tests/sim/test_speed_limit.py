"""The sim's wing speed limit (issue 24 item 9), without ROS: the one source of the rig's speed limit, a streamed
step moved at that speed, and planned strokes: within the limit flown exactly as without it, beyond it slowed and
counted. (Over DDS, from /joint_states: tests/test_sim_node.py.)"""
from __future__ import annotations

import math
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import yaml

from rollflap_ros.domain.limits import WING_MAX_SPEED, WING_RANGE, JointLimits
from rollflap_ros.domain.outcome import StrokeTicket
from rollflap_ros.domain.stroke import Stroke
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.model.params import ModelParams
from rollflap_ros.sim.flight import RigFlight
from rollflap_ros.sim.rig import RigSimulator
from rollflap_ros.sim.servo import IdealServo, LagServo

LAUNCH = Path(__file__).resolve().parents[2] / "launch_scripts"
WING_JOINTS = ("right_wing_flap", "left_wing_flap")
DT = 1e-3  # the sim's default physics step [s]


def flight(*, max_speed: float | None = WING_MAX_SPEED, servo=IdealServo, trial_from_rest: bool = True) -> RigFlight:
    return RigFlight(rig=RigSimulator(params=ModelParams(c_star=1.0), stroke_duration=0.1), servo_right=servo(),
                     servo_left=servo(), limits=JointLimits(*WING_RANGE, max_speed=max_speed),
                     trial_from_rest=trial_from_rest, settle_time=0.0)


# ---- the one source ------------------------------------------------------------------------------------------------

def test_the_urdf_the_rig_calibration_the_parameters_file_and_the_sim_defaults_carry_the_one_speed_limit():
    robot = ElementTree.parse(LAUNCH / "rollflap_rig.urdf").getroot()
    velocities = {joint.get("name"): float(joint.find("limit").get("velocity"))
                  for joint in robot.iter("joint") if joint.get("name") in WING_JOINTS}
    assert velocities == dict.fromkeys(WING_JOINTS, WING_MAX_SPEED)
    calibration = load_calibration(LAUNCH / "calibration" / "rig.yaml")
    assert [joint.max_speed for joint in calibration.joints] == [WING_MAX_SPEED] * 2
    params = yaml.safe_load((LAUNCH / "rollflap.yaml").read_text())["/**"]["ros__parameters"]
    assert params["wing_max_speed"] == params["servo_max_speed"] == WING_MAX_SPEED
    sim_node = pytest.importorskip("rollflap_ros.sim_node")  # needs rclpy
    defaults = {p.name: p.default for p in sim_node.SIM_PARAMS}
    assert defaults["wing_max_speed"] == defaults["servo_max_speed"] == WING_MAX_SPEED


def test_the_largest_default_stroke_is_within_the_rigs_speed_limit():
    # Both profiles peak at 2 * sweep / t_f: at the planner's default max_sweep (160 deg) and t_f (0.1 s), 55.9 rad/s.
    assert 2.0 * math.radians(160.0) / 0.1 < WING_MAX_SPEED


# ---- a streamed step -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("servo", [IdealServo, lambda: LagServo(time_constant=0.005, max_speed=1e4, max_accel=1e8)],
                         ids=["ideal", "lag"])
def test_a_streamed_step_moves_the_wings_no_faster_than_the_limit_and_counts_once(servo):
    rig = flight(servo=servo)
    rig.stream(right=1.5, left=0.5)
    wings = [rig.wings]
    for _ in range(200):
        rig.tick(dt=DT)
        wings.append(rig.wings)
    speeds = np.abs(np.diff(np.array(wings), axis=0)) / DT
    assert speeds.max() <= WING_MAX_SPEED * (1 + 1e-9)
    assert wings[-1] == pytest.approx((1.5, 0.5), abs=1e-6)
    if servo is IdealServo:  # the setpoints themselves: 1.5 rad at 60 rad/s is 25 ticks, not one
        assert speeds[:, 0].max() == pytest.approx(WING_MAX_SPEED)
        assert wings[24][0] < 1.5 and wings[25][0] == pytest.approx(1.5)
    # One pair, shortened at 25 ticks: rate-limited once (as the driver counts a held, re-sent pair).
    assert (rig.limiter.nonfinite_count, rig.limiter.angle_clamp_count, rig.limiter.rate_limit_count) == (0, 0, 1)


def test_a_new_streamed_pair_counts_again_and_a_bad_one_stops_the_wings_where_they_are():
    rig = flight()
    rig.stream(right=1.5, left=1.5)
    for _ in range(5):
        rig.tick(dt=DT)
    assert rig.wings == pytest.approx((5 * WING_MAX_SPEED * DT,) * 2)
    rig.stream(right=math.nan, left=1.0)  # rejected: both wings hold their last good angle
    for _ in range(5):
        rig.tick(dt=DT)
    assert rig.wings == pytest.approx((5 * WING_MAX_SPEED * DT,) * 2)
    rig.stream(right=-1.0, left=0.3)  # clamped to WING_RANGE[0], then moved there at the limit
    for _ in range(50):
        rig.tick(dt=DT)
    assert rig.wings == pytest.approx((WING_RANGE[0], 0.3))
    assert (rig.limiter.nonfinite_count, rig.limiter.angle_clamp_count, rig.limiter.rate_limit_count) == (1, 1, 2)


# ---- planned strokes -----------------------------------------------------------------------------------------------

def fly(rig: RigFlight, stroke: Stroke):
    rig.queue(StrokeTicket(stroke=stroke))
    wings, outcome = [rig.wings], None
    while outcome is None:
        outcome = rig.tick(dt=DT)
        wings.append(rig.wings)
    return outcome, np.array(wings)


@pytest.mark.parametrize("peak", [0.05, 0.3, 0.5, 0.7])
@pytest.mark.parametrize("profile", ["triangular", "smooth"])
@pytest.mark.parametrize("duration", [0.1, 2.0 * 2.79 / WING_MAX_SPEED], ids=["default", "at-the-limit"])
def test_a_stroke_within_the_limit_flies_exactly_as_without_it(profile, duration, peak):
    """The limiter must not bend a stroke that keeps to the limit, not even one whose peak speed is the limit
    itself (the planner's sweep cap max_wing_speed * t_f / 2) nor the femtosecond sub-steps where a kink lies next
    to a tick's end (bent there by rounding, the stroke would lose its planned rates and fly up to 0.4 deg
    otherwise): same roll, same wings, nothing counted."""
    sweep = WING_MAX_SPEED * duration / 2.0 if duration < 0.1 else math.radians(160.0)
    stroke = Stroke(profile=profile, sweep_right=sweep, sweep_left=0.8 * sweep, peak_right=peak, peak_left=1 - peak,
                    duration=duration)
    limited, free = fly(flight(), stroke), fly(flight(max_speed=None), stroke)
    assert limited[0].setpoints_rate_limited == 0 and limited[0].setpoints_clamped == 0
    assert limited[0].flown_roll == free[0].flown_roll and limited[0].final_roll_rate == free[0].final_roll_rate
    assert np.array_equal(limited[1], free[1])


def test_a_stroke_faster_than_the_limit_is_slowed_and_its_outcome_counts_the_slowed_pairs():
    duration = 0.05  # 2 * 2.5 / 0.05 = 100 rad/s at the peak
    stroke = Stroke(profile="triangular", sweep_right=2.5, sweep_left=2.5, peak_right=0.5, peak_left=0.5,
                    duration=duration)
    outcome, wings = fly(flight(), stroke)
    speeds = np.abs(np.diff(wings, axis=0)) / DT
    assert speeds.max() <= WING_MAX_SPEED * (1 + 1e-9)
    assert outcome.setpoints_rate_limited > 0 and outcome.status == "flown"
    free, _ = fly(flight(max_speed=None), stroke)
    assert free.setpoints_rate_limited == 0 and abs(free.flown_roll) >= abs(outcome.flown_roll) - 1e-12


def test_the_way_back_to_the_start_pose_keeps_to_the_limit_whatever_preposition_speed_asks():
    rig = flight(trial_from_rest=False)
    rig.preposition_speed = 100.0  # the parameter's top, above the rig's limit
    rig.stream(right=2.0, left=2.0)
    for _ in range(100):
        rig.tick(dt=DT)
    stroke = Stroke(profile="triangular", sweep_right=0.5, sweep_left=0.5, peak_right=0.5, peak_left=0.5,
                    duration=0.1)
    rig.queue(StrokeTicket(stroke=stroke))
    wings = [rig.wings]
    for _ in range(60):
        rig.tick(dt=DT)
        wings.append(rig.wings)
    speeds = np.abs(np.diff(np.array(wings), axis=0)) / DT
    assert speeds.max() <= WING_MAX_SPEED * (1 + 1e-9)
