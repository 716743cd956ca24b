"""Rig link v3: the driver's streamer hands whole strokes to the rig, which plays them on its own clock.

Against the rig emulator on a real pty (the firmware's behaviour, docs/rig-protocol.md "Strokes"), ticked by the
streamer as the driver ticks it. The flown rolls are checked against the planner's prediction (its quasi-steady maps,
not the emulator's integrator), and the host's ticks are stalled on purpose: a stroke the device plays does not depend
on when the host runs.
"""

import math
import time
from pathlib import Path

import pytest

from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, REFUSED, StrokeTicket
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.emulators.rig import RigEmulator
from rollflap_ros.hardware.backend import Telemetry
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.hardware.rig_backend import RigBackend
from rollflap_ros.hardware.stroke_player import Phase, StrokePlayer
from rollflap_ros.hardware.streamer import SetpointStreamer
from rollflap_ros.model.inverse import PlannerLimits, PlannerPolicy, RollPlanner
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.return_stroke import plan_return

pytestmark = pytest.mark.device

CAL = load_calibration(Path(__file__).resolve().parents[2] / "launch_scripts" / "calibration" / "rig.yaml")
PERIOD = 0.002
PARAMS = ModelParams(c_star=1.0)
PLANNER = RollPlanner(params=PARAMS, profile="triangular", limits=PlannerLimits(max_sweep=math.radians(160.0)),
                      policy=PlannerPolicy(), reference_duration=0.1)


def ticket(roll_deg: float, *, with_return: bool = False, command_id: int = 1) -> StrokeTicket:
    plan = PLANNER.plan(roll=math.radians(roll_deg), stroke_duration=0.1)
    stroke = Stroke(profile=plan.profile, sweep_right=plan.sweep_right, sweep_left=plan.sweep_left,
                    peak_right=plan.peak_right, peak_left=plan.peak_left, duration=plan.stroke_duration)
    back, back_roll = None, math.nan
    if with_return:
        back_plan = plan_return(params=PARAMS, stroke_duration=0.1, profile=plan.profile,
                                sweep_right=plan.sweep_right, sweep_left=plan.sweep_left, duration=0.2,
                                max_wing_speed=60.0)
        assert back_plan.feasible, back_plan.reason
        back, back_roll = ReturnStroke(**back_plan.stroke_args()), back_plan.predicted_roll
    return StrokeTicket(stroke=stroke, command_id=command_id, requested_roll=math.radians(roll_deg),
                        predicted_roll=plan.predicted_roll, return_stroke=back, predicted_return_roll=back_roll)


@pytest.fixture
def rig(request):
    version = getattr(request, "param", 3)
    with RigEmulator(telemetry_rate_hz=500, version=version) as emu:
        backend = RigBackend(calibration=CAL, telemetry_rate_hz=500)
        backend.open(port=emu.port, baud=1_000_000)
        player = StrokePlayer(watchdog_timeout=0.2, settle_time=0.05)
        streamer = SetpointStreamer(backend=backend, player=player, period=PERIOD, result_delay=0.03)
        streamer.activate()
        yield streamer, emu
        streamer.close(safe_pose=False)


def run(streamer, *, until, timeout=5.0, stall_at=None, stall=0.0):
    """Tick the streamer every PERIOD until ``until(results)``; one stall of ``stall`` s when ``stall_at(report)``."""
    results, deadline, stalled = [], time.monotonic() + timeout, False
    while time.monotonic() < deadline:
        report = streamer.tick(now=time.monotonic())
        results += report.results
        if until(results):
            return results
        if not stalled and stall_at is not None and stall_at(streamer):
            stalled = True
            time.sleep(stall)  # the host is starved: no tick, no frame read, no setpoint
        time.sleep(PERIOD)
    raise AssertionError(f"no result in {timeout} s: {results}")


def test_the_handshake_agrees_on_v3_and_the_rig_then_plays_strokes(rig):
    streamer, emu = rig
    assert streamer.backend.session_version == 3 and streamer.backend.plays_strokes
    assert emu.session_version == 3


@pytest.mark.parametrize("roll_deg", [20.0, -30.0])
def test_a_stroke_the_rig_plays_flies_as_planned_though_the_host_stalls_in_mid_stroke(rig, roll_deg):
    streamer, emu = rig
    t = ticket(roll_deg)
    streamer.play(t, now=time.monotonic())
    # The host stalls 60 ms as soon as the stroke is the device's: three times the v2 playout delay, which would bend
    # a streamed stroke by degrees.
    results = run(streamer, until=lambda r: len(r) == 1, stall_at=lambda s: s.phase is Phase.DEVICE, stall=0.06)
    outcome = results[0]
    assert outcome.status == FLOWN, outcome
    assert outcome.timing_ok and outcome.max_setpoint_gap == 0.0
    assert math.degrees(abs(outcome.flown_roll - t.predicted_roll)) < 0.05 + 0.005 * abs(roll_deg)
    assert outcome.setpoints_rate_limited == outcome.setpoints_clamped == outcome.setpoints_rejected == 0
    assert outcome.max_wing_tracking_error < 0.02  # the measured wings against the planned ones, by device time
    # The device played it: one STROKE, started, finished, and not one SETPOINT arrived between its start and its end.
    [(_, _, frame, arrival)] = emu.stroke_log
    kinds = [e.kind.name for e in emu.stroke_events]
    assert kinds == ["STARTED", "FINISHED"]
    start, end = (e.device_time_us * 1e-6 for e in emu.stroke_events)
    assert end - start == pytest.approx(t.stroke.duration, abs=1e-6)
    assert start - arrival >= emu.dt  # it came ahead of its start instant
    log_since = [entry for entry in emu.playout_log if start <= entry[0] <= end]
    assert not log_since, "the host streamed setpoints while the device played the stroke"
    # Afterwards the host holds the down-stroke's end pose from where the stroke left the wings (no jump back).
    assert streamer.backend.limiter.last == pytest.approx((t.stroke.sweep_right, t.stroke.sweep_left), abs=1e-9)


def test_a_stroke_and_its_return_are_played_by_the_rig_and_the_return_rolls_as_planned(rig):
    streamer, emu = rig
    t = ticket(25.0, with_return=True)
    streamer.play(t, now=time.monotonic())
    outcome = run(streamer, until=lambda r: len(r) == 1, stall_at=lambda s: s.phase is Phase.DEVICE, stall=0.05)[0]
    assert outcome.status == FLOWN and outcome.timing_ok, outcome
    assert math.degrees(abs(outcome.flown_roll - t.predicted_roll)) < 0.05 + 0.005 * 25.0
    # The return is planned to leave the body's roll rate as it was; it rolls the body back by what it plans.
    assert [e.kind.name for e in emu.stroke_events] == ["STARTED", "FINISHED", "RETURNED"]
    assert math.degrees(abs(outcome.return_roll - t.predicted_return_roll)) < 0.05 + 0.005 * abs(
        math.degrees(t.predicted_return_roll))
    assert abs(outcome.return_roll_rate) < 0.05
    assert streamer.backend.limiter.last == (0.0, 0.0)


def test_a_stroke_that_reaches_the_rig_after_its_start_is_refused_with_the_reason_and_never_moves_the_wings(rig):
    streamer, emu = rig
    backend = streamer.backend
    send = backend.send_stroke

    def late_send(**kwargs):  # the host is preempted between deciding the start and writing the frame
        time.sleep(streamer.stroke_lead + 0.03)
        return send(**kwargs)

    backend.send_stroke = late_send
    streamer.play(ticket(20.0, command_id=7), now=time.monotonic())
    outcome = run(streamer, until=lambda r: len(r) == 1)[0]
    assert outcome.status == REFUSED and outcome.ticket.command_id == 7
    assert "reached the device after its start instant" in outcome.reason and "stroke_lead" in outcome.reason
    assert not outcome.timing_ok and math.isnan(outcome.max_setpoint_gap)
    assert [e.kind.name for e in emu.stroke_events] == ["REFUSED"] and not emu.stroke_log
    assert max(abs(q) for q in emu.wings) < 1e-9  # never started
    # The next stroke flies as usual.
    backend.send_stroke = send
    streamer.play(ticket(-15.0, command_id=8), now=time.monotonic())
    assert run(streamer, until=lambda r: len(r) == 1)[0].status == FLOWN


def test_an_estop_in_mid_stroke_cuts_it_on_the_rig_and_reports_it_interrupted(rig):
    streamer, emu = rig
    streamer.play(ticket(30.0), now=time.monotonic())
    run(streamer, until=lambda r: streamer.phase is Phase.DEVICE and bool(emu.stroke_events))
    time.sleep(0.03)
    assert streamer.estop() == ()  # the rig's answer to its ESTOP comes first: then the outcome
    [outcome] = run(streamer, until=lambda r: len(r) == 1)
    assert outcome.status == INTERRUPTED and outcome.reason == "e-stop"
    time.sleep(0.05)
    wings = list(emu.wings)
    time.sleep(0.1)
    assert emu.wings == wings  # the servos are cut: the stroke no longer moves them
    assert [e.kind.name for e in emu.stroke_events] == ["STARTED", "ABORTED"]


def test_deactivating_in_mid_stroke_takes_the_wings_back_from_where_they_are_within_the_speed_limit(rig):
    streamer, emu = rig
    streamer.play(ticket(30.0), now=time.monotonic())
    run(streamer, until=lambda r: streamer.phase is Phase.DEVICE and bool(emu.stroke_events))
    time.sleep(0.04)
    streamer.tick(now=time.monotonic())
    seen_before = len(emu.setpoint_log)
    assert streamer.deactivate() == ()  # the rig is told to stop; the outcome follows its answer
    [outcome] = run(streamer, until=lambda r: len(r) == 1)
    assert outcome.status == INTERRUPTED and outcome.reason == "driver deactivated", outcome
    assert math.isfinite(outcome.flown_roll)  # the roll up to where the rig held the wings
    assert [e.kind.name for e in emu.stroke_events] == ["STARTED", "ABORTED"]
    assert emu.stroke_events[-1].code.name == "HOST_STOP"
    run(streamer, until=lambda r: not streamer.parking, timeout=10.0)
    # Nothing was sent between the stop and the rig's answer; the first setpoint after it starts where the rig held
    # the wings (its own record of them), one parking step away (1 rad/s), not where an older frame had them.
    assert list(emu.resumes) == [seen_before], (emu.resumes, seen_before)
    held = emu.resumes[seen_before]
    first = emu.setpoint_log[seen_before][2]
    assert max(abs(first.right - held[0]), abs(first.left - held[1])) <= 1.0 * 0.02 + 1e-5, (first, held)
    # Every setpoint of the way back: within the speed limit from the one before, the first from where the wings were.
    log = emu.setpoint_log[seen_before:]
    time.sleep(0.1)  # the last setpoints are played a playout delay after their stamps
    assert log and max(abs(q) for q in emu.wings) < 1e-3
    steps = [max(abs(b[2].right - a[2].right), abs(b[2].left - a[2].left)) / max(
        (b[2].host_time_us - a[2].host_time_us) * 1e-6, 1e-6) for a, b in zip(log, log[1:])]
    assert max(steps) <= 60.0 * 1.001


@pytest.mark.parametrize("rig", [2], indirect=True)
def test_a_v2_rig_keeps_the_stream(rig):
    streamer, emu = rig
    assert streamer.backend.session_version == 2 and not streamer.backend.plays_strokes
    streamer.play(ticket(20.0), now=time.monotonic())
    outcome = run(streamer, until=lambda r: len(r) == 1)[0]
    assert outcome.status == FLOWN and outcome.max_setpoint_gap > 0.0  # streamed: setpoints went out
    assert not emu.stroke_log


def test_a_stroke_beyond_the_speed_limit_is_streamed_through_the_limiter_and_counted(rig):
    streamer, emu = rig
    # Peak 2 x 2.5 / 0.05 = 100 rad/s: beyond 60 rad/s however late the ticks sample it.
    fast = Stroke(profile="triangular", sweep_right=2.5, sweep_left=2.0, peak_right=0.5, peak_left=0.5, duration=0.05)
    streamer.play(StrokeTicket(stroke=fast, command_id=3), now=time.monotonic())
    outcome = run(streamer, until=lambda r: len(r) == 1)[0]
    assert not emu.stroke_log  # beyond the speed limit: not handed over
    assert outcome.setpoints_rate_limited > 0


# ---- the host's side against a scripted rig: what it does with reports that do not fit, and when none come -------

class ScriptedRig:
    """A v3 rig whose reports the test writes: a LoopBackend that plays strokes, with one telemetry frame per poll
    (device clock = host clock here) at ``wings``, and the events the test queues."""

    @staticmethod
    def make():
        from tests.hardware.test_streamer import Clock, LoopBackend, calibration

        class Rig(LoopBackend):
            plays_strokes = True

            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.sent, self.stops, self.events, self.wings = [], [], [], (0.0, 0.0)

            def send_stroke(self, *, stroke, return_stroke, start):
                self.sent.append((stroke, return_stroke, start))
                return len(self.sent), start

            def stop_stroke(self, *, stroke_id):
                self.stops.append(stroke_id)
                return True

            def take_stroke_events(self):
                events, self.events = tuple(self.events), []
                return events

            def poll(self):
                super().poll()
                t = self._clock()
                self._receive_telemetry(Telemetry(stamp=t, right=self.wings[0], left=self.wings[1], measured=True,
                                                  device_time=t, roll=0.0, roll_rate=0.0, sample_time=t))

        clock = Clock()
        rig = Rig(calibration=calibration(limits=(-0.2, 2.9), max_speed=60.0), clock=clock, keepalive_period=1000.0)
        rig.open(port="loop://", baud=115200, allow_loopback=True)
        streamer = SetpointStreamer(backend=rig, player=StrokePlayer(watchdog_timeout=0.2, settle_time=0.004),
                                    period=0.002, result_delay=0.01, clock=clock, stroke_lead=0.05)
        streamer.activate()
        return streamer, rig, clock


def _event(rig, kind, t, code=0):
    from rollflap_ros.hardware.rig_backend import DeviceStrokeEvent
    from rollflap_ros.hardware.riglink import StrokeEventKind, StrokeRefusal

    rig.events.append(DeviceStrokeEvent(stroke_id=len(rig.sent), kind=StrokeEventKind[kind],
                                        code=StrokeRefusal(code), device_time=t, host_time=t, session=rig.session))


def _to_hand_over(streamer, rig, clock, command_id=1):
    streamer.play(ticket(20.0, command_id=command_id), now=clock.now)
    for _ in range(50):
        clock.now += 0.002
        streamer.tick(now=clock.now)
        if rig.sent:
            return rig.sent[-1][2]  # the start the stroke was given
    raise AssertionError("not handed over")


def _ticks(streamer, clock, n):
    out = []
    for _ in range(n):
        clock.now += 0.002
        report = streamer.tick(now=clock.now)
        out.append(report)
    return out


def test_an_end_reported_without_a_start_or_at_the_wrong_instant_is_never_flown_and_moves_nothing():
    for script in ("no start", "early end", "absurd start"):
        streamer, rig, clock = ScriptedRig.make()
        start = _to_hand_over(streamer, rig, clock)
        duration = rig.sent[-1][0].duration
        if script == "no start":
            _event(rig, "FINISHED", start + duration)
        elif script == "early end":  # right after the hand-over, while the wings are still at the start pose
            _event(rig, "STARTED", start)
            _event(rig, "FINISHED", start + 0.001)
        else:
            _event(rig, "STARTED", 2.0**64 * 1e-6)
        reports = _ticks(streamer, clock, 5)
        assert rig.stops == [1], script  # the host stops the stroke
        assert all(r.sent is None for r in reports), script  # and sends nothing until the rig answers
        _event(rig, "ABORTED", clock.now, code=11)
        reports = _ticks(streamer, clock, 5)
        results = [o for r in reports for o in r.results]
        # The rig reported it moving (an end, or a start): cut, never flown, never "refused".
        assert len(results) == 1 and results[0].status == "interrupted", (script, results)
        assert "the rig reported" in results[0].reason and not results[0].timing_ok, results[0]
        # The limiter restarts from the wings the rig measured where it held them (0, 0 here), not from the plan's
        # end pose: the first setpoint after is a parking step from there, not a jump.
        first = next(r.sent for r in reports if r.sent is not None)
        assert max(abs(first.right), abs(first.left)) < 1e-9, (script, first)


def test_a_lost_end_report_is_stopped_and_a_rig_that_never_answers_is_cut_by_the_estop_never_streamed_to():
    streamer, rig, clock = ScriptedRig.make()
    start = _to_hand_over(streamer, rig, clock)
    _event(rig, "STARTED", start)
    stroke = rig.sent[-1][0]
    rig.wings = (0.3, 0.2)  # where the rig's frames have the wings: it may still be playing
    # No FINISHED: 1 s after the planned end (plus the result delay) the host stops it, and again (3 stops in all).
    clock.now = start + stroke.duration + 0.01 + 1.0
    _ticks(streamer, clock, 1)
    assert rig.stops == [1]
    reports = _ticks(streamer, clock, 400)  # 0.8 s, no answer
    results = [o for r in reports for o in r.results]
    assert rig.stops == [1, 1, 1]
    assert len(results) == 1 and results[0].status == "interrupted", results
    assert "did not report the stroke's end" in results[0].reason and "did not answer the stop: e-stop latched" \
        in results[0].reason
    # A rig that does not say where it holds the wings is never streamed to (it could still be playing: the next
    # setpoint it took would be a jump): the e-stop cuts its servos.
    assert streamer.estopped and all(r.sent is None for r in reports)


def test_an_answer_stamped_before_frames_already_seen_hands_back_only_from_a_frame_that_came_after_it():
    streamer, rig, clock = ScriptedRig.make()
    start = _to_hand_over(streamer, rig, clock)
    _event(rig, "STARTED", start)
    clock.now = start + 0.05
    rig.wings = (0.8, 0.6)
    _ticks(streamer, clock, 3)  # frames at (0.8, 0.6)
    assert streamer.deactivate() == () and rig.stops == [1]
    _event(rig, "ABORTED", 0.01, code=11)  # stamped on a clock that restarted: earlier than every frame kept
    reports = _ticks(streamer, clock, 5)
    first = next(r.sent for r in reports if r.sent is not None)
    assert first.right == pytest.approx(0.8, abs=0.01) and first.left == pytest.approx(0.6, abs=0.01), first


def test_a_stroke_that_ends_before_the_rigs_answer_to_a_stop_is_flown():
    streamer, rig, clock = ScriptedRig.make()
    start = _to_hand_over(streamer, rig, clock)
    stroke = rig.sent[-1][0]
    _event(rig, "STARTED", start)
    clock.now = start + stroke.duration + 0.001
    streamer.tick(now=clock.now)
    assert streamer.deactivate() == () and rig.stops == [1]  # the stop crosses the rig's FINISHED on the wire
    _event(rig, "FINISHED", start + stroke.duration)
    _event(rig, "ABORTED", clock.now, code=11)
    results = [o for r in _ticks(streamer, clock, 5) for o in r.results]
    assert len(results) == 1 and results[0].status == "flown" and results[0].timing_ok, results


def test_a_deactivate_before_the_rig_started_the_stroke_is_refused_not_interrupted():
    streamer, rig, clock = ScriptedRig.make()
    _to_hand_over(streamer, rig, clock)
    assert streamer.deactivate() == () and rig.stops == [1]
    _event(rig, "REFUSED", clock.now, code=11)
    results = [o for r in _ticks(streamer, clock, 5) for o in r.results]
    assert len(results) == 1 and results[0].status == "refused", results
    assert results[0].reason == "driver deactivated before the stroke started"
