"""A stroke handed to a rig (:class:`StrokeTicket`) and what became of it (:class:`StrokeOutcome`).

Every rig, simulated (:class:`rollflap_ros.sim.flight.RigFlight`) or real
(:class:`rollflap_ros.hardware.streamer.SetpointStreamer`), answers each ticket with exactly one outcome, whose
``status`` is one of the constants below; the node shells publish it as a StrokeResult
(:func:`rollflap_ros.messages.result_msg`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from rollflap_ros.domain.stroke import ReturnStroke, Stroke


@dataclass(frozen=True)
class StrokeTicket:
    """A stroke to fly, the return stroke planned after it (None: none planned), and what the planner said."""

    stroke: Stroke
    command_id: int = 0
    requested_roll: float = math.nan
    predicted_roll: float = math.nan
    return_stroke: ReturnStroke | None = None
    predicted_return_roll: float = math.nan


# What became of a stroke (StrokeResult.status): ran to its end, cut short, never started, replaced in the queue.
FLOWN, INTERRUPTED, REFUSED, SUPERSEDED = "flown", "interrupted", "refused", "superseded"


@dataclass(frozen=True)
class StrokeOutcome:
    """What one stroke achieved; angles in rad from the stroke start, rates in rad/s.

    ``status`` is one of FLOWN, INTERRUPTED, REFUSED, SUPERSEDED, with ``reason`` saying why when not FLOWN.
    ``return_roll`` is the roll the return stroke after it added (from the down-stroke's end) and
    ``return_roll_rate`` the roll rate when the return ended; NaN when the rig flew no return.

    Timing: ``max_setpoint_gap`` [s] is the largest gap between two consecutive setpoints the host sent for the
    stroke (first to last, its return included; 0.0 where the rig plays the stroke on its own clock, as the sim
    does), and ``timing_ok`` whether the stroke was played on time: every gap within the rig's budget
    (:attr:`~rollflap_ros.hardware.streamer.SetpointStreamer.gap_budget`). A stroke that never started has NaN and
    False: nothing of it was played.
    """

    ticket: StrokeTicket
    flown_roll: float
    final_roll_rate: float
    max_wing_tracking_error: float
    setpoints_rejected: int
    setpoints_clamped: int
    setpoints_rate_limited: int = 0
    status: str = FLOWN
    reason: str = ""
    return_roll: float = math.nan
    return_roll_rate: float = math.nan
    timing_ok: bool = True
    max_setpoint_gap: float = 0.0

    @classmethod
    def not_flown(cls, *, ticket: StrokeTicket, status: str, reason: str) -> "StrokeOutcome":
        """The outcome of a stroke that never started (REFUSED, SUPERSEDED): NaN roll, no setpoints, not played."""
        return cls(ticket=ticket, flown_roll=math.nan, final_roll_rate=math.nan, max_wing_tracking_error=math.nan,
                   setpoints_rejected=0, setpoints_clamped=0, status=status, reason=reason, timing_ok=False,
                   max_setpoint_gap=math.nan)

    @property
    def roll_error(self) -> float:
        """Flown minus predicted roll [rad]."""
        return self.flown_roll - self.ticket.predicted_roll
