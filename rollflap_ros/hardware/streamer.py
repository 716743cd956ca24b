"""The driver's stream, tick by tick, without ROS: what goes to the servos, what became of each stroke, and how
well the stream keeps time.

A :class:`SetpointStreamer` owns an opened :class:`~rollflap_ros.hardware.backend.ServoBackend` and a
:class:`~rollflap_ros.hardware.stroke_player.StrokePlayer`. The driver node calls :meth:`SetpointStreamer.tick` from
its stream timer and :meth:`SetpointStreamer.take_stats` from its diagnostics timer, and turns the plain dataclasses
they return into messages. Every time is host monotonic time in s; angles are rad (wings down-stroke positive, roll
REP 103), rates rad/s.

Per tick: while active, the player's setpoint, or, when it has none (the watchdog), one step towards the safe pose
at ``park_speed``; after :meth:`deactivate`, one step towards the safe pose at ``park_speed`` until a sent setpoint
equals it ("parking"); otherwise, with the e-stop latched or the link not connected, nothing. ``park_speed`` is the
player's ``preposition_speed`` unless given, and never above the calibrated speed limit: the wings are never flung
to the safe pose (at the rig's 60 rad/s limit that spun the body at about -3.9 rad/s). Only the e-stop stops at once,
by sending nothing. Every setpoint passes the backend's limiter (angle and speed limits).

What becomes of each stroke (:class:`~rollflap_ros.domain.outcome.StrokeOutcome`, one per stroke, never none):

* FLOWN: it ran to its end and, once its end's telemetry may have come, its result is released by
  :meth:`SetpointStreamer.tick`. A stroke whose ticket plans a return stroke ends with the return. Its rolls are read
  where the sim reads them, at the stroke's own instants: ``flown_roll`` and ``final_roll_rate`` at the down-stroke's
  end, ``return_roll`` (from there) and ``return_roll_rate`` at the return's end (without a return both are NaN). Each
  instant is the planned one on the host's clock (the stroke's first setpoint's sample time plus the planned
  durations) plus the backend's :attr:`~rollflap_ros.hardware.backend.ServoBackend.playout_delay` (the rig plays each
  setpoint that long after its sample time), and the roll and rate there are interpolated between the two telemetry
  frames around it, by the time each frame describes (:attr:`~rollflap_ros.hardware.backend.Telemetry.sampled`). The
  stroke's start is read the same way. ``result_delay`` is how long the telemetry of the end may take to arrive after
  the end's instant at the device (the result is released ``playout_delay + result_delay`` after the planned end); an
  instant no frame has reached yet reads the latest frame.
* INTERRUPTED: it had started and was cut short, down-stroke or return: the e-stop or deactivation (returned by
  :meth:`estop`, :meth:`deactivate`, :meth:`close`), or the link was lost or the device re-handshaked (a reconnect,
  a restart) before its result was due (released by the next :meth:`tick`); a cut return says so in the reason.
  ``flown_roll`` is the roll up to the cut within one device session (a cut return: the down-stroke's, and
  ``return_roll`` the return's up to the cut, once telemetry of the down-stroke's end had arrived), NaN when the
  stroke spans two sessions (the roll encoder restarted with the device).
* REFUSED: it had not started when the e-stop, deactivation or close dropped it.

Timing: every outcome carries ``max_setpoint_gap`` [s], the largest gap between two consecutive setpoints sent for
the stroke (from its first to the last of its return, the host clock), and ``timing_ok``, whether every gap was
within :attr:`SetpointStreamer.gap_budget` (three stream periods by default, on every backend). A late tick samples
the stroke late: between two setpoints the servos follow the chord, and the stroke's shape in between never reaches
them, whatever the device's playout delay (which absorbs late *arrival*, not missing samples: on the emulated rig a
19.6 ms gap, within its 20 ms playout delay, bent a 0.1 s stroke by 1.1 deg; ``bench/bench_driver.py --timing``).
A gap beyond the budget means the servos were sent a bent stroke; the outcome says so, whatever its status. The stream's
own rate and the strokes released not ``timing_ok`` are in :meth:`SetpointStreamer.take_stats`.

Strokes the device plays (a rig on protocol v3, :attr:`~rollflap_ros.hardware.backend.ServoBackend.plays_strokes`):
when the player starts a stroke whose motion (and return) stays inside the limiter's angle and speed limits, the
streamer hands it to the device to start ``stroke_lead`` later on the device's clock, sends nothing but keep-alives
until the device reports its end, and then holds where the plan leaves the wings (the limiter restarted there). Its
rolls are read at the instants the device reports, on the device's clock (each telemetry frame's own stamp), its
tracking error is each frame's measured wings against the planned ones at the frame's instant in the stroke, its
``max_setpoint_gap`` is 0 and ``timing_ok`` says the device reported its start and ends at their planned offsets
(within :data:`DEVICE_TIMING_TOLERANCE`; a report that does not fit the plan cuts the stroke). The wings are handed
back only from a telemetry frame stamped at or after the instant the device holds them (its end, or its answer to a
cut), from whose measured wings the limiter restarts; until then nothing is sent. A cut from here (deactivate,
close, an end not reported in time) is a STROKE_STOP, an e-stop the backend's ESTOP; its outcome comes with the
device's answer: INTERRUPTED (rolls up to the hold) if the device had reported the start, else REFUSED. A stroke the
device refuses by itself (it came after its start instant, ...) is REFUSED with the device's reason, one it cuts (its
watchdog, ...) INTERRUPTED. A stroke beyond the limits is streamed as on every backend, so the limiter clamps or
slows its setpoints and counts them.

Counting (:class:`~rollflap_ros.domain.limits.SetpointLimiter`, per pair): a streamed pair counts once, when it
arrives (:meth:`stream`: rejected or clamped, as the sim's check counts it), and at most once as rate-limited, at
the first of its re-sends that the speed limit shortens; a held pair re-sent at every tick does not count again. A
stroke's counters count its own setpoints, from its first to the last of its return, never a streamed pair's.
"""
from __future__ import annotations

import math
import time
from bisect import bisect_left, bisect_right
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rollflap_ros.base import checks
from rollflap_ros.domain.limits import LimitedSetpoint
from rollflap_ros.domain.outcome import FLOWN, INTERRUPTED, REFUSED, StrokeOutcome, StrokeTicket
from rollflap_ros.domain.periods import PeriodStats
from rollflap_ros.domain.stroke import motion_bounds
from rollflap_ros.hardware.backend import ServoBackend, Telemetry
from rollflap_ros.hardware import riglink
from rollflap_ros.hardware.serial_link import LinkState
from rollflap_ros.hardware.stroke_player import Phase, StrokeEvent, StrokePlayer

__all__ = ["RATE_WARN_SHARE", "SetpointStreamer", "StreamStats", "TickReport", "timing_problem"]

# A stream whose achieved rate over a statistics window falls below this share of its nominal rate is late.
RATE_WARN_SHARE = 0.9

# The limiter needs dt > 0; two ticks on the same clock reading must not stop the stream.
_MIN_DT = 1e-4
# Telemetry kept from before the oldest open stroke's start [s]: the frame before its start instant.
_HISTORY_MARGIN = 1.0
# Most telemetry frames kept: a 10 s stroke and a 10 s return of a 1 kHz device, with room.
_HISTORY_FRAMES = 50_000
# Setpoints kept for the tracking error: 1 s at a 500 Hz stream, far more than any playout delay.
_SENT_KEPT = 512
# A stroke the device plays (rig link v3) is on time if the device reports each of its instants within this of its
# plan [s]: one physics step of the emulated rig, one servo period of a firmware at 1 kHz.
DEVICE_TIMING_TOLERANCE = 1e-3
# How long after its planned end [s] a stroke the device plays may go without its end reported before it is taken
# as cut (a lost STROKE_EVENT, a device that hung).
DEVICE_REPORT_TIMEOUT = 1.0
# How long [s] the host waits for the device's answer to a STROKE_STOP before it sends it again, and how many it sends
# before it gives up (the wings then restart from the last measured position).
STOP_TIMEOUT, STOP_TRIES = 0.2, 3
# How long [s] after the device's end (or stop) instant the host waits for a telemetry frame of that instant or
# later, to restart the limiter from where the wings are held.
HANDBACK_FRAME_TIMEOUT = 0.5
# What the device's refusal and abort codes mean, for the results' reasons.
_DEVICE_WHY = {
    riglink.StrokeRefusal.LATE: "it reached the device after its start instant",
    riglink.StrokeRefusal.BUSY: "the device was playing another stroke",
    riglink.StrokeRefusal.BAD_STROKE: "a field is out of the firmware's range",
    riglink.StrokeRefusal.LIMITS: "it would leave the firmware's own angle or speed limits",
    riglink.StrokeRefusal.ESTOPPED: "e-stop latched on the device",
    riglink.StrokeRefusal.NOT_ARMED: "the device was not armed (no handshake)",
    riglink.StrokeRefusal.WATCHDOG: "the device's watchdog took the wings to the safe pose",
    riglink.StrokeRefusal.NEW_SESSION: "a new handshake started a new device session",
    riglink.StrokeRefusal.TOO_EARLY: "its start was more than the device's 1 s ahead of its clock",
    riglink.StrokeRefusal.NOT_AT_START: "the wings were not at the stroke-start pose at its start",
    riglink.StrokeRefusal.HOST_STOP: "the host stopped it",
}


@dataclass(frozen=True)
class TickReport:
    """What one :meth:`SetpointStreamer.tick` did.

    Attributes
    ----------
    sent
        The limited setpoint pair [rad] streamed this tick, or None if nothing was (inactive and parked, e-stop
        latched, link not connected).
    events
        The player's stroke events of this tick ("started", "finished", "returned").
    results
        Strokes whose ``result_delay`` ran out this tick (FLOWN), and strokes cut short since the previous tick by a
        lost link or a new device session (INTERRUPTED). ``flown_roll`` [rad] is the roll at the down-stroke's end
        minus the roll at its start (NaN without a roll encoder), ``roll_error`` flown minus predicted,
        ``final_roll_rate`` [rad/s] the rate at the down-stroke's end; with a return stroke, ``return_roll`` [rad] (the
        roll at the return's end minus that at the down-stroke's) and ``return_roll_rate`` [rad/s] at the return's
        end (the instants: see the module docstring). The setpoint counters count the stroke's own setpoints, from
        its first to its last (its return's).
        ``max_wing_tracking_error`` [rad] is the largest |commanded - measured| wing angle over the measured telemetry
        of the stroke (from its first setpoint to its result), each frame against the setpoint the device was playing
        at the instant the frame describes (sent last before that instant less the backend's playout delay), so a
        device that plays every setpoint on time reads about its servos' own lag; NaN where the device measures no
        position (Maestro).
    telemetry
        The device's latest telemetry after this tick's poll, or None if none arrived since the handshake.
    frames
        Every telemetry frame that arrived since the previous tick, oldest first (each with the time it describes,
        :attr:`~rollflap_ros.hardware.backend.Telemetry.sampled`): one state per frame, for whoever publishes them.
    """

    sent: LimitedSetpoint | None
    events: tuple[StrokeEvent, ...]
    results: tuple[StrokeOutcome, ...]
    telemetry: Telemetry | None
    frames: tuple[Telemetry, ...] = ()


@dataclass(frozen=True)
class StreamStats:
    """How the stream kept time over one window (since the previous :meth:`SetpointStreamer.take_stats`).

    Attributes
    ----------
    achieved_rate_hz
        1 / mean tick period, Hz; 0.0 if the window holds no period.
    period_jitter_p99_s
        99th percentile of |tick period - nominal period|, s; NaN if no period.
    profile_latency_max_s
        Longest time from a stroke's arrival (:meth:`SetpointStreamer.play`) to its first setpoint written, s; NaN if
        no stroke started in the window.
    telemetry_age_s
        Time since the latest telemetry arrived, s; NaN if none has.
    max_period_s
        Longest tick period, s; NaN if no period.
    late_strokes
        Command ids of the strokes released in the window that were not ``timing_ok`` (a setpoint gap beyond
        :attr:`SetpointStreamer.gap_budget`), oldest first, with the largest gap of each [s].
    """

    achieved_rate_hz: float
    period_jitter_p99_s: float
    profile_latency_max_s: float
    telemetry_age_s: float
    max_period_s: float = math.nan
    late_strokes: tuple[tuple[int, float], ...] = ()


@dataclass
class _Book:
    """One started stroke, from its first setpoint to its outcome.

    ``started`` [s, host clock]: the sample time of its first setpoint; the stroke's (nonfinite, clamp, rate-limit)
    ``counts`` at the start; the device ``session`` and link ``disconnects`` it started in; ``max_error`` [rad] the
    largest tracking error so far (NaN until a measured sample); ``last_sent`` and ``max_gap`` [s]: the sample time
    of its latest setpoint and the largest gap between two of its setpoints so far; ``returning`` while its return
    flies; once finished (after its return, if any), ``due`` [s] and the ``end_counts``.
    """

    ticket: StrokeTicket
    started: float
    counts: tuple[int, int, int]
    session: int
    disconnects: int
    max_error: float = math.nan
    last_sent: float = math.nan
    max_gap: float = 0.0
    returning: bool = False
    due: float = math.inf
    end_counts: tuple[int, int, int] | None = None
    closed: bool = field(default=False)
    # Played by the device (rig link v3): its stroke id, the start sent and its instants as reported, on the device
    # clock [s] (NaN until then); ``deadline`` [s, host clock] by which its end (or, once cut, the answer to the stop)
    # must come; ``cut_reason``: why the host or the device cut it (None while it plays as planned); ``held_from``
    # [s, device clock]: from when the device holds the wings (its end, or its cut), once reported; ``stops`` sent.
    device_id: int | None = None
    device_requested: float = math.nan
    device_start: float = math.nan
    device_end: float = math.nan
    device_return_end: float = math.nan
    deadline: float = math.inf
    cut_reason: str | None = None
    host_cut: bool = False  # the cut is the host's (a stop sent), not the device's own
    reported: bool = False  # the device reported the stroke moving (a STARTED, FINISHED or RETURNED, fitting or not)
    held_from: float = math.nan
    frames_at_hold: int = 0  # telemetry frames received when the device said it holds the wings
    frame_deadline: float = math.inf
    stops: int = 0

    def device_instants(self) -> tuple[float, float, float]:
        """(start, down-stroke end, return end) on the device clock [s]: the reported ones, NaN where not reported."""
        return self.device_start, self.device_end, self.device_return_end


class SetpointStreamer:
    """Streams setpoints to one backend at a fixed rate and books strokes and timing.

    Parameters
    ----------
    backend
        The servo backend, opened (:meth:`ServoBackend.open`) before the first :meth:`tick`.
    player
        Chooses each tick's setpoint while active.
    period
        Nominal tick period, s (> 0): the first tick's dt, and the reference of the jitter figure.
    result_delay
        How long the result waits for the telemetry of the stroke's end after the end's instant at the device (its
        planned end plus the backend's ``playout_delay``), s (>= 0): the link's delay and the telemetry period.
    park_speed
        Wing speed of every move to the safe pose, rad/s (> 0): the watchdog's, after :meth:`deactivate` and in
        :meth:`close`; None for the player's ``preposition_speed``. Never above the calibrated speed limit (the
        lower of the two joints'), so the limiter never has to shorten these steps.
    clock
        Monotonic clock, s: stamps the moment a stroke's first setpoint has been written, for the latency figure.
    gap_budget
        Largest gap between two setpoints of a stroke that still plays it on time, s (> 0); None for
        three stream periods (``3 * period``).
    stroke_lead
        How far ahead of its start a stroke is handed to a device that plays whole strokes (rig link v3), s (> 0):
        the host's and the link's worst delay between the decision and the device reading the frame. A stroke that
        reaches the device later is refused by it (REFUSED, with the reason), never started late.

    Attributes
    ----------
    gap_budget
        The budget in use, s: a stroke with a larger gap between two of its setpoints is not ``timing_ok``.
    inputs_rejected
        Streamed setpoint pairs with a non-finite angle (:meth:`stream`), active or not; while active each is also
        counted once by the limiter (rejected), which holds both joints' last good angles whenever it is re-sent.
    """

    def __init__(self, *, backend: ServoBackend, player: StrokePlayer, period: float, result_delay: float,
                 park_speed: float | None = None, clock: Callable[[], float] = time.monotonic,
                 gap_budget: float | None = None, stroke_lead: float = 0.05) -> None:
        checks.positive("SetpointStreamer: period", period, unit="s")
        checks.within("SetpointStreamer: stroke_lead", stroke_lead, 1e-3, riglink.MAX_STROKE_LEAD / 2, unit="s")
        self.stroke_lead = stroke_lead
        if gap_budget is not None:
            checks.positive("SetpointStreamer: gap_budget", gap_budget, unit="s")
        checks.non_negative("SetpointStreamer: result_delay", result_delay, unit="s")
        if park_speed is not None:
            checks.positive("SetpointStreamer: park_speed", park_speed, unit="rad/s")
        self.backend = backend
        self.gap_budget = gap_budget if gap_budget is not None else 3.0 * period
        self._player = player
        self._period = period
        self._result_delay = result_delay
        self._park_speed = park_speed
        self._park_speed_now = park_speed
        self._clock = clock
        self._active = False
        self._parking = False
        self._arrivals: dict[int, float] = {}  # id(ticket) -> arrival [s]; tickets live in the player's queue
        self._flying: _Book | None = None
        self._pending: list[_Book] = []
        self._cut: list[StrokeOutcome] = []  # interrupted between ticks, released by the next tick
        self._periods = PeriodStats()  # every tick period since the last take_stats
        self._latencies: list[float] = []
        self._late: list[tuple[int, float]] = []  # (command id, largest gap [s]) released not timing_ok, this window
        # The setpoints sent, newest last: (host time the device plays it [s]: its sample time plus the backend's
        # playout delay, right, left [rad], the strokes under way then); each measured frame is compared with the one
        # the device was playing at the instant the frame describes.
        self._sent: deque[tuple[float, float, float, tuple[_Book, ...]]] = deque(maxlen=_SENT_KEPT)
        self._history: deque[Telemetry] = deque(maxlen=_HISTORY_FRAMES)  # what the open strokes are read from
        self._history_session = backend.session  # the device session the kept frames are of
        self._frames_seen = 0  # telemetry frames received in all (the hand-back takes only frames after its answer)
        # What the limiter counted for streamed pairs (rejected, clamped, rate-limited): left out of every stroke's.
        self._stream_counts = [0, 0, 0]
        self._stream_rate_counted = False  # the held streamed pair has counted as rate-limited once already
        self.inputs_rejected = 0

    # ---- state ------------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        """Whether strokes and streamed setpoints are accepted and played."""
        return self._active

    @property
    def estopped(self) -> bool:
        """Whether an e-stop is latched: the servos are cut, and nothing is taken until :meth:`activate`."""
        return self.backend.estopped

    @property
    def parking(self) -> bool:
        """Inactive, and still bringing the wings to the safe pose."""
        return self._parking

    @property
    def can_move(self) -> bool:
        """Whether setpoints can reach the servos now: the link is connected and no e-stop is latched."""
        return not self.backend.estopped and self.backend.link_state is LinkState.CONNECTED

    @property
    def phase(self) -> Phase:
        """The player's phase."""
        return self._player.phase

    # ---- lifecycle --------------------------------------------------------------------------
    def activate(self) -> None:
        """Start playing. A latched e-stop is cleared first by a new handshake.

        Raises
        ------
        DeviceError
            The handshake failed; the streamer stays inactive.
        """
        if self.backend.estopped:
            self.backend.clear_estop()
        self._forget_inputs()
        self._active, self._parking = True, False

    def deactivate(self, *, reason: str = "driver deactivated",
                   park_speed: float | None = None) -> tuple[StrokeOutcome, ...]:
        """Stop playing; the following ticks bring the wings to the safe pose.

        Parameters
        ----------
        reason
            Why: the reason of the outcomes of the strokes this cuts.
        park_speed
            Wing speed to park at this time, rad/s (> 0); None for the streamer's ``park_speed``. Never above the
            calibrated speed limit.

        Returns
        -------
        tuple of StrokeOutcome
            The flying stroke, INTERRUPTED, and the strokes not started yet, REFUSED.
        """
        if park_speed is not None:
            checks.positive("SetpointStreamer.deactivate: park_speed", park_speed, unit="rad/s")
        outcomes = self._cut_all(reason)
        self._active = False
        self._forget_inputs()
        self._parking = True
        self._park_speed_now = park_speed if park_speed is not None else self._park_speed
        return outcomes

    def estop(self) -> tuple[StrokeOutcome, ...]:
        """Cut the servos now and latch (the backend's e-stop); :meth:`activate` resumes.

        Returns
        -------
        tuple of StrokeOutcome
            The flying stroke, INTERRUPTED, and the strokes not started yet, REFUSED (reason "e-stop").
        """
        self.backend.estop()  # first: nothing may delay the cut
        outcomes = self._cut_all("e-stop")
        self._forget_inputs()
        self._parking = False
        return outcomes

    def close(self, *, safe_pose: bool, timeout: float = 5.0,
              sleep: Callable[[float], None] = time.sleep) -> tuple[StrokeOutcome, ...]:
        """Close the backend; with ``safe_pose``, first bring the wings to the safe pose (blocking).

        Parameters
        ----------
        safe_pose
            Park first: one limited step per ``period`` at the park speed, until the safe pose is sent, the link goes
            down or an e-stop is latched, for at most ``timeout``.
        timeout
            Longest parking, s.
        sleep
            Waits one period, s (injectable for tests).

        Returns
        -------
        tuple of StrokeOutcome
            The flying stroke (INTERRUPTED), the strokes not started (REFUSED), the finished strokes whose result was
            not due yet (FLOWN, with the roll measured so far), and any cut since the last tick.
        """
        outcomes = self._cut_all("driver closed")
        self._active = False
        self._forget_inputs()
        if safe_pose:
            self._park_blocking(timeout=timeout, sleep=sleep)
        self._parking = False
        flying, self._flying = self._flying, None
        if flying is not None:  # a stroke the device was told to stop and that did not answer (in time, or at all)
            self._cut.append(self._device_cut_outcome(flying, same_session=flying.session == self.backend.session))
        outcomes += tuple(self._cut) + self._release(self._pending)
        self._cut, self._pending = [], []
        self.backend.close()
        return outcomes

    def _park_blocking(self, *, timeout: float, sleep: Callable[[float], None]) -> None:
        backend = self.backend
        steps = max(1, math.ceil(timeout / self._period))
        while self._flying is not None and self._flying.device_id is not None and steps > 0:
            # A stroke the device plays was stopped: the wings are parked from where the device holds them.
            steps -= 1
            sleep(self._period)
            now = self._clock()
            self._poll(now=now)
            self._device_events(now=now)
            self._check_continuity(now=now)
            self._settle_device(now=now)
        for _ in range(steps):
            if backend.at_safe_pose() or not self.can_move:
                return
            backend.step_to_safe_pose(dt=self._period, speed=self._safe_pose_speed(self._park_speed_now))
            if backend.at_safe_pose():
                return
            sleep(self._period)
            backend.poll()

    # ---- inputs -----------------------------------------------------------------------------
    def play(self, ticket: StrokeTicket, *, now: float) -> bool:
        """Queue ``ticket``, arrived at ``now`` [s]; False (and dropped) if not active or an e-stop is latched."""
        if not self._active or self.estopped:
            return False
        self._arrivals[id(ticket)] = now
        self._player.play(ticket)
        return True

    def stream(self, *, right: float, left: float, now: float) -> bool:
        """A streamed wing setpoint pair [rad] at ``now`` [s]; False (and dropped) if not active.

        A pair with a non-finite angle counts in :attr:`inputs_rejected` (active or not). An accepted pair is
        counted by the limiter here, once (rejected: a NaN/inf angle, then both joints hold their last good angles;
        or clamped), as the sim counts a streamed pair when it arrives; its re-sends at the following ticks are
        limited but not counted again (rate-limited at most once).
        """
        if not (math.isfinite(right) and math.isfinite(left)):
            self.inputs_rejected += 1
        if not self._active:
            return False
        verdict = self.backend.limiter.check(right=right, left=left)
        self._stream_counts[0] += verdict.nonfinite
        self._stream_counts[1] += verdict.angle_clamped
        self._stream_rate_counted = False
        self._player.stream(right=right, left=left, now=now)
        return True

    # ---- the tick ---------------------------------------------------------------------------
    def tick(self, *, now: float) -> TickReport:
        """Poll the device, stream this tick's setpoint and release the results that are due, at ``now`` [s]."""
        dt = self._periods.tick(now)
        if math.isnan(dt):
            dt = self._period
        backend = self.backend
        frames = self._poll(now=now)
        self._track_error(frames)
        device_events = self._device_events(now=now)
        self._check_continuity(now=now)
        self._settle_device(now=now)
        sent, events = None, ()
        if self.can_move and (self._active or self._parking):
            sent, events = self._stream(now=now, dt=max(dt, _MIN_DT))
        events = device_events + tuple(events)
        results = tuple(self._cut) + self._release_due(now=now)
        self._cut = []
        return TickReport(sent=sent, events=events, results=results, telemetry=backend.read_telemetry(),
                          frames=frames)

    def _poll(self, *, now: float) -> tuple[Telemetry, ...]:
        """Poll the device and keep the frames that arrived (:meth:`_remember`); returns them."""
        backend = self.backend
        backend.poll()
        frames = backend.take_telemetry()
        if backend.session != self._history_session:
            # A new device session: the device's clock may have restarted, so no older frame may be read by its
            # stamp against this session's instants (and no stroke spans two sessions: those are cut).
            self._history.clear()
            self._history_session = backend.session
        self._frames_seen += len(frames)
        self._remember(frames, now=now)
        return frames

    def _remember(self, frames: tuple[Telemetry, ...], *, now: float) -> None:
        """Keep the frames the open strokes may still be read from: since a margin before the oldest one's start."""
        self._history.extend(frames)
        books = ([self._flying] if self._flying is not None else []) + self._pending
        starts = [book.started for book in books if math.isfinite(book.started)]
        keep_from = min(starts, default=now) - _HISTORY_MARGIN
        while self._history and self._history[0].sampled < keep_from:
            self._history.popleft()

    def _stream(self, *, now: float, dt: float) -> tuple[LimitedSetpoint | None, tuple[StrokeEvent, ...]]:
        backend = self.backend
        if self._flying is not None and self._flying.device_id is not None:
            # The device plays the stroke, or has not handed the wings back yet (its end's or its stop's frame has not
            # come): nothing to send, whatever the state (a setpoint now would start from where the wings are not).
            return None, ()
        if self._active:
            setpoint, events = self._player.setpoint(now=now, position=backend.limiter.last)
        else:
            setpoint, events = None, []
        # The start is booked before its first setpoint goes out, so that setpoint counts for the stroke and the
        # start roll is the body's before the wings move.
        for event in events:
            if event.kind == "started":
                self._start(event.ticket, now=event.stamp)
                if self._hand_over(event.ticket, now=now):
                    return None, tuple(events)
        if setpoint is not None and self._player.phase is Phase.STREAMING:
            sent = self._send_streamed(setpoint, dt=dt, now=now)
        elif setpoint is not None:
            sent = backend.send_setpoints(right=setpoint[0], left=setpoint[1], dt=dt, sample_time=now)
        else:
            # Watchdog (active) or parking (inactive): a slow step towards the safe pose, never a fling.
            speed = self._safe_pose_speed(self._park_speed if self._active else self._park_speed_now)
            sent = backend.step_to_safe_pose(dt=dt, speed=speed, sample_time=now)
        if self._flying is not None:  # a setpoint of the flying stroke (or of its return)
            book = self._flying
            if math.isfinite(book.last_sent):
                book.max_gap = max(book.max_gap, now - book.last_sent)
            book.last_sent = now
        for event in events:
            if event.kind == "started":
                arrival = self._arrivals.pop(id(event.ticket), None)
                if arrival is not None:
                    self._latencies.append(self._clock() - arrival)
            elif event.kind == "finished" and event.ticket.return_stroke is not None:
                self._returning(event.ticket)
            else:  # "finished" without a return, or "returned"
                self._finish(event.ticket, now=now)
        under_way = ([self._flying] if self._flying is not None else []) + list(self._pending)
        self._sent.append((now + backend.playout_delay, sent.right, sent.left, tuple(under_way)))
        if self._parking and backend.at_safe_pose():
            self._parking = False
        return sent, tuple(events)

    def _hand_over(self, ticket: StrokeTicket, *, now: float) -> bool:
        """Hand the stroke that starts now to a device that plays whole strokes, to start ``stroke_lead`` from now;
        False (it is streamed) if the device does not play strokes, the motion would leave the limits (the limiter
        then clamps or slows its setpoints and they are counted, as on every backend) or the frame did not go out."""
        backend = self.backend
        if not backend.plays_strokes:
            return False
        bounds = motion_bounds(stroke=ticket.stroke, return_stroke=ticket.return_stroke)
        if backend.limiter.outside(low=bounds.low, high=bounds.high, speed=bounds.speed):
            return False
        start = now + self.stroke_lead
        sent = backend.send_stroke(stroke=ticket.stroke, return_stroke=ticket.return_stroke, start=start)
        if sent is None:
            return False
        book = self._flying
        (book.device_id, book.device_requested), book.started = sent, start
        total = ticket.stroke.duration + (ticket.return_stroke.duration if ticket.return_stroke is not None else 0.0)
        book.deadline = start + total + self._result_delay + DEVICE_REPORT_TIMEOUT
        arrival = self._arrivals.pop(id(ticket), None)
        if arrival is not None:
            self._latencies.append(self._clock() - arrival)
        self._player.hand_over()
        return True

    def _device_events(self, *, now: float) -> tuple[StrokeEvent, ...]:
        """Book what the device reported of the stroke it plays (each instant checked against the plan: a report
        that does not fit it cuts the stroke); the player's events they stand for."""
        out: list[StrokeEvent] = []
        kinds = riglink.StrokeEventKind
        for event in self.backend.take_stroke_events():
            book = self._flying
            if book is None or book.device_id != event.stroke_id or event.session != book.session:
                continue  # of a stroke already settled (or of another session): its outcome is out
            ticket, t = book.ticket, event.device_time
            back = ticket.return_stroke
            if event.kind in (kinds.STARTED, kinds.FINISHED, kinds.RETURNED):
                book.reported = True
            if event.kind is kinds.STARTED:
                if math.isfinite(book.device_start) or not _near(t, book.device_requested):
                    self._cut_device(book, reason=f"the rig reported a start at {t:.6f} s for one sent for "
                                                  f"{book.device_requested:.6f} s on its clock", now=now)
                    continue
                book.device_start, book.started = t, event.host_time
            elif event.kind is kinds.FINISHED:
                if not _near(t, book.device_start + ticket.stroke.duration) or math.isfinite(book.device_end):
                    self._cut_device(book, reason=f"the rig reported the down-stroke's end at {t:.6f} s, not "
                                                  "its planned instant", now=now)
                    continue
                book.device_end = t
                out.append(StrokeEvent("finished", ticket, event.host_time))
                if back is None:
                    self._ended(book, t, now=now)
                else:
                    book.returning = True
            elif event.kind is kinds.RETURNED:
                if back is None or not _near(t, book.device_end + back.duration) or \
                        math.isfinite(book.device_return_end):
                    self._cut_device(book, reason=f"the rig reported the return's end at {t:.6f} s, not its "
                                                  "planned instant", now=now)
                    continue
                book.device_return_end = t
                out.append(StrokeEvent("returned", ticket, event.host_time))
                self._ended(book, t, now=now)
            else:  # REFUSED or ABORTED: the answer to a cut, or the device's own
                if math.isfinite(book.held_from):
                    continue  # it had ended (or been answered) already: the wings are held since then
                if book.cut_reason is None:
                    code = event.code
                    why = _DEVICE_WHY.get(code, f"code {int(code)}")
                    book.cut_reason = (f"the rig refused the stroke: {why} (stroke_lead {self.stroke_lead:g} s)"
                                       if event.kind is kinds.REFUSED and not math.isfinite(book.device_start)
                                       else f"the rig cut the stroke: {why}")
                    self._player.abort()
                self._held(book, t, now=now)
        return tuple(out)

    def _ended(self, book: _Book, t: float, *, now: float) -> None:
        """The device played the stroke to its end at its clock's ``t`` [s]: flown, even if the host had just asked
        it to stop (the end came first; the device answers that stop with the wings already held)."""
        if book.host_cut and not math.isfinite(book.held_from):
            book.cut_reason, book.host_cut = None, False
        self._held(book, t, now=now)

    def _held(self, book: _Book, t: float, *, now: float) -> None:
        """The device holds the wings from its clock's ``t`` [s] on (the stroke's end, or its cut)."""
        if not math.isfinite(book.held_from):
            book.held_from, book.frame_deadline = t, now + HANDBACK_FRAME_TIMEOUT
            book.frames_at_hold = self._frames_seen

    def _cut_device(self, book: _Book, *, reason: str, now: float, stop: bool = True) -> None:
        """Cut the stroke the device plays: ask it to stop (unless ``stop`` is False: an ESTOP did), and wait for its
        answer before anything else is sent (:meth:`_settle_device`)."""
        if math.isfinite(book.held_from) and book.cut_reason is None:
            return  # it has played to its end already: its hand-back is under way, and it is flown
        if book.cut_reason is None:
            book.cut_reason, book.host_cut = reason, True
        self._player.abort()
        if stop and not math.isfinite(book.held_from):
            self.backend.stop_stroke(stroke_id=book.device_id)
            book.stops += 1
        book.deadline = now + STOP_TIMEOUT

    def _settle_device(self, *, now: float) -> None:
        """Hand the wings back once the device holds them and a telemetry frame of that instant has come: the
        limiter restarts from the wings that frame measured, and the stroke's outcome is released (flown, cut or
        refused). Without an answer in time: the stop again, and after STOP_TRIES, from the last measured wings."""
        book = self._flying
        if book is None or book.device_id is None:
            return
        if not math.isfinite(book.held_from):
            if now <= book.deadline:
                return
            if book.cut_reason is None:
                self._cut_device(book, reason=f"the rig did not report the stroke's end within "
                                              f"{DEVICE_REPORT_TIMEOUT:g} s of its planned end", now=now)
                return
            if book.stops < STOP_TRIES and not self.backend.estopped:
                self._cut_device(book, reason=book.cut_reason, now=now)
                return
            self._give_up(book, why="the rig did not answer the stop")
            return
        # The frame that hands the wings back: one that came after the device's answer (never an older one, whatever
        # the answer's stamp says) and describes its hold instant or later.
        new = list(self._history)[-(self._frames_seen - book.frames_at_hold):] \
            if self._frames_seen > book.frames_at_hold else []
        frame = next((f for f in new if f.device_time is not None and f.device_time >= book.held_from), None)
        if frame is None and now > book.frame_deadline:
            frame = new[-1] if new else None  # measured after the answer: where the wings are held
            if frame is None:
                self._give_up(book, why="no telemetry came after the rig's answer")
                return
        if frame is None:
            return
        if frame.measured:
            self.backend.limiter.reset(right=frame.right, left=frame.left)
        self._flying = None
        book.end_counts = self._stroke_counts()
        if book.cut_reason is None:  # played to its end: hold where it left the wings
            self._player.device_ended(now=now)
            self._cut.extend(self._release([book]))
        else:
            self._cut.append(self._device_cut_outcome(book, same_session=True))

    def _give_up(self, book: _Book, *, why: str) -> None:
        """The device does not say where it holds the wings: nothing may be streamed from a guess (a rig still
        playing the stroke would take the next setpoint it accepts as a jump), so the e-stop is latched (the servos
        are cut; activate handshakes again and restarts from measured wings) and the stroke is cut for that."""
        self.backend.estop()
        book.cut_reason = f"{book.cut_reason}; {why}: e-stop latched"
        self._flying = None
        book.end_counts = self._stroke_counts()
        self._cut.append(self._device_cut_outcome(book, same_session=True))

    def _device_cut_outcome(self, book: _Book, *, same_session: bool) -> StrokeOutcome:
        """The outcome of a stroke the device was given and that did not play to its end: INTERRUPTED if the device
        reported it moving (its rolls up to the cut within one session, if it reported the start; else NaN), else
        REFUSED."""
        if not math.isfinite(book.device_start) and book.reported:
            return self._interrupted(book, reason=book.cut_reason, same_session=False)
        if not math.isfinite(book.device_start):
            book.closed = True
            reason = book.cut_reason or "not started"
            if not reason.startswith("the rig refused"):
                reason = f"{reason} before the stroke started"
            return StrokeOutcome.not_flown(ticket=book.ticket, status=REFUSED, reason=reason)
        return self._interrupted(book, reason=book.cut_reason, same_session=same_session)

    def _send_streamed(self, setpoint: tuple[float, float], *, dt: float, now: float) -> LimitedSetpoint:
        """Re-send the held streamed pair: limited as every setpoint, counted only as rate-limited, and that once
        (it was counted as rejected or clamped when it arrived, :meth:`stream`)."""
        limiter = self.backend.limiter
        with limiter.counting(nonfinite=False, angle_clamped=False, rate_limited=not self._stream_rate_counted):
            sent = self.backend.send_setpoints(right=setpoint[0], left=setpoint[1], dt=dt, sample_time=now)
        if sent.rate_limited and not self._stream_rate_counted:
            self._stream_rate_counted = True
            self._stream_counts[2] += 1
        return sent

    def _safe_pose_speed(self, speed: float | None) -> float:
        """The wing speed [rad/s] of a move to the safe pose: ``speed`` (None: the player's preposition_speed), at
        most the calibrated speed limit."""
        speeds = [self._player.preposition_speed if speed is None else speed]
        speeds += [joint.max_speed for joint in self.backend.limiter.joints if joint.max_speed is not None]
        return min(speeds)

    def _track_error(self, frames: tuple[Telemetry, ...]) -> None:
        """Each measured frame against the setpoint the device was playing at the instant the frame describes: the
        last one sent whose sample time plus the backend's playout delay is not after the frame's, charged to the
        strokes under way when that setpoint was sent."""
        for telemetry in frames:
            if not telemetry.measured:
                continue
            self._track_device_error(telemetry)
            k = bisect_right(self._sent, telemetry.sampled, key=lambda entry: entry[0]) - 1
            if k < 0:
                continue  # before every setpoint still kept: nothing to compare with
            _, right, left, books = self._sent[k]
            error = max(abs(telemetry.right - right), abs(telemetry.left - left))
            for book in books:
                if not book.closed:
                    book.max_error = error if math.isnan(book.max_error) else max(book.max_error, error)

    def _track_device_error(self, telemetry: Telemetry) -> None:
        """A frame against the stroke the device plays, at the frame's instant in the stroke (its device time
        from the reported start): the planned down-stroke or return."""
        book = self._flying
        if book is None or book.device_id is None or not math.isfinite(book.device_start) or \
                telemetry.device_time is None:
            return
        ticket = book.ticket
        tau = telemetry.device_time - book.device_start
        if tau < 0.0 or telemetry.device_time > book.held_from:  # before the start, or after a cut's hold began
            return
        if tau <= ticket.stroke.duration or ticket.return_stroke is None:
            q_r, q_l, _, _ = ticket.stroke.wings(t=tau)
        else:
            q_r, q_l, _, _ = ticket.return_stroke.wings(t=tau - ticket.stroke.duration)
        error = max(abs(telemetry.right - float(q_r)), abs(telemetry.left - float(q_l)))
        book.max_error = error if math.isnan(book.max_error) else max(book.max_error, error)

    def _check_continuity(self, *, now: float) -> None:
        """Interrupt the strokes under way if the link went down or the device started a new session, or the device
        that plays the flying stroke has not reported its end in time."""
        books = ([self._flying] if self._flying is not None else []) + self._pending
        if not books:
            return
        backend = self.backend
        stats = backend.stats()
        down = backend.link_state is not LinkState.CONNECTED
        for book in books:
            # A return's cut says so, in the sim's words ("during its return").
            if book.end_counts is None:
                what = "during its return" if book.returning else "during the stroke"
            else:
                what = f"before the {'return' if book.returning else 'stroke'}'s end was measured"
            same_session = book.session == backend.session
            if not same_session:
                reason = (f"device restarted or reconnected {what}"
                          + (" (its roll spans two device sessions)" if book.end_counts is None else ""))
            elif down or book.disconnects != stats.disconnects:
                reason = f"link lost {what}: {stats.last_error}"
            else:
                continue
            if book.device_id is not None and book.cut_reason is not None:  # cut before: that is why it ended
                self._cut.append(self._device_cut_outcome(book, same_session=same_session))
            else:
                self._cut.append(self._interrupted(book, reason=reason, same_session=same_session))
            if book is self._flying:
                self._player.abort()
                self._flying = None
            else:
                self._pending.remove(book)

    def _start(self, ticket: StrokeTicket, *, now: float) -> None:
        self._flying = _Book(ticket=ticket, started=now, counts=self._stroke_counts(), session=self.backend.session,
                             disconnects=self.backend.stats().disconnects)

    def _returning(self, ticket: StrokeTicket) -> None:
        """The down-stroke ended and its return begins."""
        book = self._flying
        if book is None or book.ticket is not ticket:  # not booked at its start (cannot happen through tick)
            return
        book.returning = True

    def _finish(self, ticket: StrokeTicket, *, now: float) -> None:
        book = self._flying if self._flying is not None and self._flying.ticket is ticket else None
        self._flying = None
        if book is None:  # not booked at its start (cannot happen through tick; kept safe)
            book = _Book(ticket=ticket, started=math.nan, counts=(0, 0, 0), session=self.backend.session,
                         disconnects=self.backend.stats().disconnects)
        book.due = now + self.backend.playout_delay + self._result_delay
        book.end_counts = self._stroke_counts()
        self._pending.append(book)

    def _stroke_counts(self) -> tuple[int, int, int]:
        """The limiter's (rejected, clamped, rate-limited) counts without the streamed pairs': what a stroke's
        counters are differences of, so that a streamed pair that arrives while a stroke flies is not the stroke's."""
        stats = self.backend.stats()
        totals = (stats.nonfinite, stats.angle_clamps, stats.rate_limits)
        return tuple(total - streamed for total, streamed in zip(totals, self._stream_counts))

    def _release_due(self, *, now: float) -> tuple[StrokeOutcome, ...]:
        due = [book for book in self._pending if book.due <= now]
        if not due:
            return ()
        self._pending = [book for book in self._pending if book.due > now]
        return self._release(due)

    def _release(self, books: list[_Book]) -> tuple[StrokeOutcome, ...]:
        outcomes = []
        for book in books:
            book.closed = True
            rejected, clamped, rate_limited = self._counted(book)
            flown, rate, return_roll, return_rate = self._measured(book)
            outcomes.append(StrokeOutcome(
                ticket=book.ticket, flown_roll=flown, final_roll_rate=rate, max_wing_tracking_error=book.max_error,
                setpoints_rejected=rejected, setpoints_clamped=clamped, setpoints_rate_limited=rate_limited,
                status=FLOWN, return_roll=return_roll, return_roll_rate=return_rate,
                **self._timing(book)))
        return tuple(outcomes)

    def _timing(self, book: _Book) -> dict:
        """The outcome's timing fields (``timing_ok``, ``max_setpoint_gap``) of a closed book; a late one is kept
        for :meth:`take_stats`."""
        if book.device_id is not None:
            return self._device_timing(book)
        on_time = book.max_gap <= self.gap_budget
        if not on_time:
            self._late.append((book.ticket.command_id, book.max_gap))
        return {"timing_ok": on_time, "max_setpoint_gap": book.max_gap}

    def _device_timing(self, book: _Book) -> dict:
        """A stroke the device played is on time if it reported its start, its end and its return's end, each at its
        planned offset within :data:`DEVICE_TIMING_TOLERANCE`; the host sent no setpoint of it (gap 0)."""
        start, end, back_end = book.device_instants()
        ticket = book.ticket
        on_time = book.cut_reason is None and _near(start, book.device_requested) and \
            _near(end, start + ticket.stroke.duration)
        if ticket.return_stroke is not None:
            on_time = on_time and _near(back_end, end + ticket.return_stroke.duration)
        return {"timing_ok": bool(on_time), "max_setpoint_gap": 0.0}

    def _interrupted(self, book: _Book, *, reason: str, same_session: bool) -> StrokeOutcome:
        book.closed = True
        rejected, clamped, rate_limited = self._counted(book)
        flown, rate, return_roll, return_rate = self._measured(book) if same_session else (math.nan,) * 4
        return StrokeOutcome(
            ticket=book.ticket, flown_roll=flown, final_roll_rate=rate, max_wing_tracking_error=book.max_error,
            setpoints_rejected=rejected, setpoints_clamped=clamped, setpoints_rate_limited=rate_limited,
            status=INTERRUPTED, reason=reason, return_roll=return_roll, return_roll_rate=return_rate,
            **self._timing(book))

    def _measured(self, book: _Book) -> tuple[float, float, float, float]:
        """(flown_roll [rad], final_roll_rate [rad/s], return_roll [rad], return_roll_rate [rad/s]) of the stroke,
        read at its instants (the module docstring): the down-stroke's roll from its start to its end and, with a
        return whose start telemetry has reached (a return flew or flies after it), the return's from there to its
        end; an instant not reached yet (a cut stroke) reads the latest frame, and a return whose start was not
        reached is NaN."""
        stroke, back = book.ticket.stroke, book.ticket.return_stroke
        if book.device_id is not None:  # the device's own instants, on its clock; a cut: up to where it held
            device = True
            start, down_end, back_end = book.device_instants()
            if not math.isfinite(down_end):
                down_end, back = book.held_from, None  # cut in the down-stroke: no return flew
            elif back is not None and not math.isfinite(back_end):
                back_end = book.held_from
        else:
            device = False
            start = book.started + self.backend.playout_delay
            down_end = start + stroke.duration
            back_end = down_end + (back.duration if back is not None else 0.0)
        roll_0, _ = self._state_at(start, device=device)
        roll_1, rate_1 = self._state_at(down_end, device=device)
        if back is None:
            return roll_1 - roll_0, rate_1, math.nan, math.nan
        reached = self._history and math.isfinite(down_end) and self._frame_time(self._history[-1], device) >= down_end
        if not reached:
            return roll_1 - roll_0, rate_1, math.nan, math.nan
        roll_2, rate_2 = self._state_at(back_end, device=device)
        return roll_1 - roll_0, rate_1, roll_2 - roll_1, rate_2

    @staticmethod
    def _frame_time(frame: Telemetry, device: bool) -> float:
        """When ``frame`` describes: on the device clock [s] for ``device`` (NaN if it has none), else on the host's."""
        if not device:
            return frame.sampled
        return frame.device_time if frame.device_time is not None else math.nan

    def _state_at(self, when: float, *, device: bool = False) -> tuple[float, float]:
        """(roll [rad], roll rate [rad/s]) at host time ``when`` [s] (with ``device``, device time): interpolated
        linearly between the telemetry frames around it; the latest frame if none describes a later time, the
        oldest kept if none an earlier one; NaN without a roll encoder or telemetry."""
        history = self._history
        if not history or not math.isfinite(when):
            return _encoder(self.backend.read_telemetry())
        times = [self._frame_time(frame, device) for frame in history]
        k = bisect_left(times, when)
        if k >= len(history):
            return _encoder(history[-1])
        if k == 0 or times[k] == when:
            return _encoder(history[k])
        if times[k] <= times[k - 1]:  # out of order (a clock map that moved): no interval to interpolate in
            return _encoder(history[k])
        (roll_a, rate_a), (roll_b, rate_b) = _encoder(history[k - 1]), _encoder(history[k])
        w = (when - times[k - 1]) / (times[k] - times[k - 1])
        return roll_a + w * (roll_b - roll_a), rate_a + w * (rate_b - rate_a)

    def _counted(self, book: _Book) -> tuple[int, int, int]:
        """(rejected, clamped, rate-limited) setpoints of the stroke: from its start to its finish, or to now."""
        end = book.end_counts if book.end_counts is not None else self._stroke_counts()
        return tuple(b - a for a, b in zip(book.counts, end))

    def _cut_all(self, reason: str) -> tuple[StrokeOutcome, ...]:
        """Outcomes of the flying stroke (INTERRUPTED) and of the strokes not started (REFUSED), cut for ``reason``."""
        outcomes = []
        if self._flying is not None:
            flying = self._flying
            why = f"{reason} during its return" if flying.returning else reason
            backend = self.backend
            if flying.device_id is not None and backend.link_state is LinkState.CONNECTED \
                    and flying.session == backend.session:
                # The device plays it: stop it there (an e-stop already did) and wait for its answer; the outcome
                # and the hand-back follow (a tick, or close).
                self._cut_device(flying, reason=why, now=self._clock(), stop=not backend.estopped)
            else:
                outcomes.append(self._interrupted(flying, reason=why,
                                                  same_session=flying.session == self.backend.session))
                self._flying = None
        outcomes += [StrokeOutcome.not_flown(ticket=ticket, status=REFUSED,
                                             reason=f"{reason} before the stroke started")
                     for ticket in self._player.waiting()]
        return tuple(outcomes)

    def _forget_inputs(self) -> None:
        self._player.clear()
        self._arrivals.clear()  # their tickets left the player's queue: ids may be reused
        flying = self._flying
        if flying is None or flying.device_id is None or flying.cut_reason is None:
            self._flying = None  # (a stroke the device was told to stop stays until the device answers)

    # ---- statistics -------------------------------------------------------------------------
    def take_stats(self, *, now: float) -> StreamStats:
        """Close the current statistics window at ``now`` [s], return its figures and start the next window."""
        periods = self._periods.summary()
        jitter = self._periods.jitter_p99(nominal=self._period)
        self._periods.clear()
        latencies, self._latencies = np.asarray(self._latencies, dtype=float), []
        late, self._late = tuple(self._late), []
        telemetry = self.backend.read_telemetry()
        return StreamStats(
            achieved_rate_hz=float(periods["rate"]) if periods["n"] else 0.0,
            period_jitter_p99_s=jitter,
            profile_latency_max_s=float(latencies.max()) if latencies.size else math.nan,
            telemetry_age_s=now - telemetry.stamp if telemetry is not None else math.nan,
            max_period_s=float(periods["max"]) * 1e-3 if periods["n"] else math.nan,
            late_strokes=late)


def timing_problem(stats: StreamStats, *, stream_rate: float, gap_budget: float) -> str:
    """Why the stream did not keep time over one statistics window, in words; "" when it did.

    Parameters
    ----------
    stats
        The window's figures (:meth:`SetpointStreamer.take_stats`).
    stream_rate
        The nominal stream rate, Hz (> 0).
    gap_budget
        The streamer's :attr:`~SetpointStreamer.gap_budget`, s.

    Returns
    -------
    str
        "" if the achieved rate was at least :data:`RATE_WARN_SHARE` of ``stream_rate`` and every stroke released
        in the window was ``timing_ok``; else what was not, with the figures (the driver's WARN on /diagnostics).
    """
    problems = []
    if not stats.achieved_rate_hz >= RATE_WARN_SHARE * stream_rate:
        longest = (f", longest period {stats.max_period_s * 1e3:.1f} ms" if math.isfinite(stats.max_period_s)
                   else ", no tick")
        problems.append(f"stream at {stats.achieved_rate_hz:.0f} Hz, below {RATE_WARN_SHARE:.0%} of "
                        f"{stream_rate:g} Hz{longest}")
    if stats.late_strokes:
        ids = ", ".join(str(command_id) for command_id, _ in stats.late_strokes[:5])
        more = f" and {len(stats.late_strokes) - 5} more" if len(stats.late_strokes) > 5 else ""
        worst = max(gap for _, gap in stats.late_strokes)
        problems.append(f"{len(stats.late_strokes)} stroke(s) not played on time ({ids}{more}): a setpoint gap of "
                        f"up to {worst * 1e3:.1f} ms, beyond the {gap_budget * 1e3:.1f} ms budget")
    return "; ".join(problems)


def _near(t: float, planned: float) -> bool:
    """Whether a device instant ``t`` [s] is its ``planned`` one, within :data:`DEVICE_TIMING_TOLERANCE`."""
    return abs(t - planned) <= DEVICE_TIMING_TOLERANCE


def _encoder(telemetry: Telemetry | None) -> tuple[float, float]:
    """(roll [rad], roll rate [rad/s]) of one frame, NaN for what the device does not measure (or no frame)."""
    if telemetry is None:
        return math.nan, math.nan
    return (math.nan if telemetry.roll is None else telemetry.roll,
            math.nan if telemetry.roll_rate is None else telemetry.roll_rate)
