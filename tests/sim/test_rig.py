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


# --- bearing friction: Ω' = C*(τ_r* + τ_l*) − b ψ' − c sign(ψ'), against solve_ivp (events at ψ' = 0) written here

from scipy.integrate import solve_ivp  # noqa: E402


def _coast_truth(*, params: ModelParams, u: float, b: float, c: float, rate0: float, until: float):
    """The body coasting with both wings at rest, (1 + 2I*) ψ'' = 2C* τ*(ψ', u) − b ψ' − c sign(ψ'), by DOP853 up to
    the event ψ' = 0 (terminal) or ``until``: (stop time or None, ψ there)."""
    den = 1.0 + 2.0 * params.i_star

    def rhs(t, y):
        v = y[1]
        return [v, (2.0 * params.c_star * float(wing_torque(w=v, u=u)) - b * v - c * np.sign(v)) / den]

    def stops(t, y):
        return y[1]

    stops.terminal = True
    sol = solve_ivp(rhs, (0.0, until), [0.0, rate0], method="DOP853", rtol=1e-12, atol=1e-14, events=stops)
    return (float(sol.t_events[0][0]) if sol.t_events[0].size else None), float(sol.y[0, -1])


@pytest.mark.parametrize("params, b, c, rate0", [
    (ModelParams(1.0), 0.0, 3.0, 4.0),
    (ModelParams(1.0, 0.2), 0.5, 3.0, -4.0),
    (ModelParams(2.0, 0.3, 1.5), 0.0, 5.0, 6.0),  # u = 15 1/s: the series branch of the torque near the stop
])
def test_a_coasting_body_with_the_wings_at_rest_stops_where_solve_ivp_says_and_stays_stopped(params, b, c, rate0):
    dt = 1e-3
    rig = RigSimulator(params=params, stroke_duration=0.1, bearing_viscous=b, bearing_coulomb=c)
    rig.reset(roll_rate=rate0)
    t_stop, roll_stop = _coast_truth(params=params, u=params.u_star / 0.1, b=b, c=c, rate0=rate0, until=5.0)
    assert t_stop is not None
    still = [rig.step(dt=dt, wing_right=0.0, wing_left=0.0, wing_rate_right=0.0, wing_rate_left=0.0).roll_rate
             for _ in range(int(t_stop / dt) + 1000)]
    # It stops in the step that holds the event, exactly (0.0, not a tiny rate of either sign) ...
    stopped = next(k for k, v in enumerate(still) if v == 0.0)
    assert stopped == math.floor(t_stop / dt)
    assert all(v * rate0 > 0.0 for v in still[:stopped]) and all(v == 0.0 for v in still[stopped:])
    # ... where the event is: measured 1.4e-9 rad at worst (the u > 0 case), 3e-11 rad at U = 0.
    assert rig.state.roll == pytest.approx(roll_stop, abs=1e-8)
    # ... and stays there without a creep of either sign.
    held = rig.state.roll
    for _ in range(1000):
        rig.step(dt=dt, wing_right=0.0, wing_left=0.0, wing_rate_right=0.0, wing_rate_left=0.0)
    assert rig.state.roll == held and rig.state.roll_rate == 0.0


def test_viscous_friction_alone_decays_the_coast_as_solve_ivp_does_and_the_body_never_quite_stops():
    params, b = ModelParams(1.0, 0.1), 2.0
    rig = RigSimulator(params=params, stroke_duration=0.1, bearing_viscous=b)
    rig.reset(roll=0.3, roll_rate=3.0)
    for until in (0.1, 0.5, 2.0):
        while rig.state.time < until - 1e-9:
            rig.step(dt=1e-3, wing_right=0.0, wing_left=0.0, wing_rate_right=0.0, wing_rate_left=0.0)
        t_stop, roll = _coast_truth(params=params, u=0.0, b=b, c=0.0, rate0=3.0, until=until)
        assert t_stop is None
        assert rig.state.roll - 0.3 == pytest.approx(roll, abs=1e-9)  # measured 1.1e-11 rad
    assert 0.0 < rig.state.roll_rate < 3.0 * math.exp(-b * 2.0 / 1.2)  # faster than the viscous part alone


def _one_wing_from_rest(rig: RigSimulator, *, accel: float, steps: int, dt: float) -> list:
    """The left wing alone from rest at constant acceleration ``accel`` [rad/s^2]: the rates every step."""
    rates = []
    for k in range(1, steps + 1):
        t = k * dt
        state = rig.step(dt=dt, wing_right=0.0, wing_left=0.5 * accel * t * t, wing_rate_right=0.0,
                         wing_rate_left=accel * t)
        rates.append(state.roll_rate)
    return rates


def test_stiction_holds_the_body_at_rest_while_the_torque_on_it_stays_within_c_and_lets_go_where_it_exceeds_it():
    # I* = 0, U = 0: the left wing alone at q̇_l = a t puts C* (a t)^2 on a body at rest (a right bank).
    dt, a = 1e-3, 100.0  # q̇_l = 10 rad/s after 0.1 s: C* q̇^2 = 100 rad/s^2
    held = RigSimulator(params=ModelParams(1.0), stroke_duration=0.1, bearing_coulomb=100.5)
    assert all(v == 0.0 for v in _one_wing_from_rest(held, accel=a, steps=100, dt=dt))
    assert held.state.roll == 0.0 and held.state.momentum == 0.0
    slipping = RigSimulator(params=ModelParams(1.0), stroke_duration=0.1, bearing_coulomb=99.5)
    assert _one_wing_from_rest(slipping, accel=a, steps=100, dt=dt)[-1] > 0.0  # just beyond c in the last step
    # With I* > 0 the wing's acceleration pushes too: held torque C* (a t)^2 + I* a, so it lets go at
    # t_b = sqrt((c − I* a) / C*) / a.
    params, c = ModelParams(1.0, 0.25), 47.0  # t_b = 46.9 ms: inside a step
    t_b = math.sqrt((c - params.i_star * a) / params.c_star) / a
    rig = RigSimulator(params=params, stroke_duration=0.1, bearing_coulomb=c)
    rates = _one_wing_from_rest(rig, accel=a, steps=100, dt=dt)
    first_moving = next(k for k, v in enumerate(rates) if v != 0.0)
    assert first_moving == math.floor(t_b / dt)  # the step that holds t_b
    assert all(v > 0.0 for v in rates[first_moving:])  # a right bank, as the torque says
    # Moving, the body's Ω is the wings' share plus what the torque minus c added: a second method (solve_ivp
    # from t_b) gives the rate at 0.1 s.
    den = 1.0 + 2.0 * params.i_star

    def rhs(t, y):
        wing = a * t
        v = (y[0] + params.i_star * wing) / den  # Ω = (1 + 2I*) ψ' + I* (q̇_r − q̇_l), q̇_l = a t
        return [params.c_star * (-v * abs(v) - (v - wing) * abs(v - wing)) - c]

    sol = solve_ivp(rhs, (t_b, 0.1), [-params.i_star * a * t_b], method="DOP853", rtol=1e-12, atol=1e-14)
    truth = (sol.y[0, -1] + params.i_star * a * 0.1) / den
    assert rates[-1] == pytest.approx(truth, abs=1e-9)


def test_a_one_wing_stroke_against_coulomb_friction_breaks_away_moves_and_stops_where_the_hybrid_reference_does():
    # I* = 0, U = 0: held until C* q̇_l^2 = c (closed form on the rising branch), then solve_ivp with the event
    # ψ' = 0 (after the wing has stopped the body coasts to rest against c).
    params, c, sweep, peak, t_f = ModelParams(1.0), 20.0, 1.5, 0.4, 0.1

    def wing_rate(t):
        tau = min(max(t / t_f, 0.0), 1.0)
        return float(wing_motion(profile="triangular", sweep=sweep, peak=peak, tau=tau)[1]) / t_f

    t_b = math.sqrt(c / params.c_star) * peak * t_f**2 / (2.0 * sweep)  # q̇_l = 2 Δφ t / (p t_f^2) before the peak

    def rhs(t, y):
        v, w = y[1], wing_rate(t)
        return [v, params.c_star * (-v * abs(v) - (v - w) * abs(v - w)) - c * np.sign(v)]

    def stops(t, y):
        return y[1]

    stops.terminal, stops.direction = True, -1
    y, t0 = [0.0, 0.0], t_b
    for t1 in (peak * t_f, t_f, 5.0):  # piecewise at the kinks
        sol = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-12, atol=1e-14, events=stops)
        y, t0 = sol.y[:, -1], t1
        if sol.t_events[0].size:
            break
    assert sol.t_events[0].size and sol.t_events[0][0] > t_f  # it coasted on after the stroke, then stopped
    dt = 1e-3
    rig = RigSimulator(params=params, stroke_duration=t_f, bearing_coulomb=c)
    for k in range(1, 501):
        t = k * dt
        angle, rate, _ = wing_motion(profile="triangular", sweep=sweep, peak=peak, tau=min(t / t_f, 1.0))
        rig.step(dt=dt, wing_right=0.0, wing_left=float(angle), wing_rate_right=0.0, wing_rate_left=float(rate) / t_f,
                 wing_rates_mid=(0.0, wing_rate(t - 0.5 * dt)))
    # Measured 7.8e-8 rad at 1 kHz (1.3e-8 at 2 kHz, 1.1e-9 at 4 kHz: the breakaway is located inside its step).
    assert rig.state.roll == pytest.approx(y[0], abs=3e-7)
    assert rig.state.roll_rate == 0.0


def test_negligible_friction_takes_the_friction_path_and_matches_the_frictionless_step():
    # The friction path interpolates the wing rates inside the step; at b -> 0 it must be the plain step.
    plain = RigSimulator(params=ModelParams(2.0, 0.3, 1.5), stroke_duration=0.1)
    viscous = RigSimulator(params=ModelParams(2.0, 0.3, 1.5), stroke_duration=0.1, bearing_viscous=1e-300)
    for t in np.linspace(0, 1, 101)[1:]:
        qr, vr, _ = wing_motion(profile="smooth", sweep=70 * DEG, peak=0.62, tau=t)
        ql, vl, _ = wing_motion(profile="smooth", sweep=130 * DEG, peak=0.33, tau=t)
        step = dict(dt=0.001, wing_right=float(qr), wing_left=float(ql), wing_rate_right=float(vr) / 0.1,
                    wing_rate_left=float(vl) / 0.1)
        a, b = plain.step(**step), viscous.step(**step)
    assert a.roll == pytest.approx(b.roll, rel=1e-13, abs=1e-15) and a.momentum == pytest.approx(b.momentum, rel=1e-13)


def test_friction_and_reset_refuse_bad_values_naming_them():
    for name, bad in (("bearing_viscous", -1.0), ("bearing_viscous", math.nan), ("bearing_coulomb", math.inf),
                      ("bearing_coulomb", True)):
        with pytest.raises(ValueError, match=name):
            RigSimulator(params=ModelParams(1.0), stroke_duration=0.1, **{name: bad})
    rig = RigSimulator(params=ModelParams(1.0), stroke_duration=0.1)
    with pytest.raises(ValueError, match="roll_rate"):
        rig.reset(roll_rate=math.nan)
    rig.reset(roll=0.2, roll_rate=-1.5)
    assert (rig.state.roll, rig.state.roll_rate, rig.state.momentum) == (0.2, -1.5, -1.5)
