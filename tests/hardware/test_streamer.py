"""SetpointStreamer: the per-tick decision, parking, stroke bookkeeping and stream statistics, with numbers derived by
hand.

The device is a real :class:`ServoBackend` (its limiter, counters, e-stop latch and link) over pyserial's ``loop://``:
whatever the backend writes comes back at the next poll as "telemetry" carrying the roll the test sets, so the roll a
tick sees is the one set before that tick. Ticks fall on multiples of 1/64 s and the angles are dyadic, so the
limiter's steps and the player's phase changes are exact and the expected numbers are compared with ``==``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rollflap_ros.domain.outcome import StrokeTicket
from rollflap_ros.domain.stroke import Stroke
from rollflap_ros.hardware.backend import ServoBackend, Telemetry
from rollflap_ros.hardware.calibration import calibration_from_dict
from rollflap_ros.hardware.serial_link import LinkState
from rollflap_ros.hardware.streamer import SetpointStreamer
from rollflap_ros.hardware.stroke_player import Phase, StrokePlayer

TICK = 1.0 / 64  # s


class Clock:
    """A settable monotonic clock [s], shared by the backend, its link and the streamer."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class LoopBackend(ServoBackend):
    """A ServoBackend whose "device" is pyserial's loopback: every frame written comes back as a telemetry frame."""

    name = "rig"
    provides_feedback = True

    def __init__(self, *, start: tuple[float, float] = (0.0, 0.0), bias: float = 0.0, measured: bool = True,
                 **kwargs) -> None:
        super().__init__(**kwargs)
        self.start = start  # where the handshake finds the servos [rad]
        self.bias = bias  # the "servos" stand this far [rad] past every setpoint (a tracking error)
        self.measured = measured  # False: positions are the commanded ones (a Maestro)
        self.roll, self.roll_rate = 0.0, 0.0  # what the roll encoder reads [rad], [rad/s]
        self.handshakes = 0
        self.sample_times: list[float] = []  # what each setpoint was stamped with [s]

    def _handshake(self, link) -> tuple[float, float]:
        self.handshakes += 1
        return self.start

    def _setpoint_bytes(self, right: int, left: int, *, sample_time: float) -> bytes:
        self.sample_times.append(sample_time)
        return b"S"

    def _keepalive_bytes(self) -> bytes:
        return b"K"

    def _estop_bytes(self) -> bytes:
        return b"E"

    def _handle_rx(self, data: bytes) -> None:
        self.frames_received += 1
        right, left = self.limiter.last
        bias = self.bias if self.measured else 0.0
        self._telemetry = Telemetry(stamp=self._clock(), right=right + bias, left=left - bias, measured=self.measured,
                                    roll=self.roll, roll_rate=self.roll_rate)

    def _reset_parsers(self) -> None:
        pass

    def _parser_counters(self) -> tuple[int, int, int]:
        return (0, 0, 0)


def calibration(*, limits=(-1.0, 1.0), max_speed=100.0, safe_pose=(0.0, 0.0)):
    joint = dict(neutral=0, scale=1e6, direction=1, limits=list(limits), max_speed=max_speed)
    return calibration_from_dict(dict(
        backend="rig", safe_pose=dict(right_wing_flap=safe_pose[0], left_wing_flap=safe_pose[1]),
        joints=dict(right_wing_flap=dict(channel=0, **joint), left_wing_flap=dict(channel=1, **joint))))


def make(*, result_delay=2 * TICK, settle_time=2 * TICK, start=(0.0, 0.0), bias=0.0, measured=True,
         park_speed=None, **cal):
    clock = Clock()
    backend = LoopBackend(calibration=calibration(**cal), start=start, bias=bias, measured=measured, clock=clock,
                          keepalive_period=1000.0)
    backend.open(port="loop://", baud=115200, allow_loopback=True)
    player = StrokePlayer(watchdog_timeout=0.25, settle_time=settle_time, preposition_speed=1.0)
    streamer = SetpointStreamer(backend=backend, player=player, period=TICK, result_delay=result_delay,
                                park_speed=park_speed, clock=clock)
    return streamer, backend, clock


def tick(streamer, clock, k: int, *, roll: float | None = None):
    """Tick number ``k`` (at k/64 s); the encoder reads ``roll`` from this tick on."""
    clock.now = k * TICK
    if roll is not None:
        streamer.backend.roll = roll
    return streamer.tick(now=clock.now)


# A stroke of 8 ticks (0.125 s) whose right wing ends at 0.5 rad.
STROKE = Stroke(profile="triangular", sweep_right=0.5, sweep_left=0.25, peak_right=0.5, peak_left=0.5,
                duration=8 * TICK)


def test_a_stroke_result_comes_result_delay_after_the_finish_with_the_roll_flown_since_the_start():
    streamer, backend, clock = make()
    streamer.activate()
    assert streamer.play(StrokeTicket(stroke=STROKE, command_id=7, requested_roll=0.07, predicted_roll=0.0625),
                         now=0.0)
    reports = [tick(streamer, clock, k, roll=k / 128) for k in range(16)]
    kinds = {k: [e.kind for e in r.events] for k, r in enumerate(reports) if r.events}
    # Tick 0 takes the stroke (at the start pose since 0 s), it starts once settle_time (2 ticks) has passed, and
    # finishes when 8 ticks of it have: start at tick 2, finish at tick 10.
    assert kinds == {2: ["started"], 10: ["finished"]}
    released = {k: r.results for k, r in enumerate(reports) if r.results}
    # result_delay is 2 ticks: released at tick 12, not before, once.
    assert list(released) == [12]
    (outcome,) = released[12]
    assert outcome.ticket.command_id == 7
    # The roll at the start tick was 2/128 rad, the roll at release 12/128: flown 10/128; error = flown - 1/16.
    assert outcome.flown_roll == 10 / 128
    assert outcome.roll_error == 10 / 128 - 0.0625
    # The loopback "servos" report exactly the setpoint sent before each telemetry frame: no tracking error.
    assert outcome.max_wing_tracking_error == 0.0 and outcome.status == "flown" and outcome.reason == ""
    assert outcome.setpoints_rejected == outcome.setpoints_clamped == 0
    # The stroke's own setpoints went out: mid-stroke the right wing is where the stroke puts it 4 ticks in.
    assert reports[6].sent.right == pytest.approx(float(STROKE.wings(t=4 * TICK)[0]))
    assert (reports[10].sent.right, reports[10].sent.left) == pytest.approx((0.5, 0.25))


def test_each_setpoint_is_stamped_with_the_tick_time_it_was_sampled_at():
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE), now=0.0)
    for k in range(6):
        clock.now = k * TICK
        streamer.tick(now=clock.now)
        clock.now += 0.003  # the clock moves on before the write (a preempted tick): the stamp must not
    assert backend.sample_times == [k * TICK for k in range(6)]


def test_result_delay_zero_releases_the_result_in_the_finish_tick():
    streamer, backend, clock = make(result_delay=0.0)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE), now=0.0)
    reports = [tick(streamer, clock, k, roll=0.25 if k >= 10 else 0.0) for k in range(12)]
    assert [k for k, r in enumerate(reports) if r.results] == [10]
    assert reports[10].results[0].flown_roll == 0.25


def test_no_roll_encoder_gives_a_nan_result_not_a_missing_one():
    streamer, backend, clock = make()
    backend.roll = None
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, predicted_roll=0.1), now=0.0)
    results = [r for k in range(14) for r in tick(streamer, clock, k).results]
    assert len(results) == 1 and math.isnan(results[0].flown_roll) and math.isnan(results[0].roll_error)


def test_setpoint_counters_are_per_stroke_and_only_the_strokes_own_setpoints():
    # Right wing limited to 3/8 rad: the stroke's setpoints past it are clamped.
    streamer, backend, clock = make(limits=(-1.0, 0.375))
    streamer.activate()
    # Before the strokes: absurd streamed pairs (two non-finite angles, one out of range) - no stroke's.
    for k, pair in enumerate([(math.nan, 0.0), (5.0, math.inf)]):
        streamer.stream(right=pair[0], left=pair[1], now=k * TICK)
        tick(streamer, clock, k)
    # Per pair: both rejected (a NaN/inf angle), so the out-of-range 5.0 of the second is not counted as clamped.
    assert (backend.limiter.nonfinite_count, backend.limiter.angle_clamp_count) == (2, 0)
    results, k = [], 2
    for command_id in (1, 2):  # one after the other, so that streamed pairs take over during each hold
        streamer.play(StrokeTicket(stroke=STROKE, command_id=command_id), now=clock.now)
        finished_at = None
        while not (results and results[-1].ticket.command_id == command_id):
            report = tick(streamer, clock, k)
            results += report.results
            if any(e.kind == "finished" for e in report.events):
                finished_at = k
            if finished_at is not None and not report.results:
                # Held after the stroke, before its result is out: sent at the next tick, not the stroke's.
                streamer.stream(right=math.nan, left=9.0, now=clock.now)
            k += 1
            assert k < 200
    assert [r.ticket.command_id for r in results] == [1, 2]
    # Expected, by hand: the stroke's setpoints at 0, 1, ..., 8 ticks into it, right clamped above 3/8 rad. The
    # triangular speed profile peaking at half time puts the wing at 1 - 2 (1 - f)^2 of its sweep for f >= 1/2:
    # 0.71875 * 0.5 = 0.359 rad at f = 5/8 (not clamped), 0.4375 at 6/8, 0.484 at 7/8, 0.5 at 1: 3 clamped.
    assert sum(float(STROKE.wings(t=i * TICK)[0]) > 0.375 for i in range(9)) == 3
    assert [(r.setpoints_rejected, r.setpoints_clamped) for r in results] == [(0, 3), (0, 3)]
    # The streamed pairs during the holds did reach the limiter (2 per stroke), and were counted for no stroke.
    assert backend.limiter.nonfinite_count == 2 + 2 * 2


def test_profile_latency_is_arrival_to_the_first_setpoint_written_and_stats_start_a_new_window():
    streamer, backend, clock = make()
    streamer.activate()
    stats = streamer.take_stats(now=0.0)
    assert math.isnan(stats.profile_latency_max_s) and stats.achieved_rate_hz == 0.0
    assert math.isnan(stats.period_jitter_p99_s) and math.isnan(stats.telemetry_age_s)
    tick(streamer, clock, 0)
    streamer.play(StrokeTicket(stroke=STROKE), now=TICK / 2)  # arrives half a tick after tick 0
    reports = [tick(streamer, clock, k) for k in range(1, 5)]
    # Tick 1 takes it, at the start pose already; settle_time (2 ticks) later, at tick 3, its first setpoint goes
    # out (the clock reads the tick time): 3 ticks - 1/2 tick after it arrived.
    assert [r.events[0].kind if r.events else None for r in reports] == [None, None, "started", None]
    assert streamer.take_stats(now=clock.now).profile_latency_max_s == 3 * TICK - TICK / 2
    assert math.isnan(streamer.take_stats(now=clock.now).profile_latency_max_s)


def test_stream_stats_rate_jitter_and_telemetry_age_from_the_tick_times():
    streamer, backend, clock = make()
    streamer.activate()
    times = [0.0, 0.010, 0.021, 0.034, 0.044]  # periods 10, 11, 13, 10 ms against a nominal 1/64 s
    for t in times:
        clock.now = t
        streamer.tick(now=t)
    clock.now = 0.05
    stats = streamer.take_stats(now=0.05)
    periods = np.diff(times)
    assert stats.achieved_rate_hz == pytest.approx(1.0 / 0.011)
    # |T - 1/64| = 5.625, 4.625, 2.625, 5.625 ms; sorted 2.625, 4.625, 5.625, 5.625: p99 lies between the last two.
    assert stats.period_jitter_p99_s == pytest.approx(0.005625)
    assert stats.period_jitter_p99_s == pytest.approx(float(np.percentile(np.abs(periods - TICK), 99)))
    # The last telemetry arrived at the poll of the tick at 44 ms (the frame written at 34 ms came back).
    assert stats.telemetry_age_s == pytest.approx(0.05 - 0.044)
    clock.now = 0.06
    streamer.tick(now=0.06)  # one period in the new window
    assert streamer.take_stats(now=0.06).achieved_rate_hz == pytest.approx(1.0 / 0.016)


def test_jitter_p99_interpolates_between_deviations():
    streamer, backend, clock = make()
    for t in (0.0, TICK, 2 * TICK + 0.001, 3 * TICK + 0.004, 4 * TICK + 0.004):
        streamer.tick(now=t)
    # |T - 1/64| = 0, 1, 3, 0 ms; sorted 0, 0, 1, 3: p99 = 1 + 0.97 * (3 - 1) ms (linear interpolation).
    assert streamer.take_stats(now=0.1).period_jitter_p99_s == pytest.approx(0.001 + 0.97 * 0.002)


def test_parking_after_deactivate_ramps_to_the_safe_pose_at_the_speed_limit_and_ends_exactly_there():
    # Servos found at (1/2, 1/2); safe pose (0, 1/4); 4 rad/s at 1/64 s per tick = 1/16 rad per tick.
    streamer, backend, clock = make(start=(0.5, 0.5), max_speed=4.0, safe_pose=(0.0, 0.25))
    streamer.activate()
    streamer.stream(right=0.5, left=0.5, now=0.0)
    assert (tick(streamer, clock, 0).sent.right, backend.limiter.last) == (0.5, (0.5, 0.5))
    streamer.deactivate()
    assert streamer.parking and not streamer.active
    assert not streamer.stream(right=0.9, left=0.9, now=TICK)  # inactive: streamed setpoints are dropped
    sent = [tick(streamer, clock, k).sent for k in range(1, 12)]
    # Right needs 8 steps of 1/16 from 1/2 to 0, left 4 from 1/2 to 1/4 (then holds): 8 setpoints, then none.
    assert [(s.right, s.left) for s in sent[:8]] == [(0.5 - i / 16, max(0.5 - i / 16, 0.25)) for i in range(1, 9)]
    assert (sent[7].right, sent[7].left) == (0.0, 0.25) and not streamer.parking
    assert sent[8:] == [None, None, None]
    frames = backend.frames_sent
    tick(streamer, clock, 12)
    assert backend.frames_sent == frames  # parked and inactive: nothing more goes out


def test_active_without_input_sends_the_safe_pose_through_the_limiter():
    streamer, backend, clock = make(start=(0.25, 0.0), max_speed=4.0)
    streamer.activate()
    sent = [tick(streamer, clock, k).sent for k in range(6)]
    assert [s.right for s in sent] == [0.1875, 0.125, 0.0625, 0.0, 0.0, 0.0]  # and it keeps sending while active
    assert streamer.phase is Phase.IDLE


def test_inactive_streamer_ignores_profiles_and_sends_nothing():
    streamer, backend, clock = make()
    assert not streamer.play(StrokeTicket(stroke=STROKE), now=0.0)
    reports = [tick(streamer, clock, k) for k in range(20)]
    assert all(r.sent is None and not r.events and not r.results for r in reports)
    assert backend.frames_sent == 0


def test_estop_drops_the_stroke_sends_nothing_until_activate_re_handshakes():
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE), now=0.0)
    for k in range(5):
        tick(streamer, clock, k)  # the stroke is flying
    streamer.estop()
    assert backend.estopped
    frames = backend.frames_sent
    reports = [tick(streamer, clock, k) for k in range(5, 30)]
    assert all(r.sent is None and not r.results for r in reports)
    assert backend.frames_sent == frames  # the keepalive period is long: only setpoints could have gone out
    handshakes = backend.handshakes
    streamer.activate()
    assert backend.handshakes == handshakes + 1 and not backend.estopped
    report = tick(streamer, clock, 30)
    assert report.sent is not None and not report.events  # the dropped stroke does not come back
    streamer.activate()
    assert backend.handshakes == handshakes + 1  # no e-stop latched: no new handshake


def test_link_down_sends_nothing_and_close_sends_the_safe_pose_only_when_asked():
    streamer, backend, clock = make(start=(0.25, 0.25), max_speed=4.0)
    streamer.activate()
    tick(streamer, clock, 0)
    backend._link.mark_down("unplugged")  # as a failed read or write would
    assert backend.link_state is LinkState.DOWN
    assert tick(streamer, clock, 1).sent is None
    other, other_backend, _ = make(start=(0.25, 0.25))
    other.close(safe_pose=True)
    assert other_backend.limiter.last == (0.0, 0.0) and other_backend.frames_sent == 1
    assert other_backend.link_state is LinkState.CLOSED
    third, third_backend, _ = make(start=(0.25, 0.25))
    third.close(safe_pose=False)
    assert third_backend.limiter.last == (0.25, 0.25) and third_backend.frames_sent == 0


def test_bad_construction_parameters_are_refused():
    streamer, backend, clock = make()
    player = StrokePlayer(watchdog_timeout=0.1)
    for period, delay in ((0.0, 0.0), (math.nan, 0.0), (TICK, -0.1), (TICK, math.inf)):
        with pytest.raises(ValueError):
            SetpointStreamer(backend=backend, player=player, period=period, result_delay=delay)


# ---- what becomes of every stroke (issue 13.9) and the tracking error (issue 12.6) --------------------------------

def fly_until(streamer, clock, k_from: int, k_to: int, **kwargs):
    """Ticks k_from .. k_to - 1; returns (reports by tick, every result)."""
    reports = {k: tick(streamer, clock, k, **kwargs) for k in range(k_from, k_to)}
    return reports, [r for report in reports.values() for r in report.results]


def test_the_tracking_error_is_measured_minus_commanded_and_nan_without_measured_positions():
    # The "servos" stand 1/32 rad past (right) and short of (left) every setpoint.
    streamer, backend, clock = make(bias=1 / 32)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=1), now=0.0)
    _, results = fly_until(streamer, clock, 0, 16)
    assert [r.ticket.command_id for r in results] == [1] and results[0].max_wing_tracking_error == 1 / 32
    # A Maestro reports its commanded positions: no tracking error can be measured.
    streamer, backend, clock = make(bias=1 / 32, measured=False)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=2), now=0.0)
    _, results = fly_until(streamer, clock, 0, 16)
    assert [r.ticket.command_id for r in results] == [2] and math.isnan(results[0].max_wing_tracking_error)


def test_an_estop_mid_stroke_reports_it_interrupted_and_the_queued_ones_refused():
    streamer, backend, clock = make()
    streamer.activate()
    for command_id in (1, 2, 3):
        streamer.play(StrokeTicket(stroke=STROKE, command_id=command_id, predicted_roll=0.1), now=0.0)
    reports, results = fly_until(streamer, clock, 0, 6, roll=0.0)  # stroke 1 started at tick 2
    assert not results and [e.kind for e in reports[2].events] == ["started"]
    tick(streamer, clock, 6, roll=3 / 64)  # the body has rolled 3/64 rad by the cut
    cut = streamer.estop()
    assert backend.estopped
    assert [(r.ticket.command_id, r.status) for r in cut] == [(1, "interrupted"), (2, "refused"), (3, "refused")]
    assert cut[0].reason == "e-stop" and cut[0].flown_roll == 3 / 64 and cut[0].roll_error == 3 / 64 - 0.1
    assert cut[1].reason == cut[2].reason == "e-stop before the stroke started"
    assert all(math.isnan(r.flown_roll) for r in cut[1:])
    _, later = fly_until(streamer, clock, 7, 40)
    assert later == []  # nothing else comes for them, and nothing flies


def test_deactivate_mid_stroke_interrupts_it_and_parks_at_the_park_speed():
    # 4 rad/s park speed at 1/64 s per tick: 1/16 rad per tick (the speed limit, 100 rad/s, is far above).
    streamer, backend, clock = make(park_speed=4.0)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=5), now=0.0)
    fly_until(streamer, clock, 0, 8)
    position = backend.limiter.last
    assert position[0] > 0.25
    cut = streamer.deactivate()
    assert [(r.ticket.command_id, r.status, r.reason) for r in cut] == [(5, "interrupted", "driver deactivated")]
    reports, results = fly_until(streamer, clock, 8, 40)
    path = [position] + [(r.sent.right, r.sent.left) for r in reports.values() if r.sent is not None]
    steps = [max(abs(b[0] - a[0]), abs(b[1] - a[1])) for a, b in zip(path, path[1:])]
    assert len(steps) >= 5 and max(steps) <= 1 / 16 + 1e-12 and path[-1] == (0.0, 0.0)
    assert not streamer.parking and results == []


def test_a_lost_link_mid_stroke_reports_it_interrupted_at_once_and_the_next_stroke_flies_after_the_reconnect():
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=1), now=0.0)
    streamer.play(StrokeTicket(stroke=STROKE, command_id=2), now=0.0)
    fly_until(streamer, clock, 0, 5, roll=1 / 64)  # stroke 1 started at tick 2 (roll 1/64 then)
    tick(streamer, clock, 5, roll=5 / 64)  # the last telemetry before the loss: 5/64 rad
    backend._link.mark_down("unplugged")
    report = tick(streamer, clock, 6, roll=9 / 64)  # nothing arrives any more: the roll up to the cut is 4/64
    ((cut,),) = [report.results]
    assert (cut.ticket.command_id, cut.status) == (1, "interrupted") and cut.reason.startswith("link lost during")
    assert cut.flown_roll == 4 / 64 and report.sent is None
    # Reconnect (the backoff is 50 ms) and handshake: a new device session; stroke 1 does not come back, 2 flies.
    reports, results = fly_until(streamer, clock, 7, 40)
    assert backend.handshakes == 2 and backend.link_state is LinkState.CONNECTED
    assert [(r.ticket.command_id, r.status) for r in results] == [(2, "flown")]
    assert [e.ticket.command_id for r in reports.values() for e in r.events] == [2, 2]


def test_a_device_restart_mid_stroke_is_an_interrupted_stroke_without_a_roll():
    """Issue 13.9: a device restart mid-stroke reported flown 0.0 from two device sessions."""
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=1), now=0.0)
    fly_until(streamer, clock, 0, 5, roll=0.25)
    backend.handshake()  # what a reconnect does: the device may have restarted (its encoder reads 0 again)
    report = tick(streamer, clock, 5, roll=0.0)
    ((cut,),) = [report.results]
    assert (cut.ticket.command_id, cut.status) == (1, "interrupted") and "two device sessions" in cut.reason
    assert math.isnan(cut.flown_roll) and math.isnan(cut.final_roll_rate)
    _, results = fly_until(streamer, clock, 6, 40)
    assert results == []


def test_a_finished_stroke_whose_end_was_not_measured_yet_is_interrupted_by_a_lost_link():
    streamer, backend, clock = make(result_delay=4 * TICK)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=1), now=0.0)
    reports, results = fly_until(streamer, clock, 0, 12)  # finished at tick 10, due at 14
    assert results == [] and any(e.kind == "finished" for e in reports[10].events)
    backend._link.mark_down("unplugged")
    ((cut,),) = [tick(streamer, clock, 12).results]
    assert cut.status == "interrupted" and "before the stroke's end was measured" in cut.reason


def test_non_finite_streamed_pairs_are_counted_as_rejected_inputs_active_or_not():
    streamer, backend, clock = make()
    assert not streamer.stream(right=math.nan, left=0.0, now=0.0)  # inactive: dropped, and counted
    streamer.activate()
    for pair in [(0.1, 0.1), (math.inf, 0.1), (0.1, -math.inf), (math.nan, math.nan)]:
        assert streamer.stream(right=pair[0], left=pair[1], now=0.0)
    assert streamer.inputs_rejected == 4


def test_close_with_the_safe_pose_parks_through_the_limiter_never_in_one_jump():
    # Found at (1/2, 1/4); 4 rad/s limit at 1/64 s: 1/16 rad per step, 8 steps for the right wing.
    streamer, backend, clock = make(start=(0.5, 0.25), max_speed=4.0)
    sent = []
    original = backend.send_setpoints

    def record(**kwargs):
        out = original(**kwargs)
        sent.append((out.right, out.left))
        return out

    backend.send_setpoints = record
    outcomes = streamer.close(safe_pose=True, sleep=lambda s: None)
    assert outcomes == ()
    assert sent == [(0.5 - i / 16, max(0.25 - i / 16, 0.0)) for i in range(1, 9)]
    assert backend.link_state is LinkState.CLOSED
    # With the e-stop latched nothing is sent at all.
    streamer, backend, clock = make(start=(0.5, 0.25))
    streamer.estop()
    frames = backend.frames_sent
    streamer.close(safe_pose=True, sleep=lambda s: None)
    assert backend.frames_sent == frames and backend.limiter.last == (0.5, 0.25)
