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
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.hardware.backend import ServoBackend, Telemetry
from rollflap_ros.hardware.calibration import calibration_from_dict
from rollflap_ros.hardware.serial_link import LinkState
from rollflap_ros.hardware.streamer import SetpointStreamer
from rollflap_ros.hardware.stroke_player import Phase, StrokePlayer

# Real time against an emulated device on a pty: runs with the DDS tests, at full priority (Makefile `test`).
pytestmark = pytest.mark.device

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
        self._receive_telemetry(Telemetry(stamp=self._clock(), right=right + bias, left=left - bias,
                                          measured=self.measured, roll=self.roll, roll_rate=self.roll_rate))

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
         park_speed=None, preposition_speed=1.0, watchdog_timeout=0.25, **cal):
    clock = Clock()
    backend = LoopBackend(calibration=calibration(**cal), start=start, bias=bias, measured=measured, clock=clock,
                          keepalive_period=1000.0)
    backend.open(port="loop://", baud=115200, allow_loopback=True)
    player = StrokePlayer(watchdog_timeout=watchdog_timeout, settle_time=settle_time,
                          preposition_speed=preposition_speed)
    streamer = SetpointStreamer(backend=backend, player=player, period=TICK, result_delay=result_delay,
                                park_speed=park_speed, clock=clock)
    return streamer, backend, clock


def tick(streamer, clock, k: int, *, roll: float | None = None, roll_rate: float | None = None):
    """Tick number ``k`` (at k/64 s); the encoder reads ``roll`` (and ``roll_rate``) from this tick on."""
    clock.now = k * TICK
    if roll is not None:
        streamer.backend.roll = roll
    if roll_rate is not None:
        streamer.backend.roll_rate = roll_rate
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
    # Read at the stroke's own instants, not at the release (tick 12, 12/128 rad): the roll at its start (tick 2) was
    # 2/128 rad and at its planned end (tick 10) 10/128: flown 8/128; error = flown - 1/16.
    assert outcome.flown_roll == 8 / 128
    assert outcome.roll_error == 8 / 128 - 0.0625
    # The loopback "servos" report exactly the setpoint sent before each telemetry frame: no tracking error.
    assert outcome.max_wing_tracking_error == 0.0 and outcome.status == "flown" and outcome.reason == ""
    assert outcome.setpoints_rejected == outcome.setpoints_clamped == 0
    assert math.isnan(outcome.return_roll) and math.isnan(outcome.return_roll_rate)  # no return planned, none flown
    # The stroke's own setpoints went out: mid-stroke the right wing is where the stroke puts it 4 ticks in.
    assert reports[6].sent.right == pytest.approx(float(STROKE.wings(t=4 * TICK)[0]))
    assert (reports[10].sent.right, reports[10].sent.left) == pytest.approx((0.5, 0.25))


# --- timing: every outcome says how its setpoints went out (issue 21 item 3)

def test_a_stroke_streamed_on_every_tick_is_timing_ok_with_its_gap_one_period():
    streamer, backend, clock = make()
    # The loop backend plays each setpoint as it arrives (no playout delay): the budget is three stream periods.
    assert backend.playout_delay == 0.0 and streamer.gap_budget == 3 * TICK
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=3), now=0.0)
    (outcome,) = [r for k in range(14) for r in tick(streamer, clock, k).results]
    # Ticks 2 (start) to 10 (finish), one per period: every gap is exactly one tick.
    assert outcome.status == "flown" and outcome.timing_ok is True and outcome.max_setpoint_gap == TICK
    stats = streamer.take_stats(now=clock.now)
    assert stats.late_strokes == () and stats.max_period_s == TICK


def test_a_stall_inside_a_stroke_beyond_the_budget_makes_it_not_timing_ok_and_it_is_named_in_the_stats():
    from rollflap_ros.hardware.streamer import timing_problem

    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=4), now=0.0)
    # The stream timer misses ticks 5 to 8 (an executor busy elsewhere): tick 4, then tick 9, 5 periods later. The
    # stroke (ticks 2 to 10) is sampled at 4/64 s and then at 9/64 s: what lay between never reached the servos.
    reports = [tick(streamer, clock, k) for k in range(14) if not 5 <= k <= 8]
    (outcome,) = [r for report in reports for r in report.results]
    assert outcome.status == "flown" and outcome.max_setpoint_gap == 5 * TICK and outcome.timing_ok is False
    stats = streamer.take_stats(now=clock.now)
    assert stats.late_strokes == ((4, 5 * TICK),) and stats.max_period_s == 5 * TICK
    # 10 ticks, 9 periods over 13/64 s: 44.3 Hz, below 90 % of 64 Hz; and the stroke is named.
    problem = timing_problem(stats, stream_rate=1 / TICK, gap_budget=streamer.gap_budget)
    assert problem.startswith("stream at 44 Hz, below 90% of 64 Hz, longest period 78.1 ms; ")
    assert problem.endswith("1 stroke(s) not played on time (4): a setpoint gap of up to 78.1 ms, beyond the "
                            "46.9 ms budget")
    # The next window holds neither: it starts empty.
    assert streamer.take_stats(now=clock.now).late_strokes == ()


def test_a_stall_within_the_budget_and_outside_the_stroke_costs_nothing():
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=5), now=0.0)
    # Tick 1 (before the stroke starts) and tick 6 (a 2-period gap inside it, within the 3-period budget) missed.
    reports = [tick(streamer, clock, k) for k in range(14) if k not in (1, 6)]
    (outcome,) = [r for report in reports for r in report.results]
    assert outcome.max_setpoint_gap == 2 * TICK and outcome.timing_ok is True


def test_the_budget_is_three_periods_whatever_the_playout_delay_and_a_stroke_never_started_has_no_timing():
    from rollflap_ros.domain.outcome import REFUSED

    streamer, backend, clock = make()
    assert SetpointStreamer(backend=backend, player=StrokePlayer(watchdog_timeout=1.0), period=TICK,
                            result_delay=0.0, gap_budget=0.02).gap_budget == 0.02
    with pytest.raises(ValueError, match="gap_budget must be finite and > 0 s"):
        SetpointStreamer(backend=backend, player=StrokePlayer(watchdog_timeout=1.0), period=TICK, result_delay=0.0,
                         gap_budget=math.nan)

    class Playing(LoopBackend):
        playout_delay = 0.5  # s: a buffer absorbs late arrival; a gap between samples still bends the stroke

    rig = Playing(calibration=calibration(), clock=clock, keepalive_period=1000.0)
    assert SetpointStreamer(backend=rig, player=StrokePlayer(watchdog_timeout=1.0), period=TICK,
                            result_delay=0.0).gap_budget == 3 * TICK
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=6), now=0.0)
    (refused,) = streamer.deactivate()
    assert refused.status == REFUSED and refused.timing_ok is False and math.isnan(refused.max_setpoint_gap)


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
    # Servos found at (1/2, 1/2); safe pose (0, 1/4); 4 rad/s at 1/64 s per tick = 1/16 rad per tick. Parking goes at
    # preposition_speed, here 8 rad/s: above the calibrated 4 rad/s, so it goes at the speed limit.
    streamer, backend, clock = make(start=(0.5, 0.5), max_speed=4.0, safe_pose=(0.0, 0.25), preposition_speed=8.0)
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
    # The watchdog's move goes at preposition_speed, 8 rad/s here, capped at the calibrated 4 rad/s: 1/16 per tick.
    streamer, backend, clock = make(start=(0.25, 0.0), max_speed=4.0, preposition_speed=8.0)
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
    # Parking at preposition_speed 100 rad/s (the calibrated limit): one step of at most 100/64 rad.
    other, other_backend, _ = make(start=(0.25, 0.25), preposition_speed=100.0)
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


class LateServosBackend(LoopBackend):
    """A device that plays every setpoint exactly ``playout_delay`` after its sample time (as the rig link v2 does)
    and whose servos then stand ``lag`` [s] behind: its telemetry reports the setpoint due ``lag`` before now."""

    playout_delay = 2 * TICK

    def __init__(self, *, lag: float = 0.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.lag = lag
        self.played: list[tuple[float, float, float]] = []  # (sample time [s], right, left [rad]) as sent

    def _setpoint_bytes(self, right: int, left: int, *, sample_time: float) -> bytes:
        self.played.append((sample_time, right / 1e6, left / 1e6))  # scale 1e6 device units per rad, neutral 0
        return super()._setpoint_bytes(right, left, sample_time=sample_time)

    def _handle_rx(self, data: bytes) -> None:
        self.frames_received += 1
        now = self._clock()
        due = [p for p in self.played if p[0] + self.playout_delay + self.lag <= now + 1e-12]
        right, left = (due[-1][1], due[-1][2]) if due else self.start
        self._receive_telemetry(Telemetry(stamp=now, right=right, left=left, measured=True, roll=0.0,
                                          roll_rate=0.0))


@pytest.mark.parametrize("lag_ticks", [0, 1])
def test_the_tracking_error_compares_with_the_setpoint_the_device_is_playing_not_the_one_just_sent(lag_ticks):
    """A device that plays each setpoint a playout delay late reads no tracking error when its servos are exact; a
    servo one tick behind reads the stroke's largest change over one tick, as a lagging servo should."""
    clock = Clock()
    backend = LateServosBackend(calibration=calibration(), lag=lag_ticks * TICK, clock=clock,
                                keepalive_period=1000.0)
    backend.open(port="loop://", baud=115200, allow_loopback=True)
    streamer = SetpointStreamer(backend=backend, player=StrokePlayer(watchdog_timeout=0.25, settle_time=2 * TICK,
                                                                     preposition_speed=1.0),
                                period=TICK, result_delay=2 * TICK, clock=clock)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=3), now=0.0)
    _, results = fly_until(streamer, clock, 0, 20)
    (outcome,) = results
    sent = np.array([(r, l) for t, r, l in backend.played])
    largest_step = float(np.max(np.abs(np.diff(sent, axis=0))))
    assert largest_step > 0.05  # the stroke moves the wings: comparing with the last sent would read this much
    expected = 0.0 if lag_ticks == 0 else largest_step
    # Within one device unit (1e-6 rad): the device plays the setpoint rounded to its units, the host keeps it in rad.
    assert outcome.max_wing_tracking_error == pytest.approx(expected, abs=1e-6)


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
    # Found at (1/2, 1/4); 4 rad/s limit at 1/64 s: 1/16 rad per step, 8 steps for the right wing (parking at
    # preposition_speed, 8 rad/s here: capped at the limit).
    streamer, backend, clock = make(start=(0.5, 0.25), max_speed=4.0, preposition_speed=8.0)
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


# ---- the planned return stroke (issue 11) ---------------------------------------------------------------------------

# The return after STROKE: the right wing back over 8 ticks, the left over 4, both from the down-stroke's end pose.
RETURN = ReturnStroke(profile="triangular", sweep_right=0.5, sweep_left=0.25, duration_right=8 * TICK,
                      duration_left=4 * TICK)


def back(sweep: float, duration: float, t: float) -> float:
    """A triangular return of ``sweep`` [rad] over ``duration`` [s] peaking at half of it, at ``t`` [s], by hand:
    the down-stroke shape peaking at 1/2 is q = sweep 2 tau^2 up to tau = 1/2 and sweep (1 - 2 (1 - tau)^2) after,
    so the way back, sweep - q, is sweep (1 - 2 tau^2), then 2 sweep (1 - tau)^2, and 0 once back."""
    tau = min(t / duration, 1.0)
    return sweep * (1 - 2 * tau ** 2) if tau <= 0.5 else 2 * sweep * (1 - tau) ** 2


def fly_rolling(streamer, clock, k_from: int, k_to: int):
    """Ticks k_from .. k_to - 1, the encoder reading k/128 rad and k/256 rad/s at tick k; the reports by tick."""
    return {k: tick(streamer, clock, k, roll=k / 128, roll_rate=k / 256) for k in range(k_from, k_to)}


def test_a_planned_return_flies_after_the_down_stroke_and_its_result_comes_result_delay_after_the_return():
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=4, predicted_roll=0.0625, return_stroke=RETURN), now=0.0)
    reports = fly_rolling(streamer, clock, 0, 24)
    kinds = {k: [e.kind for e in r.events] for k, r in reports.items() if r.events}
    # Started at tick 2 and finished at 10 (as without a return); the return (8 ticks, the longer wing's) at 18.
    assert kinds == {2: ["started"], 10: ["finished"], 18: ["returned"]}
    # From the down-stroke's end pose at tick 10, each wing back over its own duration, then held at (0, 0).
    for k in range(10, 24):
        t = (k - 10) * TICK
        assert (reports[k].sent.right, reports[k].sent.left) == (back(0.5, 8 * TICK, t), back(0.25, 4 * TICK, t)), k
    assert (reports[18].sent.right, reports[18].sent.left) == (0.0, 0.0) and streamer.phase is Phase.HOLDING
    released = {k: r.results for k, r in reports.items() if r.results}
    assert list(released) == [20]  # result_delay (2 ticks) after the return's end, not after the down-stroke's
    (outcome,) = released[20]
    # The down-stroke read at its end (tick 10) while the return already flew: 10/128 - 2/128, 10/256 rad/s.
    assert (outcome.flown_roll, outcome.final_roll_rate) == (8 / 128, 10 / 256)
    assert outcome.roll_error == 8 / 128 - 0.0625
    # The return: from there to its end (tick 18), 18/128 - 10/128, and the rate there, not at the release (tick 20).
    assert (outcome.return_roll, outcome.return_roll_rate) == (8 / 128, 18 / 256)
    assert outcome.status == "flown" and outcome.reason == "" and outcome.max_wing_tracking_error == 0.0


def test_the_returns_setpoints_count_for_its_stroke_and_the_next_stroke_waits_for_the_return():
    # Right wing limited to 3/8 rad: the down-stroke clamps 3 setpoints (see the per-stroke test above), its return
    # 2 more: 0.5 (1 - 2/64) = 0.484 and 0.5 (1 - 2/16) = 0.4375 one and two ticks in, then 0.5 (1 - 18/64) = 0.359.
    assert sum(back(0.5, 8 * TICK, i * TICK) > 0.375 for i in range(1, 9)) == 2
    streamer, backend, clock = make(limits=(-1.0, 0.375))
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=1, return_stroke=RETURN), now=0.0)
    streamer.play(StrokeTicket(stroke=STROKE, command_id=2), now=0.0)
    reports = fly_rolling(streamer, clock, 0, 60)
    results = [r for report in reports.values() for r in report.results]
    assert [(r.ticket.command_id, r.setpoints_clamped) for r in results] == [(1, 5), (2, 3)]
    starts = [k for k, r in reports.items() for e in r.events if e.kind == "started"]
    # The return ends at tick 18, at the start pose: stroke 2 is taken at the next tick, 19, and starts settle_time
    # (2 ticks) later, as stroke 1 did from tick 0.
    assert starts == [2, 21]
    assert math.isnan(results[1].return_roll) and math.isnan(results[1].return_roll_rate)


def cut_by(streamer, backend, clock, how: str, k: int):
    """Cut what flies at tick ``k`` ``how``; the outcomes that reports."""
    if how == "e-stop":
        return streamer.estop()
    if how == "deactivate":
        return streamer.deactivate()
    if how == "link lost":
        backend._link.mark_down("unplugged")
    else:  # a restart: what a reconnect does, the device's encoder restarts
        backend.handshake()
    return tick(streamer, clock, k, roll=0.0).results


@pytest.mark.parametrize("how, reason", [
    ("e-stop", "e-stop during its return"),
    ("deactivate", "driver deactivated during its return"),
    ("link lost", "link lost during its return: unplugged"),
    ("restart", "device restarted or reconnected during its return (its roll spans two device sessions)"),
])
def test_whatever_cuts_a_stroke_cuts_its_return_interrupted_with_the_reason_saying_so(how, reason):
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=6, return_stroke=RETURN), now=0.0)
    fly_rolling(streamer, clock, 0, 15)  # returning since tick 10
    assert streamer.phase is Phase.RETURNING
    cut = cut_by(streamer, backend, clock, how, 15)
    assert [(o.ticket.command_id, o.status, o.reason) for o in cut] == [(6, "interrupted", reason)]
    (outcome,) = cut
    if how == "restart":  # the roll spans two device sessions: nothing of it is known
        values = (outcome.flown_roll, outcome.final_roll_rate, outcome.return_roll, outcome.return_roll_rate)
        assert all(math.isnan(v) for v in values)
    else:  # the down-stroke's roll at its end (tick 10), the return's up to the last telemetry (tick 14)
        assert (outcome.flown_roll, outcome.final_roll_rate) == (8 / 128, 10 / 256)
        assert (outcome.return_roll, outcome.return_roll_rate) == (4 / 128, 14 / 256)
    assert streamer.phase is not Phase.RETURNING
    _, later = fly_until(streamer, clock, 16, 80)
    assert later == []  # the cut return does not come back, and nothing else is reported for it


def test_a_stroke_cut_in_its_down_stroke_reports_the_roll_up_to_the_cut_and_no_return():
    streamer, backend, clock = make(result_delay=4 * TICK)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=8, return_stroke=RETURN), now=0.0)
    fly_rolling(streamer, clock, 0, 8)  # flying since tick 2; its end would be at tick 10
    (outcome,) = streamer.estop()
    assert (outcome.status, outcome.reason) == ("interrupted", "e-stop")
    assert (outcome.flown_roll, outcome.final_roll_rate) == (5 / 128, 7 / 256)  # start (2) to the last frame (7)
    assert math.isnan(outcome.return_roll) and math.isnan(outcome.return_roll_rate)


class PlayoutBackend(LoopBackend):
    """A loopback "device" that plays each setpoint half a tick after its sample time, as the rig plays its stream."""

    playout_delay = TICK / 2


def test_the_rolls_are_read_at_the_strokes_instants_plus_the_playout_delay_between_two_frames():
    clock = Clock()
    backend = PlayoutBackend(calibration=calibration(), clock=clock, keepalive_period=1000.0)
    backend.open(port="loop://", baud=115200, allow_loopback=True)
    player = StrokePlayer(watchdog_timeout=0.25, settle_time=2 * TICK, preposition_speed=1.0)
    streamer = SetpointStreamer(backend=backend, player=player, period=TICK, result_delay=2 * TICK, clock=clock)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=5, return_stroke=RETURN), now=0.0)
    reports = fly_rolling(streamer, clock, 0, 24)
    (outcome,) = [r for report in reports.values() for r in report.results]
    # The return's end is played at 18.5 ticks; its telemetry is waited for result_delay (2 ticks) from there.
    assert [k for k, report in reports.items() if report.results] == [21]
    # Started at tick 2, down-stroke's end at 10, return's at 18 (as above), each played half a tick later: the
    # frames of ticks k and k + 1 (k/128 rad, k/256 rad/s) give the roll at k + 1/2 as their mean.
    assert (outcome.flown_roll, outcome.final_roll_rate) == (10.5 / 128 - 2.5 / 128, 10.5 / 256)
    assert (outcome.return_roll, outcome.return_roll_rate) == (18.5 / 128 - 10.5 / 128, 18.5 / 256)


def test_a_link_lost_after_the_return_before_its_end_was_measured_interrupts_the_stroke_and_says_so():
    streamer, backend, clock = make(result_delay=4 * TICK)
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=9, return_stroke=RETURN), now=0.0)
    reports = fly_rolling(streamer, clock, 0, 20)  # the down-stroke's end read at 14, returned at 18, due at 22
    assert [e.kind for e in reports[18].events] == ["returned"]
    backend._link.mark_down("unplugged")
    (outcome,) = tick(streamer, clock, 20, roll=1.0).results
    assert (outcome.status, outcome.reason) == ("interrupted", "link lost before the return's end was measured: "
                                                               "unplugged")
    # Telemetry had passed both ends (the last frame is tick 19's): each read at its end, 2 -> 10 -> 18.
    assert (outcome.flown_roll, outcome.return_roll, outcome.return_roll_rate) == (8 / 128, 8 / 128, 18 / 256)


# ---- never fling the wings: every move to the safe pose at preposition_speed at most ---------------------------------

def speeds(path) -> list[float]:
    """Each tick's largest joint speed [rad/s] along ``path``, a list of (right, left) setpoints one tick apart."""
    return [max(abs(b[0] - a[0]), abs(b[1] - a[1])) / TICK for a, b in zip(path, path[1:])]


def test_after_a_stroke_without_a_return_the_wings_go_to_the_safe_pose_at_preposition_speed():
    # The calibrated limit, 100 rad/s, would take the wings there in one tick (1.56 rad); preposition_speed is 1 rad/s.
    streamer, backend, clock = make(safe_pose=(0.0, 0.125))
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE), now=0.0)
    reports = [tick(streamer, clock, k) for k in range(80)]
    # Finished at tick 10, held for watchdog_timeout (16 ticks), then 32 ticks of 1/64 rad for the right wing.
    path = [(r.sent.right, r.sent.left) for r in reports[10:]]
    assert path[0] == (0.5, 0.25) and path[-1] == (0.0, 0.125)
    assert max(speeds(path)) == pytest.approx(1.0) and max(speeds(path)) <= 1.0 + 1e-12
    assert sum(v > 0 for v in speeds(path)) == 32
    assert backend.limiter.rate_limit_count == 0  # slow steps of its own: the limiter never had to shorten one


def test_after_an_estop_release_and_re_activation_the_wings_go_to_the_safe_pose_at_preposition_speed():
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE), now=0.0)
    for k in range(8):
        tick(streamer, clock, k)
    streamer.estop()
    where = backend.limiter.last
    assert where[0] > 0.25  # mid-stroke
    assert all(tick(streamer, clock, k).sent is None for k in range(8, 12))  # the e-stop cuts at once: nothing sent
    backend.start = where  # the device reports its servos where the e-stop left them
    streamer.activate()
    assert backend.limiter.last == where
    path = [where] + [(r.sent.right, r.sent.left) for r in (tick(streamer, clock, k) for k in range(12, 60))]
    assert path[-1] == (0.0, 0.0) and max(speeds(path)) <= 1.0 + 1e-12
    assert sum(v > 0 for v in speeds(path)) == math.ceil(where[0] * 64)


def test_park_speed_and_preposition_speed_above_the_calibrated_limit_go_at_the_limit_without_counting():
    # 4 rad/s limit: 1/16 rad per tick, whatever faster speed is asked for.
    streamer, backend, clock = make(start=(0.5, 0.0), max_speed=4.0, park_speed=50.0)
    streamer.activate()
    path = [(0.5, 0.0)] + [(r.sent.right, r.sent.left) for r in (tick(streamer, clock, k) for k in range(10))]
    assert path[8] == (0.0, 0.0) and speeds(path)[:8] == [4.0] * 8
    assert backend.limiter.rate_limit_count == 0


# ---- one meaning for every counter: a streamed pair counts once, when it arrives, as on the sim (issue 14) ----------

def test_a_held_streamed_pair_counts_once_when_it_arrives_however_many_ticks_it_is_re_sent():
    # Watchdog 1 s: each pair is held for the 50 ticks. Limits [-1, 1], 4 rad/s: 1/16 rad per tick.
    streamer, backend, clock = make(max_speed=4.0, watchdog_timeout=1.0)
    limiter = backend.limiter

    def counts():
        return (limiter.nonfinite_count, limiter.angle_clamp_count, limiter.rate_limit_count)

    streamer.activate()
    streamer.stream(right=5.0, left=0.25, now=0.0)  # out of range, and 1 rad away once clamped
    sent = [tick(streamer, clock, k).sent for k in range(50)]
    # Still limited at every tick it is sent: clamped to 1 rad, reached in steps of 1/16 rad, then held there.
    assert [(s.right, s.left) for s in sent] == [(min((k + 1) / 16, 1.0), min((k + 1) / 16, 0.25)) for k in range(50)]
    # 1 rad in 16 steps of 1/16: the first 15 shortened, the 16th lands on it exactly.
    assert all(s.angle_clamped for s in sent) and sum(s.rate_limited for s in sent) == 15
    assert counts() == (0, 1, 1)  # but counted once: clamped when it arrived, rate-limited at its first re-send
    streamer.stream(right=math.nan, left=0.0, now=50 * TICK)
    sent = [tick(streamer, clock, k).sent for k in range(50, 100)]
    assert all((s.right, s.left) == (1.0, 0.25) and s.nonfinite for s in sent)  # both wings hold at every tick
    assert counts() == (1, 1, 1)
    streamer.stream(right=5.0, left=0.25, now=100 * TICK)  # the same pair again is a new arrival: counted again
    tick(streamer, clock, 100)
    assert counts() == (1, 2, 1)  # where it was held already: not shortened


def test_streamed_pairs_count_as_the_sims_check_counts_them():
    """The same streamed pairs, each held for some ticks, on the simulated rig and on the driver's stream: the same
    rejected and clamped counts (the sim has no speed limit, so no rate-limited ones), and both as counted by hand."""
    from rollflap_ros.domain.limits import JointLimits
    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.sim.flight import RigFlight
    from rollflap_ros.sim.rig import RigSimulator
    from rollflap_ros.sim.servo import IdealServo

    pairs = [(math.nan, 0.0), (5.0, 0.25), (5.0, 0.25), (0.5, 0.5), (0.5, -3.0), (math.inf, -math.inf), (-2.0, 2.0)]
    # By hand: rejected the two with a non-finite angle; clamped the other four with an angle outside [-1, 1].
    expected = (2, 4)
    sim = RigFlight(rig=RigSimulator(params=ModelParams(c_star=1.0), stroke_duration=0.1), servo_right=IdealServo(),
                    servo_left=IdealServo(), limits=JointLimits(low=-1.0, high=1.0))
    streamer, backend, clock = make(watchdog_timeout=1.0)
    streamer.activate()
    k = 0
    for hold, (right, left) in enumerate(pairs, start=1):
        sim.stream(right=right, left=left)
        streamer.stream(right=right, left=left, now=k * TICK)
        for _ in range(hold):
            sim.tick(dt=TICK)
            tick(streamer, clock, k)
            k += 1
    assert (sim.limiter.nonfinite_count, sim.limiter.angle_clamp_count) == expected
    assert (backend.limiter.nonfinite_count, backend.limiter.angle_clamp_count) == expected


def test_a_streamed_pair_that_arrives_while_a_stroke_flies_is_not_the_strokes():
    streamer, backend, clock = make()
    streamer.activate()
    streamer.play(StrokeTicket(stroke=STROKE, command_id=3), now=0.0)
    reports = {}
    for k in range(16):
        if k == 5:  # mid-stroke: counted when it arrives (for /diagnostics), never sent during the stroke
            streamer.stream(right=math.nan, left=9.0, now=k * TICK)
            streamer.stream(right=0.1, left=9.0, now=k * TICK)
        reports[k] = tick(streamer, clock, k)
    (outcome,) = [r for report in reports.values() for r in report.results]
    assert (outcome.setpoints_rejected, outcome.setpoints_clamped, outcome.setpoints_rate_limited) == (0, 0, 0)
    assert (backend.limiter.nonfinite_count, backend.limiter.angle_clamp_count) == (1, 1)
