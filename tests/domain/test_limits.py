"""The one limit check both rigs share (rollflap_ros.domain.limits) and the one source of the rig's joint range."""
from __future__ import annotations

import math
from pathlib import Path
from xml.etree import ElementTree

import pytest
import yaml

from rollflap_ros.domain.limits import WING_RANGE, JointLimits, SetpointLimiter
from rollflap_ros.domain.outcome import StrokeTicket
from rollflap_ros.domain.stroke import Stroke
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.model.params import ModelParams
from rollflap_ros.sim.flight import RigFlight
from rollflap_ros.sim.rig import RigSimulator
from rollflap_ros.sim.servo import IdealServo

LAUNCH = Path(__file__).resolve().parents[2] / "launch_scripts"
WING_JOINTS = ("right_wing_flap", "left_wing_flap")


def counts(limiter: SetpointLimiter) -> tuple[int, int, int]:
    return (limiter.nonfinite_count, limiter.angle_clamp_count, limiter.rate_limit_count)


def test_a_pair_with_one_bad_angle_is_rejected_whole_and_counted_once():
    lim = SetpointLimiter(joints=(JointLimits(-1.0, 1.0), JointLimits(-1.0, 1.0)))
    lim.limit(right=0.3, left=-0.2)
    for bad in ((math.nan, 0.5), (0.5, math.inf), (-math.inf, math.nan)):
        out = lim.limit(right=bad[0], left=bad[1])
        assert (out.right, out.left) == (0.3, -0.2) and out.nonfinite and not out.angle_clamped
    assert counts(lim) == (3, 0, 0)


def test_clamped_and_rate_limited_count_once_per_pair_however_many_joints():
    joint = JointLimits(low=-1.0, high=1.0, max_speed=10.0)
    lim = SetpointLimiter(joints=(joint, joint))
    out = lim.limit(right=5.0, left=-5.0, dt=0.01)  # both clamped, both slowed to 0.1 rad
    assert (out.right, out.left) == pytest.approx((0.1, -0.1)) and out.angle_clamped and out.rate_limited
    assert counts(lim) == (0, 1, 1)
    out = lim.limit(right=0.15, left=-0.1, dt=0.01)  # neither
    assert not (out.angle_clamped or out.rate_limited) and counts(lim) == (0, 1, 1)
    out = lim.limit(right=0.9, left=-0.1, dt=1.0)  # one joint slowed; a long pause counts as 20 ms at most
    assert out.right == pytest.approx(0.15 + 10.0 * 0.02) and counts(lim) == (0, 1, 2)


def test_check_counts_a_pairs_angle_verdict_once_and_moves_nothing():
    joint = JointLimits(low=-1.0, high=1.0, max_speed=10.0)
    lim = SetpointLimiter(joints=(joint, joint))
    lim.limit(right=0.05, left=-0.05, dt=0.01)
    out = lim.check(right=5.0, left=0.5)
    assert (out.right, out.left, out.angle_clamped, out.rate_limited, out.nonfinite) == (1.0, 0.5, True, False, False)
    out = lim.check(right=math.nan, left=5.0)  # rejected whole: nothing else counted for it
    assert (out.right, out.left, out.nonfinite, out.angle_clamped) == (0.05, -0.05, True, False)
    out = lim.check(right=0.5, left=-1.0)  # on the limit: inside
    assert not (out.angle_clamped or out.nonfinite)
    assert counts(lim) == (1, 1, 0) and lim.last == (0.05, -0.05)


def test_counting_limits_as_always_and_counts_only_what_is_asked():
    joint = JointLimits(low=-1.0, high=1.0, max_speed=10.0)
    lim = SetpointLimiter(joints=(joint, joint))
    with lim.counting(nonfinite=False, angle_clamped=False, rate_limited=True):
        out = lim.limit(right=5.0, left=0.0, dt=0.01)  # clamped and slowed to 0.1 rad: only the slowing counts
        assert (out.right, out.angle_clamped, out.rate_limited) == (pytest.approx(0.1), True, True)
        assert lim.limit(right=math.nan, left=0.0, dt=0.01).nonfinite
    assert counts(lim) == (0, 0, 1)
    with pytest.raises(RuntimeError), lim.counting(nonfinite=False, angle_clamped=False, rate_limited=False):
        raise RuntimeError("the block fails")
    out = lim.limit(right=5.0, left=math.inf, dt=0.01)  # after the blocks (even a failed one): counted again
    assert out.nonfinite and counts(lim) == (1, 0, 1)
    lim.limit(right=5.0, left=0.0, dt=0.01)
    assert counts(lim) == (1, 1, 2)


def test_a_speed_limit_needs_dt_and_no_speed_limit_needs_none():
    limited = SetpointLimiter(joints=(JointLimits(-1.0, 1.0, max_speed=1.0),) * 2)
    with pytest.raises(ValueError, match="dt"):
        limited.limit(right=0.0, left=0.0)
    free = SetpointLimiter(joints=(JointLimits(-1.0, 1.0),) * 2)
    assert (free.limit(right=0.9, left=-0.9).right, free.last) == (0.9, (0.9, -0.9))  # no step bound
    with pytest.raises(ValueError):
        JointLimits(low=1.0, high=-1.0)
    with pytest.raises(ValueError):
        SetpointLimiter(joints=(JointLimits(0.5, 1.0),) * 2)  # the safe pose (0, 0) outside


def test_sim_and_hardware_count_the_same_setpoint_pairs_alike():
    """The same streamed pairs, through the sim's RigFlight and a rig backend's calibrated limiter: same counts."""
    calibration = load_calibration(LAUNCH / "calibration" / "rig.yaml")
    low, high = calibration.right.min_angle, calibration.right.max_angle
    flight = RigFlight(rig=RigSimulator(params=ModelParams(c_star=1.0), stroke_duration=0.1), servo_right=IdealServo(),
                       servo_left=IdealServo(), limits=JointLimits(low=low, high=high))
    hardware = calibration.limiter()
    # NaN/inf in one or both joints, out of range in one or both.
    pairs = [(0.01, 0.0), (math.nan, 0.02), (-0.5, 0.0), (-0.5, -0.5), (0.0, math.inf), (math.nan, math.nan),
             (0.02, 0.01), (high + 1.0, 0.0)]
    for right, left in pairs:
        flight.stream(right=right, left=left)
        hardware.limit(right=right, left=left, dt=0.002)  # the hardware's speed limit may also slow a pair
    assert counts(flight.limiter)[:2] == counts(hardware)[:2] == (3, 3)  # 3 pairs rejected, 3 clamped, on both


def test_a_stroke_result_counts_pairs_on_the_sim():
    flight = RigFlight(rig=RigSimulator(params=ModelParams(c_star=1.0), stroke_duration=0.1), servo_right=IdealServo(),
                       servo_left=IdealServo(), limits=JointLimits(low=-0.2, high=0.5))
    stroke = Stroke(profile="triangular", sweep_right=1.0, sweep_left=1.0, peak_right=0.5, peak_left=0.5,
                    duration=0.1)
    flight.queue(StrokeTicket(stroke=stroke))
    outcome = None
    while outcome is None:
        outcome = flight.tick(dt=1e-3)
    # Both wings pass 0.5 rad at the same samples: each such pair counts once, not twice.
    clamped = sum(1 for k in range(1, 101) if float(stroke.wings(t=k * 1e-3)[0]) > 0.5)
    assert outcome.setpoints_clamped == clamped > 0
    assert outcome.setpoints_rejected == outcome.setpoints_rate_limited == 0
    assert max(flight.wings) <= 0.5


# ---- one source of the rig's joint range --------------------------------------------------------------------------

def test_the_urdf_and_the_sim_defaults_carry_the_one_joint_range():
    robot = ElementTree.parse(LAUNCH / "rollflap_rig.urdf").getroot()
    for joint in robot.iter("joint"):
        if joint.get("name") in WING_JOINTS:
            limit = joint.find("limit")
            assert (float(limit.get("lower")), float(limit.get("upper"))) == WING_RANGE, joint.get("name")
    params = yaml.safe_load((LAUNCH / "rollflap.yaml").read_text())["/**"]["ros__parameters"]
    assert (params["wing_min"], params["wing_max"]) == WING_RANGE
    sim_node = pytest.importorskip("rollflap_ros.sim_node")  # needs rclpy
    defaults = {p.name: p.default for p in sim_node.SIM_PARAMS}
    assert (defaults["wing_min"], defaults["wing_max"]) == WING_RANGE


# Every calibration in launch_scripts/calibration/, not a list that a new file could miss.
CALIBRATIONS = sorted(path.name for path in (LAUNCH / "calibration").glob("*.yaml"))


def test_the_example_calibrations_are_found():
    assert {"rig.yaml", "maestro.yaml", "dynamixel.yaml"} <= set(CALIBRATIONS)


@pytest.mark.parametrize("name", CALIBRATIONS)
def test_every_example_calibration_carries_the_one_joint_range(name):
    # The servo examples are calibrations of other servos, but of the same rig: no exemption, -10 deg is
    # math.radians(-10) in each (written in full, YAML has no radians()), not a rounded -0.175.
    assert WING_RANGE[0] == math.radians(-10.0)
    for joint in load_calibration(LAUNCH / "calibration" / name).joints:
        assert joint.min_angle == pytest.approx(WING_RANGE[0], rel=0.0, abs=1e-12), joint.name
        assert joint.max_angle == pytest.approx(WING_RANGE[1], rel=0.0, abs=1e-12), joint.name
