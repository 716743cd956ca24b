"""What the driver streams, tick by tick: planned strokes, streamed setpoints, or nothing (then the safe pose).

A stroke starts from the wings' stroke-start pose: the player first brings the wings there slowly (at
``preposition_speed``, so that the way back after an asymmetric stroke hardly rolls the body, the aerodynamic torque
growing with the square of the wing speed) and waits until the body has settled, then plays the stroke in real time.
If the ticket plans a return stroke (:attr:`~rollflap_ros.domain.outcome.StrokeTicket.return_stroke`), the player
plays it in real time right after the down-stroke, on the plan's time base (it starts at the down-stroke's planned
end), and then holds the stroke-start pose (0, 0) until the next stroke or streamed setpoint: that is where the plan
leaves the wings, and a closed loop plans its next cycle for seconds (a fit and a plan), during which the wings must
stay where its model has them. Without a return it holds the down-stroke's final pose. A device that plays whole
strokes itself takes the stroke over at its start (:meth:`StrokePlayer.hand_over`: phase DEVICE, nothing to send)
and hands the wings back at its end (:meth:`StrokePlayer.device_ended`), as if the player had played it. Streamed setpoints are passed
through while they keep coming (not while a stroke or its return flies). When neither a stream nor a final pose
without a return is fresh for ``watchdog_timeout``, :meth:`StrokePlayer.setpoint` returns None: the caller moves the
wings to the safe pose (slowly, :class:`~rollflap_ros.hardware.streamer.SetpointStreamer`).
"""
from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

from rollflap_ros.base import checks
from rollflap_ros.domain.outcome import StrokeTicket


class Phase(str, enum.Enum):
    IDLE = "idle"
    PREPOSITION = "preposition"
    FLYING = "flying"
    RETURNING = "returning"
    DEVICE = "device"  # the device plays the stroke (and its return) itself: nothing to send until it ends
    HOLDING = "holding"
    STREAMING = "streaming"


@dataclass(frozen=True)
class StrokeEvent:
    """A stroke started, finished its down-stroke, or ended its return stroke at host time ``stamp`` [s]."""

    kind: str  # "started", "finished" (the down-stroke's end) or "returned" (the return stroke's end)
    ticket: StrokeTicket
    stamp: float


@dataclass
class StrokePlayer:
    """Chooses the setpoint for each streaming tick.

    Parameters
    ----------
    watchdog_timeout : float
        Seconds without a fresh setpoint source (a stroke or a streamed command) after which the safe pose is due;
        the stroke-start pose a planned return ended at is held without it.
    start_tolerance : float
        The wings count as at the stroke-start pose within this [rad].
    settle_time : float
        How long [s] the wings stay at the start pose before a stroke begins.
    preposition_speed : float
        Wing speed [rad/s] on the way back to the start pose.
    """

    watchdog_timeout: float
    start_tolerance: float = math.radians(0.5)
    settle_time: float = 0.05
    preposition_speed: float = 1.0
    phase: Phase = Phase.IDLE
    _queue: deque = field(default_factory=deque)
    _active: StrokeTicket | None = None
    _since: float = 0.0
    _streamed: tuple[float, float] | None = None
    _streamed_at: float = -math.inf
    _final: tuple[float, float] = (0.0, 0.0)
    _returned: bool = False  # HOLDING the start pose a planned return ended at: no watchdog
    _last_now: float = math.nan

    def __post_init__(self) -> None:
        for name in ("watchdog_timeout", "start_tolerance", "settle_time", "preposition_speed"):
            checks.positive(name, getattr(self, name))

    def play(self, ticket: StrokeTicket) -> None:
        """Fly ``ticket`` after the strokes already queued."""
        self._queue.append(ticket)

    def stream(self, *, right: float, left: float, now: float) -> None:
        """A streamed setpoint pair [rad] at host time ``now`` [s]; used while no stroke is queued or flying."""
        self._streamed, self._streamed_at = (right, left), now

    def clear(self) -> None:
        """Drop queued strokes and streamed setpoints (e-stop, deactivate)."""
        self._queue.clear()
        self._active, self._streamed, self.phase, self._returned = None, None, Phase.IDLE, False

    def waiting(self) -> list[StrokeTicket]:
        """The strokes not started yet, in order: the one the wings are being brought to the start pose for, then
        the queued ones."""
        first = [self._active] if self._active is not None and self.phase is Phase.PREPOSITION else []
        return first + list(self._queue)

    def hand_over(self) -> None:
        """The stroke that just started (phase FLYING) is played by the device itself: phase DEVICE until
        :meth:`device_ended` or :meth:`abort`."""
        if self.phase is not Phase.FLYING:
            raise ValueError(f"StrokePlayer.hand_over: no stroke just started (phase {self.phase.value})")
        self.phase = Phase.DEVICE

    def device_ended(self, *, now: float) -> StrokeTicket | None:
        """The device played the handed-over stroke to its end (its return's, if planned) at host time ``now`` [s]:
        hold where it left the wings, as after a stroke the player played. Returns the stroke, or None if none was
        handed over."""
        if self.phase is not Phase.DEVICE:
            return None
        ticket = self._active
        if ticket.return_stroke is None:
            q_r, q_l, _, _ = ticket.stroke.wings(t=ticket.stroke.duration)
            self._final, self._returned = (float(q_r), float(q_l)), False
        else:
            self._final, self._returned = (0.0, 0.0), True
        self._active, self.phase, self._since = None, Phase.HOLDING, now
        return ticket

    def abort(self) -> StrokeTicket | None:
        """Drop the flying stroke, down-stroke or return (its stream was cut: link lost, device restarted) and return
        it; queued strokes stay, and the next one starts from the start pose as usual. None if no stroke is flying."""
        if self.phase not in (Phase.FLYING, Phase.RETURNING, Phase.DEVICE):
            return None
        ticket, self._active, self.phase = self._active, None, Phase.IDLE
        return ticket

    def setpoint(self, *, now: float, position: tuple[float, float]) -> tuple[tuple[float, float] | None,
                                                                               list[StrokeEvent]]:
        """The setpoint pair [rad] to send at host time ``now`` [s], or None for the safe pose; and stroke events.

        ``position`` is where the wings are (measured, or the last limited setpoint).
        """
        events: list[StrokeEvent] = []
        if self.phase is Phase.DEVICE:
            self._last_now = now
            return None, events
        dt = now - self._last_now if math.isfinite(self._last_now) else 0.0
        self._last_now = now
        if self._active is None and self._queue:
            self._active, self.phase, self._since = self._queue.popleft(), Phase.PREPOSITION, now
        if self.phase is Phase.PREPOSITION:
            if max(abs(position[0]), abs(position[1])) > self.start_tolerance:
                self._since = now
            elif now - self._since >= self.settle_time:
                self.phase, self._since = Phase.FLYING, now
                events.append(StrokeEvent("started", self._active, now))
            if self.phase is Phase.PREPOSITION:
                step = self.preposition_speed * dt
                return tuple(q - min(max(q, -step), step) for q in position), events
        if self.phase is Phase.FLYING:
            stroke = self._active.stroke
            elapsed = now - self._since
            if elapsed < stroke.duration:
                q_r, q_l, _, _ = stroke.wings(t=elapsed)
                return (float(q_r), float(q_l)), events
            events.append(StrokeEvent("finished", self._active, now))
            if self._active.return_stroke is None:
                q_r, q_l, _, _ = stroke.wings(t=stroke.duration)
                self._final, self._returned = (float(q_r), float(q_l)), False
                self._active, self.phase, self._since = None, Phase.HOLDING, now
                return self._final, events
            # The return starts where the down-stroke ends, at its planned end: a late tick does not delay it.
            self.phase, self._since = Phase.RETURNING, self._since + stroke.duration
        if self.phase is Phase.RETURNING:
            back = self._active.return_stroke
            elapsed = now - self._since
            if elapsed < back.duration:
                q_r, q_l, _, _ = back.wings(t=elapsed)
                return (float(q_r), float(q_l)), events
            events.append(StrokeEvent("returned", self._active, now))
            self._final, self._returned = (0.0, 0.0), True  # the stroke-start pose, where the return ends
            self._active, self.phase, self._since = None, Phase.HOLDING, now
            return self._final, events
        if self._streamed is not None and now - self._streamed_at < self.watchdog_timeout:
            self.phase = Phase.STREAMING
            return self._streamed, events
        if self.phase is Phase.HOLDING and (self._returned or now - self._since < self.watchdog_timeout):
            return self._final, events
        self.phase = Phase.IDLE
        return None, events
