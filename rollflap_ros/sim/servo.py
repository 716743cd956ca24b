"""Servo models that turn angle setpoints into wing joint motion (rad, rad/s), for the sim node and the emulator."""

from __future__ import annotations

import math
from collections import deque

from rollflap_ros.base import checks


class IdealServo:
    """A servo that reaches every setpoint exactly.

    Its rate is the setpoint's own rate when the caller knows it (a planned stroke), else the finite difference of
    the setpoints. The difference is the mean rate over the step, half a step behind the end-of-step rate that
    :meth:`RigSimulator.step <rollflap_ros.sim.rig.RigSimulator.step>` expects, which costs first-order accuracy.
    """

    def __init__(self) -> None:
        self._angle = 0.0

    def reset(self, angle: float = 0.0) -> None:
        """Put the servo at rest at ``angle`` (rad)."""
        self._angle = float(angle)

    def update(self, *, setpoint: float, dt: float, setpoint_rate: float | None = None) -> tuple[float, float]:
        """Advance ``dt`` s to ``setpoint`` (rad), moving at ``setpoint_rate`` (rad/s) if given.

        Returns (angle rad, rate rad/s) at the end of the step.
        """
        checks.positive("dt", dt, unit="s")
        rate = (setpoint - self._angle) / dt if setpoint_rate is None else float(setpoint_rate)
        self._angle = float(setpoint)
        return self._angle, rate


class LagServo:
    """First-order lag behind a dead-time delay line, with speed and acceleration limits.

    Parameters
    ----------
    time_constant : float
        Lag time constant in s (>= 0; 0 means no lag, only the limits).
    max_speed : float
        Speed limit in rad/s (> 0, may be ``math.inf``).
    max_accel : float
        Acceleration limit in rad/s² (> 0, may be ``math.inf``).
    dead_time : float
        Transport delay of the setpoints in s (>= 0).
    """

    def __init__(self, *, time_constant: float, max_speed: float, max_accel: float, dead_time: float = 0.0) -> None:
        checks.non_negative("time_constant", time_constant, unit="s")
        checks.positive("max_speed", max_speed, unit="rad/s", allow_inf=True)
        checks.positive("max_accel", max_accel, unit="rad/s^2", allow_inf=True)
        checks.non_negative("dead_time", dead_time, unit="s")
        self.time_constant = float(time_constant)
        self.max_speed = float(max_speed)
        self.max_accel = float(max_accel)
        self.dead_time = float(dead_time)
        self.reset()

    def reset(self, angle: float = 0.0) -> None:
        """Put the servo at rest at ``angle`` (rad) and empty the delay line (it then holds ``angle``)."""
        self._angle = float(angle)
        self._rate = 0.0
        self._time = 0.0
        self._command = float(angle)
        self._queue: deque[tuple[float, float]] = deque()

    def _delayed(self, setpoint: float) -> float:
        self._queue.append((self._time, float(setpoint)))
        while self._queue and self._queue[0][0] <= self._time - self.dead_time + 1e-12:
            self._command = self._queue.popleft()[1]
        return self._command

    def update(self, *, setpoint: float, dt: float, setpoint_rate: float | None = None) -> tuple[float, float]:
        """Advance ``dt`` s with a new ``setpoint`` (rad); returns (angle rad, rate rad/s).

        ``setpoint_rate`` is accepted for interchangeability with :class:`IdealServo` and ignored: a lagging servo
        tracks the angle it is sent, as a position-controlled hobby servo does.
        """
        checks.positive("dt", dt, unit="s")
        self._time += dt
        error = self._delayed(setpoint) - self._angle
        wanted = error / max(self.time_constant, dt)
        # Never faster than what still allows stopping at the target within the acceleration limit: k steps of
        # braking by a·dt cover a·dt²·k(k+1)/2, so the stoppable speed is k·a·dt for that distance.
        if math.isfinite(self.max_accel):
            brake = self.max_accel * dt
            stoppable = brake * 0.5 * (math.sqrt(1.0 + 8.0 * abs(error) / (brake * dt)) - 1.0)
        else:
            stoppable = math.inf
        limit = min(self.max_speed, stoppable)
        wanted = max(-limit, min(limit, wanted))
        step = self.max_accel * dt
        self._rate = max(self._rate - step, min(self._rate + step, wanted))
        self._angle += self._rate * dt
        return self._angle, self._rate
