"""StreamThread: ticks at absolute deadlines on a clock of its own, skips what a long tick ran past, survives errors."""
from __future__ import annotations

import os
import threading

import pytest

from rollflap_ros.hardware.stream_thread import StreamThread

PERIOD = 0.002


class VirtualTime:
    """A clock that only moves when the thread sleeps (to the deadline it waits for) or a tick says it took long."""

    def __init__(self) -> None:
        self.now = 100.0

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def run(ticks: int, *, work=None, **kwargs):
    """Run a StreamThread on virtual time until it has ticked ``ticks`` times; ``work(k, vt)`` inside tick k."""
    vt = VirtualTime()
    seen, delivered, errors = [], [], []
    box = {}

    def tick(now):
        k = len(seen)
        seen.append(now)
        if work is not None:
            work(k, vt)
        if len(seen) >= ticks:
            box["thread"].stop()
        return k

    thread = StreamThread(tick=tick, deliver=delivered.append, period=PERIOD, on_error=errors.append,
                          clock=vt.clock, sleep=vt.sleep, **kwargs)
    box["thread"] = thread
    thread.start()
    assert thread.stop(timeout=10.0)
    return thread, seen, delivered, errors


def test_ticks_come_at_absolute_deadlines_and_each_report_is_delivered():
    thread, seen, delivered, errors = run(50)
    assert seen == pytest.approx([100.0 + k * PERIOD for k in range(50)], abs=1e-9)
    assert delivered == list(range(50)) and not errors and thread.ticks == 50 and thread.skipped == 0


def test_a_long_tick_skips_the_deadlines_it_ran_past_and_the_grid_does_not_move():
    def work(k, vt):
        if k == 10:
            vt.now += 3.5 * PERIOD  # this tick took 3.5 periods (a stalled write, a slow device)

    thread, seen, _, _ = run(30, work=work)
    assert seen[:11] == pytest.approx([100.0 + k * PERIOD for k in range(11)], abs=1e-9)
    # Deadlines 11, 12 and 13 were run past: skipped; the next tick is at deadline 14, on the same grid.
    assert seen[11] == pytest.approx(100.0 + 14 * PERIOD, abs=1e-9)
    assert thread.skipped == 3
    assert all(abs((t - 100.0) / PERIOD - round((t - 100.0) / PERIOD)) < 1e-6 for t in seen)


def test_a_tick_that_raises_is_reported_and_the_loop_goes_on():
    def work(k, vt):
        if k in (3, 4):
            raise RuntimeError(f"tick {k} failed")

    thread, seen, delivered, errors = run(10, work=work)
    assert [str(e) for e in errors] == ["tick 3 failed", "tick 4 failed"]
    assert len(seen) == 10 and delivered == [0, 1, 2, 5, 6, 7, 8, 9]


def test_deliver_runs_without_the_lock_so_the_executor_can_hand_in_inputs_meanwhile():
    got = []
    thread = None

    def deliver(report):
        other = threading.Thread(target=lambda: got.append(thread.lock.acquire(timeout=1.0)) or thread.lock.release())
        other.start()
        other.join()
        thread.stop()

    vt = VirtualTime()
    thread = StreamThread(tick=lambda now: now, deliver=deliver, period=PERIOD, on_error=got.append,
                          clock=vt.clock, sleep=vt.sleep)
    thread.start()
    assert thread.stop(timeout=10.0)
    assert got == [True]


def test_realtime_scheduling_is_off_unless_asked_and_says_what_the_os_granted():
    thread, _, _, _ = run(3)
    assert thread.realtime == "off"
    policies = []

    def work(k, vt):
        policies.append(os.sched_getscheduler(0))

    thread, _, _, _ = run(3, work=work, realtime_priority=1)
    if thread.realtime == "SCHED_FIFO 1":  # granted (root, or an rtprio limit): the stream thread runs FIFO
        assert policies == [os.SCHED_FIFO] * 3
    else:
        assert thread.realtime.startswith("refused") and "limits.conf" in thread.realtime
        assert os.SCHED_FIFO not in policies
    assert os.sched_getscheduler(0) != os.SCHED_FIFO  # only that thread, never the caller's


@pytest.mark.parametrize("kwargs, words", [(dict(period=0.0), "period"), (dict(period=float("nan")), "period"),
                                           (dict(realtime_priority=100), "realtime_priority"),
                                           (dict(realtime_priority=-1), "realtime_priority"),
                                           (dict(realtime_priority=True), "realtime_priority")])
def test_bad_settings_are_refused_by_name(kwargs, words):
    with pytest.raises(ValueError, match=words):
        StreamThread(**{**dict(tick=lambda now: None, deliver=lambda r: None, period=PERIOD,
                               on_error=lambda e: None), **kwargs})
