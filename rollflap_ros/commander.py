"""A client node that sends roll commands and collects what comes back: the planner's profile and the rig's result.

What `rollflap command` and `make demo` use; the equivalent of `ros2 topic pub /roll_command ...` followed by
`ros2 topic echo /downstroke_profile` and `/stroke_result`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from rollflap_ros.messages import RELIABLE_QOS, has_stroke
from rollflap_ros.msg import DownstrokeProfile, RollCommand, RollState, StrokeResult



@dataclass
class Exchange:
    """One command and its answers; ``latency`` [s] from publishing the command to receiving the profile.

    ``command`` is None for a profile published directly (:meth:`Commander.post_profile`, an open-loop stroke).
    """

    command: RollCommand | None
    profile: DownstrokeProfile | None = None
    result: StrokeResult | None = None
    latency: float = math.nan


class Commander(Node):
    """Publishes RollCommands and matches DownstrokeProfiles and StrokeResults to them by id."""

    def __init__(self, *, record_states: bool = False, profiles: bool = False, **kwargs) -> None:
        """``profiles``: also publish DownstrokeProfiles of our own (:meth:`post_profile`, open-loop strokes)."""
        super().__init__("rollflap_commander", **kwargs)
        self._commands = self.create_publisher(RollCommand, "roll_command", RELIABLE_QOS)
        self._profiles = self.create_publisher(DownstrokeProfile, "downstroke_profile", RELIABLE_QOS) \
            if profiles else None
        self._sent: dict[int, tuple[Exchange, float]] = {}
        self.states: list[tuple[float, RollState]] = []
        self._answers = self.create_subscription(DownstrokeProfile, "downstroke_profile", self._on_profile,
                                                 RELIABLE_QOS)
        self.create_subscription(StrokeResult, "stroke_result", self._on_result, RELIABLE_QOS)
        if record_states:
            self.create_subscription(RollState, "roll_state", self._on_state, qos_profile_sensor_data)
        self._next_id = int(time.time()) % 1_000_000 * 1000  # ids unlikely to repeat across runs

    def wait_for_planner(self, *, timeout: float) -> bool:
        """Spin until the planner subscribes to roll_command (and publishes downstroke_profile)."""
        # A recorder subscribes to roll_command too; only the planner also publishes downstroke_profile.
        prefix = self.get_namespace().rstrip("/")
        own = 1 if self._profiles is not None else 0
        return self._spin_until(lambda: self._commands.get_subscription_count() > 0
                                and self.count_publishers(f"{prefix}/downstroke_profile") >= 1 + own
                                and self._answers_matched(), timeout)

    def _answers_matched(self) -> bool:
        """Whether our downstroke_profile reader has matched every publisher the graph shows: an answer published
        before that is never delivered to us (a busy machine can take seconds to match)."""
        count = getattr(self._answers, "get_publisher_count", None)  # rclpy >= 7 (Jazzy) has it
        prefix = self.get_namespace().rstrip("/")
        return count is None or count() >= self.count_publishers(f"{prefix}/downstroke_profile")

    def wait_for_rig(self, *, timeout: float) -> bool:
        """Spin until a rig (sim or driver) listens to /downstroke_profile and publishes /stroke_result."""
        prefix = self.get_namespace().rstrip("/")
        return self._spin_until(lambda: self.count_subscribers(f"{prefix}/downstroke_profile") >= 2
                                and self.count_publishers(f"{prefix}/stroke_result") >= 1, timeout)

    def matched(self) -> bool:
        """Whether each publisher of ours has matched every subscriber the graph shows on its topic: a reliable
        message published before a reader has matched never reaches that reader."""
        prefix = self.get_namespace().rstrip("/")
        pairs = [(self._commands, "roll_command")] + ([(self._profiles, "downstroke_profile")] if self._profiles else [])
        return all(pub.get_subscription_count() >= self.count_subscribers(f"{prefix}/{topic}") for pub, topic in pairs)

    def send(self, *, roll: float, stroke_duration: float = 0.0, fly_timeout: float = 5.0,
             plan_timeout: float = 5.0) -> Exchange:
        """Send one command [rad, s]; wait for its profile, and for its flown result if it has a stroke."""
        exchange = self.post(roll=roll, stroke_duration=stroke_duration)
        self._spin_until(lambda: exchange.profile is not None, plan_timeout)
        if exchange.profile is not None and has_stroke(exchange.profile):
            self._spin_until(lambda: exchange.result is not None, fly_timeout)
        return exchange

    def post(self, *, roll: float, stroke_duration: float = 0.0) -> Exchange:
        """Publish one command [rad, s] and return at once; its answers fill in the Exchange while this node spins."""
        self._next_id += 1
        command = RollCommand(id=self._next_id, roll_angle=roll, stroke_duration=stroke_duration)
        command.header.stamp = self.get_clock().now().to_msg()
        exchange = Exchange(command=command)
        self._sent[command.id] = (exchange, time.perf_counter())
        self._commands.publish(command)
        return exchange

    def post_profile(self, profile: DownstrokeProfile) -> Exchange:
        """Publish a DownstrokeProfile straight to the rig (no planner), under a new command id (set in ``profile``),
        and return at once; the rig's StrokeResult fills in the Exchange while this node spins."""
        if self._profiles is None:
            raise RuntimeError("this Commander was made without profiles=True")
        self._next_id += 1
        profile.command_id = self._next_id
        profile.header.stamp = self.get_clock().now().to_msg()
        exchange = Exchange(command=None, profile=profile)
        self._sent[profile.command_id] = (exchange, time.perf_counter())
        self._profiles.publish(profile)
        return exchange

    def spin_until(self, predicate: Callable[[], bool], *, timeout: float) -> bool:
        """Spin until ``predicate()`` is true or ``timeout`` [s] passes; return ``predicate()``."""
        return self._spin_until(predicate, timeout)

    def spin_for(self, seconds: float) -> None:
        """Keep receiving for ``seconds``."""
        self._spin_until(lambda: False, seconds)

    def _spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            rclpy.spin_once(self, timeout_sec=0.01)
        return predicate()

    def _on_profile(self, msg: DownstrokeProfile) -> None:
        entry = self._sent.get(msg.command_id)
        if entry is not None and entry[0].profile is None:
            entry[0].profile, entry[0].latency = msg, time.perf_counter() - entry[1]

    def _on_result(self, msg: StrokeResult) -> None:
        entry = self._sent.get(msg.command_id)
        if entry is not None:
            entry[0].result = msg

    def _on_state(self, msg: RollState) -> None:
        self.states.append((time.perf_counter(), msg))
