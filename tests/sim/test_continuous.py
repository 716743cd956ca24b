"""RigFlight in continuous mode (trial_from_rest=False): ψ carries over, return strokes are flown, the wings are
brought back slowly when no return was planned; checked against solve_ivp of the momentum form written here."""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rollflap_ros.domain.limits import WING_RANGE, JointLimits
from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, SUPERSEDED, StrokeTicket
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.model.aero import wing_torque_scalar
from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.inverse import RollPlanner
from rollflap_ros.model.kinematics import wing_motion
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.return_stroke import plan_return
from rollflap_ros.sim.flight import RigFlight
from rollflap_ros.sim.rig import RigSimulator
from rollflap_ros.sim.servo import IdealServo, LagServo

LIMITS = JointLimits(low=WING_RANGE[0], high=WING_RANGE[1])
T_F = 0.1
SETTLE = 0.05  # RigFlight's default settle_time [s]: every continuous stroke rests this long at the start pose first


def settle_ticks(rate: float) -> int:
    return math.ceil(SETTLE * rate - 1e-9)


def flight(params: ModelParams, *, trial_from_rest: bool = False, servo=IdealServo, **kwargs) -> RigFlight:
    return RigFlight(rig=RigSimulator(params=params, stroke_duration=T_F), servo_right=servo(), servo_left=servo(),
                     limits=LIMITS, trial_from_rest=trial_from_rest, **kwargs)


@functools.lru_cache(maxsize=None)  # the planner's reach tables take seconds to build at U > 0
def planner(params: ModelParams, profile: str) -> RollPlanner:
    return RollPlanner(params=params, profile=profile, reference_duration=T_F)


@functools.lru_cache(maxsize=None)
def planned_ticket(params: ModelParams, *, roll_deg: float, profile: str = "triangular", return_duration: float = 0.12,
                   command_id: int = 0) -> tuple[StrokeTicket, object]:
    """The planner's stroke for ``roll_deg`` and the zero-momentum return plan_return makes for it."""
    plan = planner(params, profile).plan(roll=math.radians(roll_deg), stroke_duration=T_F)
    assert plan.feasible
    stroke = Stroke(profile=profile, sweep_right=plan.sweep_right, sweep_left=plan.sweep_left,
                    peak_right=plan.peak_right, peak_left=plan.peak_left, duration=T_F)
    back = plan_return(params=params, stroke_duration=T_F, profile=profile, sweep_right=plan.sweep_right,
                       sweep_left=plan.sweep_left, duration=return_duration,
                       initial_roll_rate=plan.predicted_roll_rate)
    assert back.feasible, back.reason
    return StrokeTicket(stroke=stroke, command_id=command_id, predicted_roll=plan.predicted_roll,
                        return_stroke=ReturnStroke(**back.stroke_args()),
                        predicted_return_roll=back.predicted_roll), back


def run(f: RigFlight, *, dt: float = 1e-3, outcomes: int = 1, limit: float = 20.0, record: list | None = None):
    """Tick until ``outcomes`` outcomes came back (each with the tick it came in); ``record`` gets every tick's
    (rig state, achieved wings)."""
    got = []
    for k in range(1, int(limit / dt)):
        outcome = f.tick(dt=dt)
        if record is not None:
            record.append((f.rig.state, f.wings))
        if outcome is not None:
            got.append((outcome, k))
            if len(got) == outcomes:
                return got
    raise AssertionError(f"only {len(got)} of {outcomes} outcomes")


@functools.lru_cache(maxsize=None)
def reference(params: ModelParams, ticket: StrokeTicket) -> tuple[float, float, float, float]:
    """ψ and ψ' at the down-stroke's end and at its return's end, by DOP853 on the momentum form, the wing motions
    from the kinematics written out per wing (not through Stroke / ReturnStroke), piecewise between the kinks."""
    s, back = ticket.stroke, ticket.return_stroke
    c, i, u = params.c_star, params.i_star, params.u_star / T_F
    den = 1.0 + 2.0 * i

    def down_rates(t):
        tau = min(max(t / s.duration, 0.0), 1.0)
        return tuple(float(wing_motion(profile=s.profile, sweep=sweep, peak=peak, tau=tau)[1]) / s.duration
                     for sweep, peak in ((s.sweep_right, s.peak_right), (s.sweep_left, s.peak_left)))

    def return_rates(t):
        out = []
        for sweep, duration in ((back.sweep_right, back.duration_right), (back.sweep_left, back.duration_left)):
            tau = min(max(t / duration, 0.0), 1.0)
            out.append(-float(wing_motion(profile=back.profile, sweep=sweep, peak=0.5, tau=tau)[1]) / duration)
        return tuple(out)

    def fly(rates, knots, y0):
        def rhs(t, y):
            r, l = rates(t)
            v = (y[1] - i * (r - l)) / den
            return [v, c * (wing_torque_scalar(w=v + r, u=u) + wing_torque_scalar(w=v - l, u=u))]

        y = list(y0)
        for a, b in zip(knots[:-1], knots[1:]):
            y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        return y  # the wings are at rest at both ends: ψ' = Ω / (1 + 2I*)

    down = fly(down_rates, sorted({0.0, s.peak_right * s.duration, s.peak_left * s.duration, s.duration}), (0.0, 0.0))
    d_r, d_l = back.duration_right, back.duration_left
    end = fly(return_rates, sorted({0.0, 0.5 * d_r, 0.5 * d_l, min(d_r, d_l), max(d_r, d_l)}), down)
    return down[0], down[1] / den, end[0], end[1] / den


CASES = [(ModelParams(c_star=1.0), "triangular", 30.0), (ModelParams(c_star=1.0), "smooth", -45.0),
         (ModelParams(c_star=2.0, i_star=0.3, u_star=1.5), "triangular", -45.0),
         (ModelParams(c_star=2.0, i_star=0.3, u_star=1.5), "smooth", 30.0)]


@pytest.mark.parametrize("params, profile, roll_deg", CASES)
@pytest.mark.parametrize("rate", [1000.0, 733.0])  # 733 Hz: the stroke ends inside a tick, the return starts there
def test_a_planned_stroke_and_its_planned_return_fly_the_predicted_rolls_and_leave_the_body_at_rest(
        params, profile, roll_deg, rate):
    ticket, back = planned_ticket(params, roll_deg=roll_deg, profile=profile)
    f = flight(params)
    f.queue(ticket)
    [(outcome, tick)] = run(f, dt=1.0 / rate)
    assert outcome.status == FLOWN and outcome.reason == ""
    # Flown after settle_time at the start pose, released when the return has ended (not at the down-stroke's end).
    assert tick == settle_ticks(rate) + math.ceil((T_F + ticket.return_stroke.duration) * rate - 1e-9)
    # Against the independent integration. Measured at worst (of these 8 cases): 1.3e-7 rad for the down-stroke's
    # roll, 2.0e-6 rad for the return's (smooth, -45 deg at C* = 1: a 73 deg return with the left wing back at up to
    # 50 rad/s), 9.2e-7 and 1.3e-5 rad/s for the rates: the sim's RK4 at the tick (1 or 1.36 ms), split at every kink.
    psi_down, rate_down, psi_end, rate_end = reference(params, ticket)
    assert outcome.flown_roll == pytest.approx(psi_down, abs=5e-7)
    assert outcome.return_roll == pytest.approx(psi_end - psi_down, abs=5e-6)
    assert outcome.final_roll_rate == pytest.approx(rate_down, abs=3e-6)
    assert outcome.return_roll_rate == pytest.approx(rate_end, abs=4e-5)
    # Against the plan: the return adds the roll plan_return predicts and ends at rest. Measured at worst 7.1e-7 rad
    # and 9.5e-6 rad/s: plan_return's own RK4 (>= 160 steps) is within 1.2e-6 rad of the integration above, the sim
    # as just measured; the return adds 30 to 77 deg, with roll rates of ~10 rad/s inside it.
    assert abs(outcome.return_roll - back.predicted_roll) <= 3e-6
    assert abs(outcome.return_roll_rate) <= 3e-5
    assert abs(outcome.flown_roll + outcome.return_roll) < abs(outcome.flown_roll)  # the return rolls back (docs/model.md, §8)
    # The body is at rest with the wings at the start pose: it stays where the cycle left it.
    held = f.rig.state.roll
    assert f.wings == pytest.approx((0.0, 0.0), abs=1e-12) and not f.busy
    for _ in range(int(rate)):
        f.tick(dt=1.0 / rate)
    assert abs(f.rig.state.roll - held) <= 1.0 * abs(outcome.return_roll_rate) + 1e-12  # 1 s at that rate at most


def test_the_roll_carries_over_three_strokes_and_equals_the_sum_of_their_measured_rolls():
    params = ModelParams(c_star=1.0)
    tickets = [planned_ticket(params, roll_deg=deg, command_id=k)[0] for k, deg in enumerate((30.0, -20.0, 10.0))]
    f = flight(params)
    for ticket in tickets:
        f.queue(ticket)
    got = run(f, outcomes=3)
    outcomes = [o for o, _ in got]
    assert [o.ticket.command_id for o in outcomes] == [0, 1, 2] and all(o.status == FLOWN for o in outcomes)
    # Each stroke's roll is measured from its own start, so each is the planned one (not the running total) ...
    for o in outcomes:
        assert abs(o.flown_roll - o.ticket.predicted_roll) <= 1e-6
    # ... and the body's roll is their sum: the measurements tile the time, but for the rest of the tick in which a
    # return ended and the settle_time before the next stroke, when the body moves at the return's final rate.
    total = sum(o.flown_roll + o.return_roll for o in outcomes)
    slack = sum(abs(o.return_roll_rate) for o in outcomes) * (1e-3 + SETTLE) + 1e-12
    assert abs(f.rig.state.roll - total) <= slack
    assert abs(total) > math.radians(5.0)  # a real running total: the three cycles net +8.4 deg
    # The same three, trial from rest: each is re-centred, so the body ends at the last one's roll alone.
    g = flight(params, trial_from_rest=True)
    for ticket in tickets:
        g.queue(ticket)
    rest = [o for o, _ in run(g, outcomes=3)]
    assert g.rig.state.roll == rest[-1].flown_roll
    assert all(math.isnan(o.return_roll) and math.isnan(o.return_roll_rate) for o in rest)


def test_trial_from_rest_reproduces_the_old_outcomes_and_ignores_a_planned_return():
    params = ModelParams(c_star=2.0, i_star=0.3, u_star=1.5)
    ticket, _ = planned_ticket(params, roll_deg=-45.0)
    bare = StrokeTicket(stroke=ticket.stroke, predicted_roll=ticket.predicted_roll)
    truth = simulate(params=params, profile="triangular", sweep_right=ticket.stroke.sweep_right,
                     sweep_left=ticket.stroke.sweep_left, peak_right=ticket.stroke.peak_right,
                     peak_left=ticket.stroke.peak_left)
    f = flight(params, trial_from_rest=True)
    f.queue(ticket)
    f.queue(bare)
    f.queue(ticket)
    (first, t1), (second, t2), (third, t3) = run(f, outcomes=3)
    # Released at the down-stroke's end, the return not flown; every trial from rest, so all three alike.
    assert (t1, t2 - t1, t3 - t2) == (100, 100, 100)
    assert abs(math.degrees(first.flown_roll - truth.roll_final)) <= 1e-3  # test_flight.py's bound
    assert first.flown_roll == second.flown_roll == third.flown_roll
    assert first.final_roll_rate == second.final_roll_rate
    assert math.isnan(first.return_roll) and math.isnan(first.return_roll_rate)
    # The first stroke of a continuous rig starts from rest too (after settle_time at rest): the same numbers, bit
    # for bit.
    g = flight(params)
    g.queue(bare)
    [(continuous, tick)] = run(g)
    assert tick == settle_ticks(1000.0) + 100 and continuous.flown_roll == first.flown_roll
    assert continuous.final_roll_rate == first.final_roll_rate


def test_without_a_return_the_wings_come_back_at_preposition_speed_rest_settle_time_and_then_the_stroke_flies():
    params, speed, settle, dt = ModelParams(c_star=1.0), 2.0, 0.05, 1e-3
    ticket, _ = planned_ticket(params, roll_deg=30.0)
    bare = StrokeTicket(stroke=ticket.stroke, predicted_roll=ticket.predicted_roll, command_id=1)
    f = flight(params, preposition_speed=speed, settle_time=settle)
    f.queue(bare)
    record = []
    [(first, t1)] = run(f, dt=dt, record=record)
    assert math.isnan(first.return_roll)  # none planned: released at the down-stroke's end
    end_pose = f.wings
    for _ in range(200):  # nothing queued: the wings hold the final pose (and the body turns on, at U = 0)
        f.tick(dt=dt)
        assert f.wings == end_pose
    f.queue(StrokeTicket(stroke=ticket.stroke, predicted_roll=ticket.predicted_roll, command_id=2))
    record = []
    [(second, t2)] = run(f, dt=dt, record=record)
    states = [s for s, _ in record]
    wings = np.array([w for _, w in record])
    steps = np.abs(np.diff(np.vstack([end_pose, wings]), axis=0))  # each tick's change of each wing
    # Back to the start pose: no setpoint step beyond preposition_speed * dt, and the wings' rates within it.
    back = int(np.argmax(np.all(wings == 0.0, axis=1)))  # the tick in which both got there
    assert back == math.ceil(max(end_pose) / (speed * dt) - 1e-9) - 1
    assert np.all(steps[:back + 1] <= speed * dt * (1 + 1e-12))
    assert all(abs(s.wing_rate_right) <= speed * (1 + 1e-12) and abs(s.wing_rate_left) <= speed * (1 + 1e-12)
               for s in states[:back + 1])
    # Then at rest there for settle_time (50 ticks), and the stroke flies (100 ticks).
    moving = back + 1 + int(np.argmax(np.any(wings[back + 1:] != 0.0, axis=1)))  # the stroke's first tick
    assert moving - (back + 1) == round(settle / dt)
    assert t2 == moving + 100
    # Its roll is measured from its start: the body's roll where the stroke began is subtracted.
    roll_at_start = states[moving - 1].roll
    assert second.flown_roll == pytest.approx(states[-1].roll - roll_at_start, abs=1e-15)
    assert abs(roll_at_start) > math.radians(1.0)  # the way back rolled the body: a real subtraction


def test_a_lagging_servo_is_waited_for_at_the_start_pose_and_never_driven_faster_than_preposition_speed():
    params, speed = ModelParams(c_star=1.0), 3.0
    ticket, _ = planned_ticket(params, roll_deg=20.0)
    bare = StrokeTicket(stroke=ticket.stroke)
    f = flight(params, servo=lambda: LagServo(time_constant=0.02, max_speed=60.0, max_accel=1e5),
               preposition_speed=speed, settle_time=0.01)
    f.queue(bare)
    run(f)
    for _ in range(300):  # the servo catches up with the final pose
        f.tick(dt=1e-3)
    f.queue(bare)
    record = []
    run(f, record=record)
    rates = [max(abs(s.wing_rate_right), abs(s.wing_rate_left)) for s, _ in record]
    start = next(k for k, (_, w) in enumerate(record) if max(abs(w[0]), abs(w[1])) <= math.radians(0.5))
    assert max(rates[:start]) <= speed * (1 + 1e-9)  # a lag behind a ramp never outruns the ramp
    assert f.limiter.angle_clamp_count == 0 and f.limiter.nonfinite_count == 0


def test_reset_re_centres_and_a_return_cut_short_reports_both_parts():
    params = ModelParams(c_star=1.0)
    ticket, _ = planned_ticket(params, roll_deg=30.0, command_id=7)
    f = flight(params)
    f.queue(ticket)
    for _ in range(settle_ticks(1000.0) + 150):  # settle_time, the 0.1 s stroke and 50 ms of its return
        assert f.tick(dt=1e-3) is None
    state = f.rig.state
    [cut] = f.reset(reason="~/reset")
    assert cut.status == INTERRUPTED and "during its return" in cut.reason
    assert cut.reason == ("interrupted by ~/reset during its return, at 0.05 s of the "
                          f"{ticket.return_stroke.duration:g} s return (the 0.1 s stroke was flown)")
    assert abs(cut.flown_roll - ticket.predicted_roll) <= 1e-6  # the down-stroke was whole
    reference_down, _, _, _ = reference(params, ticket)
    assert cut.return_roll == pytest.approx(state.roll - reference_down, abs=1e-6)
    assert cut.return_roll_rate == state.roll_rate and abs(cut.return_roll_rate) > 0.1
    # Re-centred: body at rest at 0, wings at the start pose; the next stroke needs no way back, only settle_time.
    assert (f.rig.state.roll, f.rig.state.roll_rate, f.wings) == (0.0, 0.0, (0.0, 0.0)) and not f.busy
    f.queue(StrokeTicket(stroke=ticket.stroke))
    [(again, tick)] = run(f)
    assert tick == settle_ticks(1000.0) + 100 and abs(again.flown_roll - ticket.predicted_roll) <= 1e-6


def test_a_stroke_waiting_for_its_wings_is_dropped_by_reset_and_kept_by_reconfigure():
    params = ModelParams(c_star=1.0)
    ticket, _ = planned_ticket(params, roll_deg=30.0)
    bare = StrokeTicket(stroke=ticket.stroke, command_id=3)
    f = flight(params)
    f.queue(bare)
    run(f)
    f.queue(bare)
    for _ in range(20):
        f.tick(dt=1e-3)
    assert f.busy and f.wings != (0.0, 0.0)  # on the way back
    [dropped] = f.reset(reason="~/reset")
    assert dropped.status == SUPERSEDED and "before it started" in dropped.reason and math.isnan(dropped.flown_roll)
    f.queue(bare)
    run(f)
    f.queue(bare)
    for _ in range(20):
        f.tick(dt=1e-3)
    assert f.reconfigure(rig=RigSimulator(params=params, stroke_duration=T_F), servo_right=IdealServo(),
                         servo_left=IdealServo(), limits=LIMITS, reason="a parameter change (c_star)") is None
    [(kept, tick)] = run(f)  # flown from the re-centred rig after settle_time
    assert kept.ticket is bare and tick == settle_ticks(1000.0) + 100
    assert abs(kept.flown_roll - ticket.predicted_roll) <= 1e-6


def test_a_return_shorter_than_the_rest_of_the_tick_starts_and_ends_inside_it():
    # 50 Hz ticks: the 0.105 s stroke ends 5 ms into its sixth tick, and its 8 ms return ends inside that tick
    # (settle_time 0: the stroke flies in the tick it is taken up).
    params = ModelParams(c_star=1.0)
    stroke = Stroke(profile="triangular", sweep_right=1.0, sweep_left=1.6, peak_right=0.6, peak_left=0.4,
                    duration=0.105)
    ticket = StrokeTicket(stroke=stroke, return_stroke=ReturnStroke(profile="triangular", sweep_right=1.0,
                                                                    sweep_left=1.6, duration_right=0.006,
                                                                    duration_left=0.008))
    f = flight(params, settle_time=0.0)
    f.queue(ticket)
    [(outcome, tick)] = run(f, dt=0.02)
    assert tick == 6 and f.rig.state.time == pytest.approx(0.12, abs=1e-12)
    assert f.wings == pytest.approx((0.0, 0.0), abs=1e-12)
    assert math.isfinite(outcome.return_roll) and abs(outcome.return_roll) > math.radians(1.0)


def test_the_mode_parameters_are_checked():
    params = ModelParams(c_star=1.0)
    for kwargs, name in (({"trial_from_rest": 1}, "trial_from_rest"), ({"preposition_speed": 0.0}, "preposition_speed"),
                         ({"preposition_speed": math.nan}, "preposition_speed"), ({"settle_time": -1.0}, "settle_time"),
                         ({"settle_time": math.inf}, "settle_time")):
        with pytest.raises(ValueError, match=name):
            flight(params, **kwargs)
    f = flight(params)
    with pytest.raises(ValueError, match="settle_time"):
        f.reconfigure(rig=RigSimulator(params=params, stroke_duration=T_F), servo_right=IdealServo(),
                      servo_left=IdealServo(), limits=LIMITS, settle_time=-0.1)
    assert f.settle_time == 0.05  # nothing changed
