"""RigFlight in trial mode (``trial_from_rest=True``, every stroke from rest): strokes flown on the stepping rig agree
with the adaptive reference; servos, limits and trials. Continuous mode (the default): test_continuous.py."""
from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from rollflap_ros.domain.limits import JointLimits
from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, SUPERSEDED, StrokeTicket
from rollflap_ros.domain.stroke import Stroke
from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.zero_momentum import solve_peak_times
from rollflap_ros.sim import flight as flight_module
from rollflap_ros.sim.flight import RigFlight, RollSensor
from rollflap_ros.sim.rig import RigSimulator
from rollflap_ros.sim.servo import IdealServo, LagServo

LIMITS = JointLimits(low=math.radians(-10.0), high=math.radians(170.0))


def flight(params: ModelParams, servo=IdealServo, duration: float = 0.1) -> RigFlight:
    return RigFlight(rig=RigSimulator(params=params, stroke_duration=duration), servo_right=servo(),
                     servo_left=servo(), limits=LIMITS, trial_from_rest=True)


def fly(f: RigFlight, stroke: Stroke, *, rate: float = 1000.0):
    f.queue(StrokeTicket(stroke=stroke))
    for _ in range(int(10 * stroke.duration * rate)):
        outcome = f.tick(dt=1.0 / rate)
        if outcome is not None:
            return outcome
    raise AssertionError("the stroke never finished")


@pytest.mark.parametrize("profile", ["triangular", "smooth"])
@pytest.mark.parametrize("params", [ModelParams(c_star=1.0), ModelParams(c_star=2.0, i_star=0.3, u_star=1.5)])
@pytest.mark.parametrize("sweeps_deg, peak_right", [((60.0, 120.0), 0.7), ((140.0, 50.0), 0.123), ((45, 160), 0.93)])
def test_a_stroke_flown_at_1khz_ends_where_the_adaptive_reference_does(profile, params, sweeps_deg, peak_right):
    # Peak times chosen off the 1 ms grid on purpose: the ticks must be split at the kinks.
    right, left = np.radians(sweeps_deg)
    stroke = Stroke(profile=profile, sweep_right=right, sweep_left=left, peak_right=peak_right,
                    peak_left=1 - peak_right, duration=0.1)
    truth = simulate(params=params, profile=profile, sweep_right=right, sweep_left=left,
                     peak_right=peak_right, peak_left=1 - peak_right)
    outcome = fly(flight(params), stroke)
    assert abs(math.degrees(outcome.flown_roll - truth.roll_final)) <= 1e-3
    # dψ/dτ → dψ/dt: divide by t_f.
    assert outcome.final_roll_rate == pytest.approx(truth.roll_rate_final / 0.1, abs=1e-3)
    assert outcome.max_wing_tracking_error == 0.0


def test_a_zero_momentum_stroke_ends_at_rest_and_each_trial_starts_from_rest():
    params = ModelParams(c_star=1.0)
    solution = solve_peak_times(params=params, profile="triangular", sweep_right=1.0, sweep_left=2.0)
    stroke = Stroke(profile="triangular", sweep_right=1.0, sweep_left=2.0, peak_right=float(solution.peak_right),
                    peak_left=float(solution.peak_left), duration=0.1)
    f = flight(params)
    first = fly(f, stroke)
    second = fly(f, stroke)
    assert abs(first.final_roll_rate) < 1e-3
    assert second.flown_roll == pytest.approx(first.flown_roll, abs=1e-12)  # not accumulated


def test_a_lagging_servo_costs_roll_and_says_how_much_it_lagged():
    params = ModelParams(c_star=1.0)
    stroke = Stroke(profile="smooth", sweep_right=1.0, sweep_left=2.0, peak_right=0.7, peak_left=0.3, duration=0.1)
    ideal = fly(flight(params), stroke)
    lagged = fly(flight(params, servo=lambda: LagServo(time_constant=0.01, max_speed=30.0, max_accel=1e5)), stroke)
    assert lagged.max_wing_tracking_error > math.radians(5.0)
    assert abs(lagged.flown_roll - ideal.flown_roll) > math.radians(0.5)


def test_streamed_setpoints_are_checked_once_each_and_never_reach_the_servos_out_of_limits():
    f = flight(ModelParams(c_star=1.0))
    f.stream(right=math.nan, left=0.2)
    f.stream(right=5.0, left=0.2)
    for _ in range(50):
        f.tick(dt=1e-3)
        assert LIMITS.low <= f.wings[0] <= LIMITS.high
    assert (f.limiter.nonfinite_count, f.limiter.angle_clamp_count) == (1, 1)
    assert f.wings == pytest.approx((LIMITS.high, 0.2))


def test_an_asymmetric_stream_rolls_the_body_the_model_md_way():
    f = flight(ModelParams(c_star=1.0))
    for k in range(1, 101):
        f.stream(right=0.0, left=1.0 * k / 100)  # left wing down-stroke alone
        f.tick(dt=1e-3)
    assert f.rig.state.roll > 0.0  # right bank


def test_reset_drops_the_queue_and_returns_to_rest():
    f = flight(ModelParams(c_star=1.0))
    stroke = Stroke(profile="triangular", sweep_right=1.0, sweep_left=2.0, peak_right=0.6, peak_left=0.4,
                    duration=0.1)
    f.queue(StrokeTicket(stroke=stroke))
    for _ in range(30):
        f.tick(dt=1e-3)
    f.reset()
    assert not f.busy and f.rig.state.roll == 0.0 and f.wings == (0.0, 0.0)


def test_the_roll_sensor_adds_its_bias_and_noise_of_the_stated_size():
    sensor = RollSensor(noise_stddev=0.01, bias=0.05, seed=3)
    samples = np.array([sensor.measure(roll=0.2) for _ in range(4000)])
    assert samples.mean() == pytest.approx(0.25, abs=1e-3)
    assert samples.std() == pytest.approx(0.01, rel=0.05)
    with pytest.raises(ValueError, match="noise_stddev"):
        RollSensor(noise_stddev=-1.0)


# --- bounded schedule: same rows whatever the chunk size, bounded memory whatever the stroke

def _trajectory(f: RigFlight, stroke: Stroke, *, rate: float) -> tuple[list, object]:
    """Every tick's rig state and wing angles over one stroke, and its outcome."""
    f.queue(StrokeTicket(stroke=stroke))
    states = []
    for _ in range(int(2 * stroke.duration * rate) + 10):
        outcome = f.tick(dt=1.0 / rate)
        states.append((f.rig.state, f.wings))
        if outcome is not None:
            return states, outcome
    raise AssertionError("the stroke never finished")


@pytest.mark.parametrize("chunk", [1, 7, 70, 999])
@pytest.mark.parametrize("profile", ["triangular", "smooth"])
def test_the_schedule_sampled_in_chunks_flies_exactly_the_stroke_sampled_at_once(monkeypatch, chunk, profile):
    # Kinks at 0.07 s (tick 70: on a boundary of chunks of 7 and 70) and 0.03 s; 0.1234 s is not a whole tick.
    params = ModelParams(c_star=2.0, i_star=0.3, u_star=1.5)
    stroke = Stroke(profile=profile, sweep_right=1.0, sweep_left=2.3, peak_right=0.7 / 1.234, peak_left=0.3 / 1.234,
                    duration=0.1234)
    monkeypatch.setattr(flight_module, "SCHEDULE_CHUNK", 10**9)
    whole, whole_outcome = _trajectory(flight(params), stroke, rate=1000.0)
    monkeypatch.setattr(flight_module, "SCHEDULE_CHUNK", chunk)
    chunked, chunked_outcome = _trajectory(flight(params), stroke, rate=1000.0)
    assert chunked == whole  # bit for bit, every tick
    assert chunked_outcome == whole_outcome


def test_a_stroke_longer_than_one_chunk_still_ends_where_the_adaptive_reference_does():
    params = ModelParams(c_star=1.0, i_star=0.2)
    stroke = Stroke(profile="triangular", sweep_right=0.8, sweep_left=2.0, peak_right=0.6123, peak_left=0.3877,
                    duration=2.5)  # 2500 ticks at 1 kHz: three chunks
    truth = simulate(params=params, profile="triangular", sweep_right=0.8, sweep_left=2.0, peak_right=0.6123,
                     peak_left=0.3877)
    outcome = fly(flight(params, duration=2.5), stroke)
    assert abs(math.degrees(outcome.flown_roll - truth.roll_final)) <= 1e-3
    assert outcome.final_roll_rate == pytest.approx(truth.roll_rate_final / 2.5, abs=1e-3)


def test_the_longest_stroke_at_the_highest_physics_rate_is_scheduled_in_bounded_memory():
    # 13.2: the schedule was one entry per tick up front: 1e6 ticks here (~300 MB); a 1e4 s stroke took 3.3 GB.
    stroke = Stroke(profile="smooth", sweep_right=1.0, sweep_left=2.0, peak_right=0.6, peak_left=0.4, duration=10.0)
    f = flight(ModelParams(c_star=1.0), duration=10.0)
    f.queue(StrokeTicket(stroke=stroke))
    tracemalloc.start()
    try:
        for _ in range(3 * flight_module.SCHEDULE_CHUNK):  # across chunk boundaries
            assert f.tick(dt=1e-5) is None
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2_000_000, peak  # bytes: a chunk of 1000 rows is ~0.3 MB


# --- the queue bound, reset and reconfigure: every queued stroke gets exactly one outcome

def _stroke(duration: float = 0.1) -> Stroke:
    return Stroke(profile="triangular", sweep_right=1.0, sweep_left=2.0, peak_right=0.6, peak_left=0.4,
                  duration=duration)


def test_a_stroke_queued_beyond_the_bound_supersedes_the_oldest_waiting_one_never_the_flying_one():
    f = RigFlight(rig=RigSimulator(params=ModelParams(c_star=1.0), stroke_duration=0.1), servo_right=IdealServo(),
                  servo_left=IdealServo(), limits=LIMITS, max_queued=2,
                  trial_from_rest=True)
    tickets = [StrokeTicket(stroke=_stroke(), command_id=i) for i in range(1, 6)]
    assert f.queue(tickets[0]) is None
    f.tick(dt=1e-3)  # 1 is flying
    assert f.queue(tickets[1]) is None and f.queue(tickets[2]) is None and f.queued == 2
    superseded = f.queue(tickets[3])
    assert superseded.ticket is tickets[1] and superseded.status == SUPERSEDED
    assert superseded.reason.startswith("superseded by command 4 while waiting")
    assert math.isnan(superseded.flown_roll) and math.isnan(superseded.roll_error)
    assert f.queue(tickets[4]).ticket is tickets[2]
    flown = []
    for _ in range(1000):
        outcome = f.tick(dt=1e-3)
        if outcome is not None:
            flown.append(outcome)
    assert [o.ticket.command_id for o in flown] == [1, 4, 5] and all(o.status == FLOWN for o in flown)
    assert not f.busy and f.queued == 0


def test_without_a_bound_nothing_is_superseded_and_a_bound_below_one_is_refused():
    f = flight(ModelParams(c_star=1.0))
    assert all(f.queue(StrokeTicket(stroke=_stroke(), command_id=i)) is None for i in range(100))
    assert f.queued == 100
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="max_queued"):
            RigFlight(rig=RigSimulator(params=ModelParams(c_star=1.0), stroke_duration=0.1),
                      servo_right=IdealServo(), servo_left=IdealServo(), limits=LIMITS, max_queued=bad)


def test_reset_mid_stroke_reports_the_flying_stroke_interrupted_at_the_cut_and_the_waiting_ones_superseded():
    f = flight(ModelParams(c_star=1.0))
    tickets = [StrokeTicket(stroke=_stroke(), command_id=i, predicted_roll=0.1) for i in (1, 2, 3)]
    for ticket in tickets:
        f.queue(ticket)
    for _ in range(40):
        f.tick(dt=1e-3)
    roll_at_cut, rate_at_cut = f.rig.state.roll, f.rig.state.roll_rate
    assert abs(roll_at_cut) > 1e-3
    cut, *dropped = f.reset(reason="~/reset")
    assert cut.ticket is tickets[0] and cut.status == INTERRUPTED
    assert cut.reason == "interrupted by ~/reset at 0.04 s of the 0.1 s stroke"
    assert (cut.flown_roll, cut.final_roll_rate) == (roll_at_cut, rate_at_cut)
    assert cut.roll_error == pytest.approx(roll_at_cut - 0.1)
    assert [o.ticket for o in dropped] == tickets[1:]
    assert all(o.status == SUPERSEDED and o.reason == "dropped from the queue by ~/reset before it started"
               and math.isnan(o.flown_roll) for o in dropped)
    assert not f.busy and f.rig.state.roll == 0.0 and f.wings == (0.0, 0.0)
    assert f.reset() == []  # nothing left to report


def test_reconfigure_mid_stroke_interrupts_it_keeps_the_queue_and_the_counters_and_flies_on_the_new_rig():
    params_1, params_2 = ModelParams(c_star=1.0), ModelParams(c_star=3.0)
    f = flight(params_1)
    f.stream(right=math.nan, left=0.0)  # counted before the strokes
    first, second = StrokeTicket(stroke=_stroke(), command_id=1), StrokeTicket(stroke=_stroke(), command_id=2)
    f.queue(first)
    f.queue(second)
    for _ in range(30):
        f.tick(dt=1e-3)
    cut = f.reconfigure(rig=RigSimulator(params=params_2, stroke_duration=0.1), servo_right=IdealServo(),
                        servo_left=IdealServo(), limits=LIMITS, reason="a parameter change (c_star)")
    assert cut.ticket is first and cut.status == INTERRUPTED
    assert cut.reason == "interrupted by a parameter change (c_star) at 0.03 s of the 0.1 s stroke"
    assert f.queued == 1 and f.rig.state.roll == 0.0 and f.limiter.nonfinite_count == 1
    outcome = None
    while outcome is None:
        outcome = f.tick(dt=1e-3)
    assert outcome.ticket is second and outcome.status == FLOWN
    assert outcome.flown_roll == pytest.approx(fly(flight(params_2), _stroke()).flown_roll, abs=1e-12)
    assert f.reconfigure(rig=RigSimulator(params=params_1, stroke_duration=0.1), servo_right=IdealServo(),
                         servo_left=IdealServo(), limits=LIMITS) is None  # nothing flying: nothing to report
