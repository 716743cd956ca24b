import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings, strategies as st

from rollflap_ros.hardware.calibration import calibration_from_dict, load_calibration

# The installed example files are checked for validity only: they follow the package convention and may be re-tuned
# for the real prototype. Everything that asserts numbers uses the fixtures, whose values are derived in their headers.
EXAMPLES = Path(__file__).resolve().parents[2] / "launch_scripts" / "calibration"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


def raw_maestro():
    return yaml.safe_load((FIXTURES / "maestro.yaml").read_text())


@pytest.mark.parametrize("backend", ["maestro", "dynamixel", "rig"])
def test_example_files_are_valid_and_follow_the_package_convention(backend):
    cal = load_calibration(EXAMPLES / f"{backend}.yaml")  # validation: device_range, safe pose inside the limits
    assert cal.backend == backend
    assert [j.name for j in cal.joints] == ["right_wing_flap", "left_wing_flap"]
    # Joint angles from the stroke-start pose, down-stroke positive (docs/model.md): the safe pose is the start pose, and
    # every stroke the planner may send (0 .. 160 deg sweep) is inside the limits.
    assert cal.safe_pose == (0.0, 0.0)
    for joint in cal.joints:
        assert joint.min_angle < 0.0 and joint.max_angle >= math.radians(160.0) and joint.max_speed > 0.0
        for angle in (joint.min_angle, 0.0, math.radians(160.0), joint.max_angle):
            units = joint.to_device(angle)
            if cal.device_range is not None:
                assert cal.device_range[0] <= units <= cal.device_range[1]
            assert joint.from_device(units) == pytest.approx(angle, abs=1.0 / joint.scale)


@pytest.mark.parametrize("name", ["maestro", "dynamixel"])
def test_fixture_files_are_valid(name):
    assert load_calibration(FIXTURES / f"{name}.yaml").backend == name


def test_to_device_by_hand():
    cal = load_calibration(FIXTURES / "maestro.yaml")
    # right: 6000 + 1909.86 * 0.5 = 6954.93 -> 6955; left is mirrored: 6000 - 954.93 -> 5045.
    assert cal.right.to_device(0.5) == 6955
    assert cal.left.to_device(0.5) == 5045
    assert cal.right.to_device(0.0) == 6000
    assert cal.left.from_device(5045) == pytest.approx(0.5, abs=1e-3)
    dxl = load_calibration(FIXTURES / "dynamixel.yaml")  # limits [-0.8, 1.0] rad
    # 4096 units per turn: 1 rad is 651.9 units past the neutral 2048; inside the limits, the nearest unit.
    assert dxl.right.to_device(0.5) == round(2048 + 0.5 * 4096 / (2 * math.pi)) == 2374
    # At the 1.0 rad limit the nearest unit, 2700 (2699.90 rounded), is 1.000155 rad: past the limit. Rounded
    # inwards instead: 2699 = 0.998621 rad.
    assert dxl.right.to_device(1.0) == 2699
    assert dxl.right.from_device(2700) > 1.0 >= dxl.right.from_device(2699)


def test_to_device_refuses_unlimited_angles():
    cal = load_calibration(FIXTURES / "maestro.yaml")  # limits [-0.8, 1.0] rad
    for bad in (1.5, -2.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="SetpointLimiter"):
            cal.right.to_device(bad)


@pytest.mark.parametrize("edit, key", [
    (lambda r: r["joints"]["right_wing_flap"].pop("scale"), "joints.right_wing_flap.scale"),
    (lambda r: r["joints"]["left_wing_flap"].__setitem__("direction", 2), "joints.left_wing_flap.direction"),
    (lambda r: r["joints"]["left_wing_flap"].__setitem__("limits", [1.0, -1.0]), "joints.left_wing_flap.limits"),
    (lambda r: r["joints"]["right_wing_flap"].__setitem__("max_speed", 0), "joints.right_wing_flap.max_speed"),
    (lambda r: r["joints"]["right_wing_flap"].__setitem__("limits", [-3.0, 1.0]), "joints.right_wing_flap.limits"),
    (lambda r: r["safe_pose"].__setitem__("left_wing_flap", 2.0), "safe_pose.left_wing_flap"),
    (lambda r: r.__setitem__("backend", "can"), "backend"),
    (lambda r: r["joints"]["left_wing_flap"].__setitem__("channel", 0), "channel"),
    (lambda r: r["joints"]["left_wing_flap"].__setitem__("neutral", "x"), "joints.left_wing_flap.neutral"),
    (lambda r: r["joints"]["left_wing_flap"].__setitem__("sacle", 1), "sacle"),
])
def test_validation_names_the_key(edit, key):
    raw = raw_maestro()
    edit(raw)
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        calibration_from_dict(raw)


def test_unreadable_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")


def test_rounding_to_device_units_never_leaves_the_limits():
    """Issue 13.9: the Maestro calibration then in the examples (now the fixture maestro_rounding.yaml) put -0.175 rad
    at 3977 qus = -0.175144 rad."""
    maestro = load_calibration(FIXTURES / "maestro_rounding.yaml")
    right = maestro.right  # 4200 + 1273.24 * angle; -0.175 rad is 3977.18 qus
    assert right.from_device(3977) < -0.175  # the nearest unit is outside ...
    assert right.to_device(-0.175) == 3978 and right.from_device(3978) >= -0.175  # ... so it rounds inwards
    assert maestro.left.to_device(-0.175) == 7990  # mirrored: 7768 + 222.82 = 7990.82, 7991 is outside
    for cal in (maestro, load_calibration(EXAMPLES / "maestro.yaml"), load_calibration(EXAMPLES / "dynamixel.yaml"),
                load_calibration(FIXTURES / "maestro.yaml"), load_calibration(FIXTURES / "dynamixel.yaml")):
        for joint in cal.joints:
            for angle in np.linspace(joint.min_angle, joint.max_angle, 2001):
                units = joint.to_device(float(angle))
                assert joint.min_angle <= joint.from_device(units) <= joint.max_angle
                assert abs(joint.from_device(units) - angle) <= 1.0 / joint.scale  # at most one unit off


SECRET = "hunter2-private-line"


@pytest.mark.parametrize("text, line, column", [
    (f"password: {SECRET}: x\n", 1, 31),           # mapping values are not allowed here (the 2nd colon)
    (f"backend: maestro\njoints: [1, 2\n{SECRET}: 3\n", 3, 21),  # an unclosed flow sequence
    (f"k: *{SECRET}\n", 1, 4),                     # an undefined alias: pyyaml quotes its name
    (f"k: !!python/object:{SECRET} {{}}\n", 1, 4),  # a tag safe_load refuses: pyyaml quotes it
])
def test_a_yaml_error_names_the_file_line_and_column_and_never_quotes_it(tmp_path, text, line, column):
    path = tmp_path / "private.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as raised:
        load_calibration(path)
    message = str(raised.value)
    assert str(path) in message and f"line {line}, column {column}" in message, message
    assert SECRET not in message and "password" not in message, message


def test_a_validation_error_shows_no_text_of_the_file(tmp_path):
    path = tmp_path / "other.yaml"
    path.write_text(f"backend: {SECRET} with spaces\njoints: {{}}\n")
    with pytest.raises(ValueError, match="backend") as raised:
        load_calibration(path)
    assert SECRET not in str(raised.value)


def test_only_a_small_regular_file_is_read(tmp_path):
    with pytest.raises(ValueError, match="not a regular file"):
        load_calibration("/dev/zero")  # would never end
    with pytest.raises(ValueError, match="cannot read"):
        load_calibration(tmp_path)
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * 70_000 + "\n")
    with pytest.raises(ValueError, match="bytes"):
        load_calibration(big)


def limiter():
    return load_calibration(FIXTURES / "maestro.yaml").limiter()


def test_limiter_holds_on_nan_and_counts():
    lim = limiter()  # starts at the safe pose (0, 0); max speed 8 rad/s
    out = lim.limit(right=0.05, left=0.05, dt=0.01)
    assert (out.right, out.left) == (0.05, 0.05) and not (out.nonfinite or out.angle_clamped or out.rate_limited)
    out = lim.limit(right=math.nan, left=math.inf, dt=0.01)
    assert (out.right, out.left) == (0.05, 0.05) and out.nonfinite
    assert lim.nonfinite_count == 1  # one pair rejected (both of its angles bad): counted per pair
    out = lim.limit(right=0.1, left=math.nan, dt=0.01)
    assert (out.right, out.left) == (0.05, 0.05) and out.nonfinite  # one bad angle: both joints hold
    assert lim.nonfinite_count == 2 and lim.angle_clamp_count == lim.rate_limit_count == 0


def test_limiter_clamps_and_rate_limits():
    lim = limiter()
    out = lim.limit(right=5.0, left=-5.0, dt=0.01)  # 8 rad/s * 0.01 s = 0.08 rad step
    assert out.right == pytest.approx(0.08) and out.left == pytest.approx(-0.08)
    assert out.angle_clamped and out.rate_limited
    for _ in range(100):
        out = lim.limit(right=5.0, left=-5.0, dt=0.01)
    assert (out.right, out.left) == (1.0, -0.8)
    # Per pair: all 101 pairs clamped; rate-limited while the right wing (the longer way, 1.0 rad at 0.08 rad a step)
    # was still on its way: 12 steps of 0.08 rad, then 0.04 rad.
    assert lim.angle_clamp_count == 101 and lim.rate_limit_count == 12


def test_a_stalled_stream_does_not_become_one_big_jump():
    lim = limiter()  # 8 rad/s; a step counts for at most 20 ms
    out = lim.limit(right=1.0, left=-0.8, dt=0.5)  # half a second since the last setpoint (a GC pause, a reconnect)
    assert out.right == pytest.approx(8.0 * 0.02) and out.left == pytest.approx(-8.0 * 0.02)
    assert out.rate_limited


def test_limiter_rejects_bad_dt():
    for dt in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            limiter().limit(right=0.0, left=0.0, dt=dt)


anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10),
                     st.integers(-10**12, 10**12))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(anything, anything, st.floats(1e-5, 10.0)), min_size=1, max_size=40),
       st.tuples(anything, anything))
def test_no_input_leaves_the_limits_or_the_speed_limit(commands, start):
    lim = limiter()
    cal = load_calibration(FIXTURES / "maestro.yaml")
    lim.reset(right=start[0], left=start[1])
    prev = lim.last
    for right, left, dt in commands:
        out = lim.limit(right=right, left=left, dt=dt)
        for joint, value, before in zip(cal.joints, (out.right, out.left), prev):
            assert math.isfinite(value)
            assert joint.min_angle <= value <= joint.max_angle
            assert abs(value - before) <= joint.max_speed * min(dt, 0.02) * (1 + 1e-12) + 1e-15
            joint.to_device(value)  # never refused: the limiter's output is always encodable
        prev = (out.right, out.left)
