"""Clock mapping for timestamped links: the minimum-delay estimate of a remote clock's offset, slew-limited.

:class:`ClockMap` unwraps a remote clock's uint32 microsecond stamps and estimates local time minus remote time
from the frames' arrivals. Used on both ends of the rig link (docs/rig-protocol.md): by the rig firmware (its
emulator) to play the host's setpoints out on the host's time base, and by the host to time the rig's telemetry.
"""
from __future__ import annotations

import math
from collections import deque

__all__ = ["ClockMap"]


class ClockMap:
    """The map from a remote clock's stamps to this clock: the rig firmware's from the host's SETPOINT stamps to
    device time (protocol v2), and the driver's from the rig's TELEMETRY stamps to host time.

    Each stamp is unwrapped (uint32 us, taken as a signed 32-bit step from the previous one) and the offset
    ``arrival - remote time`` is sampled; its minimum over the last ``window`` seconds of device time is the estimate.
    Every sample is the true clock offset plus that frame's one-way delay, so the minimum converges to the offset
    plus the delay floor and does not follow the jitter: an event stamped by the remote clock happened at ``remote time + offset`` here however late its frame came (the
    rig plays a setpoint a playout delay after that). The window bounds how long a stale
    minimum lasts (a device clock running fast by 100 ppm moves the offset by 0.1 ms in 1 s); it is long against the
    2 ms stream period, so the floor is nearly always in it. The offset the playout uses follows that minimum at
    most ``slew`` s per s: a new, lower minimum found in mid-stroke would otherwise pull every later due time
    earlier at once and squeeze one segment (0.4 ms on a 2 ms segment, measured offline with a 0-6 ms jitter,
    is +25 % wing speed there and 0.2 deg of roll on 30 deg); slewed, the wing speed is off by at most ``slew``
    (0.2 %, against a clock drift of about 0.01 %). Times s.
    """

    def __init__(self, *, window: float = 1.0, slew: float = 0.002) -> None:
        if not (math.isfinite(window) and window > 0.0) or not (math.isfinite(slew) and slew > 0.0):
            raise ValueError(f"ClockMap needs a finite window > 0 s and slew > 0, got {window!r}, {slew!r}")
        self.window, self.slew = window, slew
        self.reset()

    def reset(self) -> None:
        """Forget the remote clock (a new session: it may have restarted)."""
        self._raw: int | None = None
        self._remote = 0.0  # unwrapped remote time of the last stamp, s
        self._samples: deque[tuple[float, float]] = deque()  # (arrival, offset), offsets increasing: a window minimum
        self._offset = math.nan
        self._last_arrival = math.nan

    @property
    def estimate(self) -> float:
        """Minimum of arrival time minus remote time over the window, s (0 before any stamp)."""
        return self._samples[0][1] if self._samples else 0.0

    @property
    def offset(self) -> float:
        """Local time minus remote time, s: :attr:`estimate`, slew-limited (0 before any stamp)."""
        return self._offset if math.isfinite(self._offset) else 0.0

    def shift(self, *, seconds: float) -> None:
        """The local clock jumped by ``seconds`` (the rig emulator gave up real time): move the offset with it at once."""
        self._samples = deque((arrival + seconds, sample + seconds) for arrival, sample in self._samples)
        self._offset += seconds
        self._last_arrival += seconds

    def observe(self, *, stamp_us: int, arrival: float) -> float:
        """A uint32 stamp ``stamp_us`` [us] of the remote clock arrived at local time ``arrival`` [s]; return the remote
        time it stands for, unwrapped, s."""
        if self._raw is None:
            self._remote = stamp_us * 1e-6
        else:
            step = ((stamp_us - self._raw + 2**31) & 0xFFFFFFFF) - 2**31
            self._remote += step * 1e-6
        self._raw = stamp_us
        sample = arrival - self._remote
        samples = self._samples
        while samples and samples[-1][1] >= sample:  # never the minimum again while this one is in the window
            samples.pop()
        samples.append((arrival, sample))
        while samples[0][0] < arrival - self.window:
            samples.popleft()
        if math.isfinite(self._offset):
            step = self.slew * max(0.0, arrival - self._last_arrival)
            self._offset += min(max(samples[0][1] - self._offset, -step), step)
        else:
            self._offset = samples[0][1]
        self._last_arrival = arrival
        return self._remote
