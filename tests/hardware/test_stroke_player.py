"""StrokePlayer: pre-positioning, real-time playback, the planned return, hold, streaming pass-through and the
watchdog."""
from __future__ import annotations

import math

import pytest

from rollflap_ros.domain.outcome import StrokeTicket
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.hardware.stroke_player import Phase, StrokePlayer

STROKE = Stroke(profile="triangular", sweep_right=1.0, sweep_left=1.5, peak_right=0.4, peak_left=0.6, duration=0.1)


def test_a_stroke_waits_for_the_start_pose_then_plays_in_real_time_then_holds_then_times_out():
    player = StrokePlayer(watchdog_timeout=0.2, settle_time=0.05)
    player.play(StrokeTicket(stroke=STROKE, command_id=3))
    # Wings still away from the start pose: the player walks them back at preposition_speed and does not start.
    player.setpoint(now=0.0, position=(0.5, 0.2))
    setpoint, events = player.setpoint(now=0.01, position=(0.5, 0.2))
    assert setpoint == pytest.approx((0.5 - 0.01 * 1.0, 0.2 - 0.01 * 1.0)) and not events
    assert player.phase is Phase.PREPOSITION
    setpoint, _ = player.setpoint(now=0.02, position=(0.005, -0.003))
    assert setpoint == pytest.approx((0.0, 0.0))
    setpoint, events = player.setpoint(now=0.04, position=(0.0, 0.0))
    assert not events  # at the pose, but not settled yet
    setpoint, events = player.setpoint(now=0.10, position=(0.0, 0.0))
    assert [e.kind for e in events] == ["started"] and events[0].ticket.command_id == 3
    start = events[0].stamp
    # Mid-stroke setpoints are the stroke's own kinematics at the elapsed time.
    setpoint, _ = player.setpoint(now=start + 0.05, position=(0.0, 0.0))
    expected = STROKE.wings(t=0.05)
    assert setpoint == pytest.approx((float(expected[0]), float(expected[1])))
    setpoint, events = player.setpoint(now=start + 0.1, position=(0.0, 0.0))
    assert [e.kind for e in events] == ["finished"]
    assert setpoint == pytest.approx((1.0, 1.5))
    assert player.setpoint(now=start + 0.25, position=(1.0, 1.5))[0] == pytest.approx((1.0, 1.5))  # held
    assert player.setpoint(now=start + 0.31, position=(1.0, 1.5))[0] is None  # watchdog: safe pose due


def test_streamed_setpoints_pass_through_while_fresh_and_the_watchdog_fires_when_they_stop():
    player = StrokePlayer(watchdog_timeout=0.1)
    assert player.setpoint(now=0.0, position=(0.0, 0.0))[0] is None
    player.stream(right=0.3, left=0.4, now=1.0)
    assert player.setpoint(now=1.05, position=(0.0, 0.0))[0] == (0.3, 0.4)
    assert player.phase is Phase.STREAMING
    assert player.setpoint(now=1.11, position=(0.3, 0.4))[0] is None
    assert player.phase is Phase.IDLE


def test_queued_strokes_fly_in_order_and_clear_drops_them():
    player = StrokePlayer(watchdog_timeout=0.1, settle_time=0.01)
    for command_id in (1, 2):
        player.play(StrokeTicket(stroke=STROKE, command_id=command_id))
    started = []
    now = 0.0
    while now < 0.5:
        _, events = player.setpoint(now=now, position=(0.0, 0.0))
        started += [e.ticket.command_id for e in events if e.kind == "started"]
        now += 0.001
    assert started == [1, 2]
    player.play(StrokeTicket(stroke=STROKE, command_id=9))
    player.clear()
    assert player.setpoint(now=now, position=(0.0, 0.0))[0] is None


@pytest.mark.parametrize("name", ["watchdog_timeout", "settle_time", "start_tolerance", "preposition_speed"])
def test_bad_timings_are_rejected(name):
    kwargs = {"watchdog_timeout": 0.1, name: -1.0}
    with pytest.raises(ValueError, match=name):
        StrokePlayer(**kwargs)
    kwargs[name] = math.nan
    with pytest.raises(ValueError, match=name):
        StrokePlayer(**kwargs)


def test_waiting_lists_the_strokes_not_started_and_abort_drops_only_the_flying_one():
    player = StrokePlayer(watchdog_timeout=0.2, settle_time=0.01)
    for command_id in (1, 2, 3):
        player.play(StrokeTicket(stroke=STROKE, command_id=command_id))
    assert [t.command_id for t in player.waiting()] == [1, 2, 3] and player.abort() is None
    player.setpoint(now=0.0, position=(0.2, 0.0))  # 1 is taken: the wings are brought to the start pose for it
    assert player.phase is Phase.PREPOSITION and [t.command_id for t in player.waiting()] == [1, 2, 3]
    assert player.abort() is None  # not flying: nothing to abort
    _, events = player.setpoint(now=0.02, position=(0.0, 0.0))  # at the pose since 0 s, settle_time 0.01 s later
    assert [e.kind for e in events] == ["started"] and [t.command_id for t in player.waiting()] == [2, 3]
    aborted = player.abort()
    assert aborted.command_id == 1 and player.phase is Phase.IDLE
    # The next one is taken from the start pose as usual; the aborted one never comes back.
    started = []
    now = 0.05
    while now < 0.5:
        _, events = player.setpoint(now=now, position=(0.0, 0.0))
        started += [e.ticket.command_id for e in events if e.kind == "started"]
        now += 0.001
    assert started == [2, 3]


# ---- the planned return stroke ---------------------------------------------------------------------------------------

SMOOTH = Stroke(profile="smooth", sweep_right=1.0, sweep_left=1.5, peak_right=0.4, peak_left=0.6, duration=0.1)
# Back from SMOOTH's end pose: the right wing over 0.2 s, the left over 0.1 s.
RETURN = ReturnStroke(profile="smooth", sweep_right=1.0, sweep_left=1.5, duration_right=0.2, duration_left=0.1)


def back(sweep: float, duration: float, t: float) -> float:
    """The smooth return of ``sweep`` [rad] over ``duration`` [s], peak speed at half of it, at ``t`` [s], from the
    kinematics table (docs/model.md, p = 1/2): the down-stroke's q = (sweep/2)(x - sin(pi x)/pi), x = 2 tau, up to
    tau = 1/2, then sweep (1/2 + (x + sin(pi x)/pi)/2), x = 2 tau - 1; the way back is sweep - q."""
    tau = min(max(t / duration, 0.0), 1.0)
    if tau <= 0.5:
        x = 2 * tau
        q = sweep / 2 * (x - math.sin(math.pi * x) / math.pi)
    else:
        x = 2 * tau - 1
        q = sweep * (0.5 + 0.5 * (x + math.sin(math.pi * x) / math.pi))
    return sweep - q


def test_a_planned_return_plays_in_real_time_from_the_down_strokes_planned_end_then_the_start_pose_is_held():
    player = StrokePlayer(watchdog_timeout=0.2, settle_time=0.01)
    player.play(StrokeTicket(stroke=SMOOTH, command_id=5, return_stroke=RETURN))
    player.setpoint(now=0.0, position=(0.0, 0.0))
    _, events = player.setpoint(now=0.01, position=(0.0, 0.0))
    assert [e.kind for e in events] == ["started"]
    # The down-stroke ends at 0.11 s; the tick that sees it comes 3.7 ms late: the return is 3.7 ms under way then.
    setpoint, events = player.setpoint(now=0.1137, position=(1.0, 1.5))
    assert [e.kind for e in events] == ["finished"] and events[0].ticket.command_id == 5
    assert player.phase is Phase.RETURNING and player.waiting() == []
    assert setpoint == pytest.approx((back(1.0, 0.2, 0.0037), back(1.5, 0.1, 0.0037)), abs=1e-12)
    assert setpoint[0] < 1.0 and setpoint[1] < 1.5
    # 0.15 s into the return: the left wing is back since 0.1 s and rests at 0, the right is still on its way.
    setpoint, events = player.setpoint(now=0.26, position=(0.0, 0.0))
    assert not events and setpoint == pytest.approx((back(1.0, 0.2, 0.15), 0.0), abs=1e-12) and setpoint[0] > 0.0
    setpoint, events = player.setpoint(now=0.31, position=(0.0, 0.0))
    assert [e.kind for e in events] == ["returned"] and events[0].ticket.command_id == 5
    assert setpoint == (0.0, 0.0) and player.phase is Phase.HOLDING
    # The start pose a planned return ended at is held past the watchdog (a closed loop's next cycle comes seconds
    # later; issue 22 item 1), until a stream takes over: when that stops, the watchdog's safe pose is due.
    assert player.setpoint(now=0.52, position=(0.0, 0.0))[0] == (0.0, 0.0)
    assert player.setpoint(now=30.0, position=(0.0, 0.0)) == ((0.0, 0.0), []) and player.phase is Phase.HOLDING
    player.stream(right=0.1, left=0.2, now=30.0)
    assert player.setpoint(now=30.1, position=(0.0, 0.0))[0] == (0.1, 0.2) and player.phase is Phase.STREAMING
    assert player.setpoint(now=30.21, position=(0.1, 0.2))[0] is None
    # A down-stroke without a return leaves its end pose to the watchdog, as before.
    player.play(StrokeTicket(stroke=SMOOTH, command_id=6))
    player.setpoint(now=31.0, position=(0.0, 0.0))
    assert [e.kind for e in player.setpoint(now=31.02, position=(0.0, 0.0))[1]] == ["started"]
    assert [e.kind for e in player.setpoint(now=31.13, position=(1.0, 1.5))[1]] == ["finished"]
    assert player.setpoint(now=31.3, position=(1.0, 1.5))[0] == pytest.approx((1.0, 1.5))
    assert player.setpoint(now=31.34, position=(1.0, 1.5))[0] is None


def test_streamed_setpoints_wait_for_the_return_and_the_next_stroke_starts_after_it():
    player = StrokePlayer(watchdog_timeout=1.0, settle_time=0.01)
    player.play(StrokeTicket(stroke=SMOOTH, command_id=1, return_stroke=RETURN))
    player.play(StrokeTicket(stroke=SMOOTH, command_id=2))
    events_at = []
    now = 0.0
    while now < 0.7:
        if abs(now - 0.2) < 5e-4:
            player.stream(right=0.3, left=0.3, now=now)  # during the return: not passed through
        setpoint, events = player.setpoint(now=now, position=(0.0, 0.0))
        if player.phase is Phase.RETURNING:
            assert setpoint != (0.3, 0.3)
        events_at += [(e.kind, e.ticket.command_id, round(e.stamp, 3)) for e in events]
        now += 0.001
    # 1: taken at 0, started at 0.01, down-stroke over at 0.11, return (0.2 s) over at 0.31; 2 taken at the next
    # tick, started settle_time later, over 0.1 s after.
    assert events_at == [("started", 1, 0.01), ("finished", 1, 0.11), ("returned", 1, 0.31),
                         ("started", 2, 0.321), ("finished", 2, 0.421)]


def test_abort_drops_a_stroke_during_its_return():
    player = StrokePlayer(watchdog_timeout=0.2, settle_time=0.01)
    player.play(StrokeTicket(stroke=SMOOTH, command_id=7, return_stroke=RETURN))
    for now in (0.0, 0.01, 0.12, 0.15):
        player.setpoint(now=now, position=(0.0, 0.0))
    assert player.phase is Phase.RETURNING
    assert player.abort().command_id == 7 and player.phase is Phase.IDLE
    setpoint, events = player.setpoint(now=0.16, position=(0.5, 0.5))
    assert setpoint is None and not events  # nothing more of it: the caller moves to the safe pose


def _started(player, ticket):
    player.play(ticket)
    player.setpoint(now=0.0, position=(0.0, 0.0))
    _, events = player.setpoint(now=0.1, position=(0.0, 0.0))
    assert [e.kind for e in events] == ["started"]


def test_a_stroke_handed_to_the_device_sends_nothing_until_it_ends_then_holds_its_end_pose_under_the_watchdog():
    player = StrokePlayer(watchdog_timeout=0.2, settle_time=0.05)
    _started(player, StrokeTicket(stroke=STROKE, command_id=4))
    player.hand_over()
    assert player.phase is Phase.DEVICE
    # Long past the stroke's planned end the player still has nothing to send: the device owns the wings.
    assert player.setpoint(now=5.0, position=(0.0, 0.0)) == (None, [])
    assert player.device_ended(now=5.0).command_id == 4
    assert player.phase is Phase.HOLDING
    assert player.setpoint(now=5.1, position=(1.0, 1.5))[0] == pytest.approx((1.0, 1.5))  # the down-stroke's end
    assert player.setpoint(now=5.21, position=(1.0, 1.5))[0] is None  # no return: the watchdog runs from the end
    assert player.device_ended(now=6.0) is None  # nothing handed over any more


def test_a_stroke_and_return_handed_to_the_device_hold_the_start_pose_and_abort_drops_a_handed_over_stroke():
    back = ReturnStroke(profile="triangular", sweep_right=1.0, sweep_left=1.5, duration_right=0.2, duration_left=0.3)
    player = StrokePlayer(watchdog_timeout=0.2, settle_time=0.05)
    _started(player, StrokeTicket(stroke=STROKE, command_id=5, return_stroke=back))
    with pytest.raises(ValueError, match="no stroke just started"):
        StrokePlayer(watchdog_timeout=0.2).hand_over()
    player.hand_over()
    player.device_ended(now=1.0)
    assert player.setpoint(now=30.0, position=(0.0, 0.0))[0] == (0.0, 0.0)  # the start pose, held without watchdog
    _started(player, StrokeTicket(stroke=STROKE, command_id=6))
    player.hand_over()
    assert player.abort().command_id == 6 and player.phase is Phase.IDLE
