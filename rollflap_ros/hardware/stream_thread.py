"""The driver's stream loop, in a thread of its own with absolute deadlines: what a busy executor cannot stall.

A :class:`StreamThread` calls ``tick(now)`` once per ``period`` at the deadlines ``start + k * period`` of the
monotonic clock (absolute: a late tick does not push the later ones back; deadlines already past when a tick ends are
skipped and counted, never run in a burst), and hands each tick's return value to ``deliver``. Everything else that
touches the ticked object (the node's subscriptions, services, lifecycle transitions and diagnostics, in the rclpy
executor's thread) holds :attr:`StreamThread.lock`, the same lock each tick holds, so a tick never sees a half-made
change. A tick that raises is reported through ``on_error`` and the loop goes on.

Real-time scheduling is an option (``realtime_priority`` 1..99: SCHED_FIFO for this thread only, as ros2_control's
controller_manager offers it): where the OS refuses it (no ``rtprio`` in /etc/security/limits.conf, no
CAP_SYS_NICE), the thread runs at normal priority and :attr:`StreamThread.realtime` says why.
"""
from __future__ import annotations

import math
import os
import threading
import time
from typing import Callable, Generic, TypeVar

from rollflap_ros.base import checks

__all__ = ["StreamThread"]

T = TypeVar("T")


class StreamThread(Generic[T]):
    """Call ``tick`` every ``period`` seconds at absolute deadlines, in a thread apart from the caller's.

    Parameters
    ----------
    tick
        Called with the tick's time ``now`` [s, ``clock``], under :attr:`lock`; returns the tick's report.
    deliver
        Called with each report, after the lock is released (publishing it must not hold up the next tick's inputs).
    period
        Tick period [s] (> 0).
    on_error
        Called with an exception ``tick`` or ``deliver`` raised; the loop goes on.
    realtime_priority
        0: normal scheduling; 1..99: ask for SCHED_FIFO at that priority for this thread.
    clock, sleep
        Monotonic clock [s] and sleep [s] (injectable for tests).
    name
        The thread's name.

    Attributes
    ----------
    lock
        Held by every tick; hold it for anything else that touches what ``tick`` touches.
    ticks
        Ticks run so far.
    skipped
        Deadlines skipped because a tick (or the thread's wake-up) ran past them.
    realtime
        "" before start; "SCHED_FIFO <priority>" if granted; "off" if not asked; else why it was refused.
    """

    def __init__(self, *, tick: Callable[[float], T], deliver: Callable[[T], None], period: float,
                 on_error: Callable[[BaseException], None], realtime_priority: int = 0,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 name: str = "stream") -> None:
        checks.positive("StreamThread: period", period, unit="s")
        checks.integer("StreamThread: realtime_priority", realtime_priority, minimum=0)
        if realtime_priority > 99:
            checks.fail("StreamThread: realtime_priority", "0..99", realtime_priority)
        self._tick, self._deliver, self._on_error = tick, deliver, on_error
        self.period = period
        self._priority = realtime_priority
        self._clock, self._sleep = clock, sleep
        self.lock = threading.RLock()
        self.ticks = 0
        self.skipped = 0
        self.realtime = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Start the loop (once)."""
        self._thread.start()

    def stop(self, *, timeout: float = 2.0) -> bool:
        """Stop the loop and wait for its thread (at most ``timeout`` s); True if it ended. Call without the lock."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stop.is_set()

    def _run(self) -> None:
        self.realtime = self._schedule()
        start = self._clock()
        k = 0
        while not self._stop.is_set():
            deadline = start + k * self.period
            wait = deadline - self._clock()
            if wait > 0.0:
                self._sleep(wait)
                if self._stop.is_set():
                    return
            self.step(now=self._clock())
            # The next deadline after now: deadlines a long tick ran past are skipped, not run in a burst.
            late = math.floor((self._clock() - start) / self.period) + 1
            self.skipped += max(0, late - (k + 1))
            k = max(k + 1, late)

    def step(self, *, now: float) -> None:
        """One tick at ``now`` [s] and its delivery (what the loop does at each deadline)."""
        try:
            with self.lock:
                report = self._tick(now)
                self.ticks += 1
            self._deliver(report)
        except Exception as error:  # noqa: BLE001 - the stream must go on; the node reports it
            self._on_error(error)

    def _schedule(self) -> str:
        if not self._priority:
            return "off"
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self._priority))
        except (OSError, AttributeError) as error:  # EPERM without rtprio; AttributeError off Linux
            return (f"refused ({error}): allow it with an rtprio line in /etc/security/limits.conf "
                    "(README, 'Real-time streaming')")
        return f"SCHED_FIFO {self._priority}"
