"""The rig stepper in seconds against the dimensionless adaptive reference."""

import math

import numpy as np
import pytest

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.kinematics import wing_motion
from rollflap_ros.model.params import ModelParams
from rollflap_ros.sim.rig import RigSimulator

DEG = np.pi / 180


def _fly(params, profile, t_f, rate_hz, sr, sl, pr, pl):
    rig = RigSimulator(params=params, stroke_duration=t_f)
    n = round(t_f * rate_hz)
    for t in np.linspace(0, 1, n + 1)[1:]:
        qr, vr, _ = wing_motion(profile=profile, sweep=sr, peak=pr, tau=t)
        ql, vl, _ = wing_motion(profile=profile, sweep=sl, peak=pl, tau=t)
        rig.step(dt=t_f / n, wing_right=float(qr), wing_left=float(ql), wing_rate_right=float(vr) / t_f,
                 wing_rate_left=float(vl) / t_f)
    return rig.state


@pytest.mark.parametrize("params", [ModelParams(1.0), ModelParams(3.0, 0.4, 2.0)])
@pytest.mark.parametrize("t_f", [0.15, 0.4])
def test_triangular_stroke_at_1khz_reproduces_the_reference(params, t_f):
    stroke = dict(sr=50 * DEG, sl=140 * DEG, pr=0.7234, pl=0.2871)
    # U is given at the stroke duration flown, so both runs describe the same physical stroke.
    state = _fly(params, "triangular", t_f, 1000, **stroke)
    ref = simulate(params=params, profile="triangular", sweep_right=stroke["sr"], sweep_left=stroke["sl"],
                   peak_right=stroke["pr"], peak_left=stroke["pl"], n_eval=2)
    assert state.roll == pytest.approx(ref.roll_final, abs=0.01 * DEG)
    assert state.roll_rate * t_f == pytest.approx(ref.roll_rate_final, abs=1e-3)
    assert state.time == pytest.approx(t_f) and state.wing_left == pytest.approx(stroke["sl"])


def test_reset_and_bad_input():
    rig = RigSimulator(params=ModelParams(1.0), stroke_duration=0.2)
    rig.step(dt=0.01, wing_right=0.1, wing_left=0.0, wing_rate_right=10.0, wing_rate_left=0.0)
    assert rig.state.roll < 0  # a right down-stroke alone rolls the body negative (left side down)
    rig.reset(wing_right=0.3)
    assert rig.state.roll == 0.0 and rig.state.time == 0.0 and rig.state.wing_right == 0.3
    with pytest.raises(ValueError, match="dt"):
        rig.step(dt=0.0, wing_right=0, wing_left=0, wing_rate_right=0, wing_rate_left=0)
    with pytest.raises(ValueError, match="stroke_duration"):
        RigSimulator(params=ModelParams(1.0), stroke_duration=-1.0)


# --- the scalar (math-module) torque of the rig's step against aero.wing_torque, and the step against numpy's path

from rollflap_ros.harness.baselines import NumpyRigSimulator  # noqa: E402
from rollflap_ros.model.aero import wing_torque, wing_torque_scalar  # noqa: E402


def test_the_scalar_torque_is_aero_wing_torque_over_a_grid_including_small_ratios_and_u_zero():
    magnitudes = np.concatenate([[0.0, 1e-300, 1e-12, 1e-6], np.geomspace(1e-4, 1e4, 161)])
    ws = np.concatenate([-magnitudes[::-1], magnitudes])
    us = np.concatenate([[0.0, 1e-200, 1e-8], np.geomspace(1e-3, 1e3, 31), [0.1 / 0.999, 10.0]])
    checked = 0
    for u in us:
        expected = wing_torque(w=ws, u=u)
        got = np.array([wing_torque_scalar(w=float(w), u=float(u)) for w in ws])
        # Both branch edges are inside the grid: |w| ≪ u (series), |w| ≈ 0.1 u (switch), |w| ≫ u (closed form).
        np.testing.assert_allclose(got, expected, rtol=1e-14, atol=0.0)
        assert np.array_equal(np.sign(got), np.sign(expected))
        checked += ws.size
    assert checked > 10_000
    # The switch between series and closed form sits at exactly the same |w| / u, on both sides of it.
    for w in (np.nextafter(1.0, 0.0), 1.0, np.nextafter(1.0, 2.0)):
        assert wing_torque_scalar(w=w, u=10.0) == pytest.approx(float(wing_torque(w=w, u=10.0)), rel=1e-15)
    assert math.isnan(wing_torque_scalar(w=math.nan, u=1.0)) and math.isnan(float(wing_torque(w=math.nan, u=1.0)))
    assert wing_torque_scalar(w=math.inf, u=1.0) == float(wing_torque(w=math.inf, u=1.0)) == -math.inf


@pytest.mark.parametrize("params", [ModelParams(1.0), ModelParams(3.0, 0.4, 2.0), ModelParams(0.5, 0.1, 40.0)])
def test_the_scalar_step_follows_the_numpy_right_hand_side(params):
    fast, reference = (cls(params=params, stroke_duration=0.1) for cls in (RigSimulator, NumpyRigSimulator))
    for t in np.linspace(0, 1, 101)[1:]:
        qr, vr, _ = wing_motion(profile="smooth", sweep=70 * DEG, peak=0.62, tau=t)
        ql, vl, _ = wing_motion(profile="smooth", sweep=130 * DEG, peak=0.33, tau=t)
        step = dict(dt=0.001, wing_right=float(qr), wing_left=float(ql), wing_rate_right=float(vr) / 0.1,
                    wing_rate_left=float(vl) / 0.1)
        a, b = fast.step(**step), reference.step(**step)
    for name in ("roll", "roll_rate", "momentum", "time", "wing_right", "wing_rate_left"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-12, abs=1e-15), name
