"""Tick-period statistics of a loop that should run at a fixed rate: the sim's physics timer, the driver's stream.

Call :meth:`PeriodStats.tick` with the time at the start of every tick; read :meth:`PeriodStats.summary` (rate and
period percentiles) or :meth:`PeriodStats.jitter_p99` (against the nominal period) whenever a report is due, and
:meth:`PeriodStats.clear` to start a new window. A bounded instance keeps only the latest ``capacity`` periods (a
sliding window); an unbounded one keeps every period since the last clear.
"""
from __future__ import annotations

import math

import numpy as np

from rollflap_ros.base import checks

# Most periods a window sized by :meth:`PeriodStats.over` keeps (8 MB).
MAX_CAPACITY = 1_000_000


class PeriodStats:
    """Periods [s] between successive :meth:`tick` calls.

    Parameters
    ----------
    capacity : int or None
        Most periods kept (>= 1), the oldest dropped first; None keeps all since the last :meth:`clear`.
    """

    def __init__(self, *, capacity: int | None = None) -> None:
        if capacity is not None and not (isinstance(capacity, int) and capacity >= 1):
            checks.fail("capacity", "an int >= 1 or None", capacity)
        self._bounded = capacity is not None
        self._periods = np.zeros(capacity if capacity is not None else 1024)
        self._count = 0
        self._last = math.nan

    @classmethod
    def over(cls, *, rate: float, window: float) -> PeriodStats:
        """A sliding window of about ``window`` seconds of ticks at ``rate`` [Hz] (16 to MAX_CAPACITY periods)."""
        return cls(capacity=max(16, min(int(math.ceil(rate * window)) + 1, MAX_CAPACITY)))

    def tick(self, now: float) -> float:
        """Record a tick at ``now`` [s]; returns the period since the previous tick, NaN for the first."""
        period = now - self._last
        self._last = now
        if math.isnan(period):
            return period
        size = self._periods.size
        if self._count >= size and not self._bounded:
            self._periods = np.concatenate((self._periods, np.zeros(size)))
            size *= 2
        self._periods[self._count % size] = period
        self._count += 1
        return period

    def clear(self) -> None:
        """Forget the periods recorded so far (the next tick's period still counts from the last tick)."""
        self._count = 0

    @property
    def periods(self) -> np.ndarray:
        """The periods kept [s] (a copy; in ring order once a bounded window has wrapped)."""
        return self._periods[: min(self._count, self._periods.size)].copy()

    def summary(self) -> dict[str, float]:
        """Rate [Hz] (periods per second of them), period p50/p99/max [ms], count ``n`` and ``span`` [s] they cover.

        NaN figures (``n`` 0, ``span`` 0.0) before two ticks.
        """
        periods = self._periods[: min(self._count, self._periods.size)]
        if periods.size == 0:
            return {"rate": math.nan, "p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0, "span": 0.0}
        p50, p99 = np.percentile(periods, [50.0, 99.0])
        span = float(periods.sum())
        return {"rate": periods.size / span, "p50": p50 * 1e3, "p99": p99 * 1e3, "max": float(periods.max()) * 1e3,
                "n": int(periods.size), "span": span}

    def jitter_p99(self, *, nominal: float) -> float:
        """99th percentile of |period − ``nominal``| [s]; NaN before two ticks."""
        periods = self._periods[: min(self._count, self._periods.size)]
        return float(np.percentile(np.abs(periods - nominal), 99)) if periods.size else math.nan
