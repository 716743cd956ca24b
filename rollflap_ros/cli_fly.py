"""``rollflap fly --roll-deg X``: fly the body to a roll angle through the running roll_controller, closed loop.

A FlyRoll action client (what ``ros2 action send_goal --feedback fly_roll rollflap_ros/action/FlyRoll ...`` does on
a ROS 2 distro): one goal to ``fly_roll`` in ``--namespace``, one line per stroke's feedback and one for the result,
degrees for people (``--json``: one JSON object per line instead, angles in keys ending ``_deg``, rates in rad/s).

Exit status: 0 when the goal is reached; 1 when it ends otherwise (aborted with its reason, max_strokes, canceled
by someone else, rejected) or nothing answers within ``--timeout``; 2 for bad arguments; 130 after SIGINT (Ctrl-C)
and 143 after SIGTERM, 128 + the signal number: the goal is canceled first and its result printed (the controller
finishes the stroke in the air, so the wings end at the stroke-start pose). Later signals are ignored while the
cancel goes through, so the result is not cut short.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from typing import Any

from rollflap_ros.base import checks
from rollflap_ros.cli import ranged
from rollflap_ros.control.goal import MAX_STROKES_RANGE, TOLERANCE_RANGE
from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE

__all__ = ["add_parser", "run"]

# How long the goal may take to end after a cancel, at most [s] (wall clock): the stroke in the air and its return.
CANCEL_GRACE = 20.0
# Longest wait for DDS in one spin [s]: how soon a signal is noticed.
SPIN_SLICE = 0.05


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``fly`` on an argparse sub-parser collection and return its parser."""
    parser = subparsers.add_parser("fly", help="fly the body to a roll angle through roll_controller (closed loop)",
                                   description=__doc__.split("\n\n")[0])
    # Any finite target is a goal to the controller (it flies max_strokes); ten turns either way is the sane end.
    parser.add_argument("--roll-deg", action=ranged(-3600.0, 3600.0, unit="deg"), required=True,
                        help="target roll [deg], + is a right bank; absolute as roll_state measures it")
    parser.add_argument("--relative", action="store_true", help="the target is measured from the roll at acceptance")
    parser.add_argument("--tolerance-deg", action=ranged(*map(math.degrees, TOLERANCE_RANGE), unit="deg", zero=True),
                        default=0.0,
                        help="done within this of the target [deg], the body at rest; 0 = the controller's default")
    parser.add_argument("--max-strokes", action=ranged(*MAX_STROKES_RANGE, zero=True, integer=True), default=0,
                        help="most strokes; 0 = the controller's default")
    parser.add_argument("--stroke-duration", action=ranged(*STROKE_DURATION_RANGE, unit="s", zero=True), default=0.0,
                        help="down-stroke duration [s]; 0 = the controller's default")
    parser.add_argument("--namespace", default="/", help="ROS namespace of the controller, e.g. /rig_a (default: /)")
    parser.add_argument("--timeout", action=ranged(0.0, 3600.0, above=True, unit="s"), default=30.0, metavar="S",
                        help="longest wall-clock wait for the controller to appear, and then between two of its "
                             "answers (acceptance, feedback, result) [s] (default 30)")
    parser.add_argument("--json", action="store_true", help="print JSON lines instead of text")
    parser.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                        help="ROS arguments for the client node, e.g. --ros-args -r __ns:=/rig_a (last)")
    parser.set_defaults(func=run)
    return parser


def _check(args: argparse.Namespace) -> None:
    """Raise ValueError (exit status 2) for an argument the controller would refuse or that makes no sense."""
    checks.finite("--roll-deg", args.roll_deg)
    checks.non_negative("--tolerance-deg", args.tolerance_deg)
    if not 0 <= args.max_strokes <= 2**32 - 1:
        checks.fail("--max-strokes", f"within [0, {2**32 - 1}]", args.max_strokes)
    low, high = STROKE_DURATION_RANGE
    if args.stroke_duration != 0.0 and not low <= args.stroke_duration <= high:
        checks.fail("--stroke-duration", f"0 or within [{low:g}, {high:g}] s", args.stroke_duration)
    if not (math.isfinite(args.timeout) and 0.0 < args.timeout <= 3600.0):
        checks.fail("--timeout", "within (0, 3600] s", args.timeout)


def _deg(value: float) -> float:
    return math.degrees(value)


def feedback_record(feedback: Any) -> dict[str, Any]:
    """One FlyRoll feedback as plain values: angles in degrees (keys ending _deg), the rate in rad/s."""
    return {"stroke": int(feedback.stroke), "roll_deg": _deg(feedback.roll), "roll_rate": float(feedback.roll_rate),
            "error_deg": _deg(feedback.error), "predicted_roll_deg": _deg(feedback.predicted_roll),
            "c_star_estimate": float(feedback.c_star_estimate), "i_star_estimate": float(feedback.i_star_estimate)}


def result_record(result: Any, *, status: str) -> dict[str, Any]:
    """The FlyRoll result as plain values; ``status`` is the goal's final state (succeeded, aborted, canceled)."""
    return {"status": status, "success": bool(result.success), "roll_deg": _deg(result.roll),
            "error_deg": _deg(result.error), "strokes": int(result.strokes), "reason": result.reason}


def _print(record: dict[str, Any], *, as_json: bool) -> None:
    if as_json:
        print(json.dumps(record), flush=True)
    elif "stroke" in record:
        print(f"stroke {record['stroke']}: roll {record['roll_deg']:+.2f} deg, rate "
              f"{math.degrees(record['roll_rate']):+.2f} deg/s, error {record['error_deg']:+.2f} deg (predicted "
              f"{record['predicted_roll_deg']:+.2f} deg); C* {record['c_star_estimate']:.4g}, "
              f"I* {record['i_star_estimate']:.4g}", flush=True)
    else:
        print(f"{record['status']}: {record['reason']}; roll {record['roll_deg']:+.2f} deg, error "
              f"{record['error_deg']:+.2f} deg after {record['strokes']} strokes", flush=True)


class _Fly:
    """One goal: the signals, the client node, the wait for each answer."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.stop_reason = ""

    def _on_signal(self, signum: int, frame: Any) -> None:  # noqa: ARG002 - signal handler signature
        if not self.stop_reason:
            self.stop_reason = signal.Signals(signum).name
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the cancel short
            signal.signal(sig, signal.SIG_IGN)

    def _fail(self, text: str) -> int:
        if self.args.json:
            print(json.dumps({"status": "failed", "success": False, "reason": text}), flush=True)
        print(f"rollflap fly: {text}", file=sys.stderr, flush=True)
        return 1

    def _interrupted(self) -> int:
        return 130 if self.stop_reason == "SIGINT" else 143

    def run(self) -> int:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        # The handlers are put back at the end: ``rollflap_ros.cli.main(["fly", ...])`` may run inside another
        # program (a test), whose Ctrl-C must work again afterwards.
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        context = rclpy.context.Context()
        ros_args = ["rollflap", "--ros-args", *self.args.ros_args] if self.args.ros_args else []
        rclpy.init(args=ros_args, context=context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            return self._fly(context)
        finally:
            rclpy.try_shutdown(context=context)
            for sig, handler in previous.items():
                if handler is not None:  # None: not set from Python; nothing to put back
                    signal.signal(sig, handler)

    def _fly(self, context: Any) -> int:
        import rclpy
        from action_msgs.msg import GoalStatus
        from rclpy.action import ActionClient

        from rollflap_ros.action import FlyRoll

        args = self.args
        node = rclpy.create_node("rollflap_fly", namespace=args.namespace, context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = ActionClient(node, FlyRoll, "fly_roll")
        last = [time.monotonic()]  # when the controller last answered

        def spin_until(predicate, *, timeout: float, stop_on_signal: bool = True) -> bool:
            deadline = time.monotonic() + timeout
            while not predicate() and time.monotonic() < deadline and rclpy.ok(context=context):
                if stop_on_signal and self.stop_reason:
                    break
                executor.spin_once(timeout_sec=SPIN_SLICE)
            return predicate()

        def on_feedback(message: Any) -> None:
            last[0] = time.monotonic()
            _print(feedback_record(message.feedback), as_json=args.json)

        try:
            where = f"{node.get_namespace().rstrip('/')}/fly_roll"
            if not spin_until(client.server_is_ready, timeout=args.timeout):
                if self.stop_reason:
                    return self._interrupted()
                return self._fail(f"no FlyRoll server at {where} within {args.timeout:g} s (is controller_node "
                                  f"running, in this ROS_DOMAIN_ID and namespace?)")
            goal = FlyRoll.Goal(target_roll=math.radians(args.roll_deg), relative=args.relative,
                                tolerance=math.radians(args.tolerance_deg), max_strokes=args.max_strokes,
                                stroke_duration=args.stroke_duration)
            sent = client.send_goal_async(goal, feedback_callback=on_feedback)
            # The goal is sent: from here a signal cancels it, so wait for the acceptance whatever comes.
            if not spin_until(sent.done, timeout=args.timeout, stop_on_signal=False):
                return self._fail(f"{where} did not answer the goal within {args.timeout:g} s")
            handle = sent.result()
            if not handle.accepted:
                return self._fail(f"{where} rejected the goal")
            last[0] = time.monotonic()
            result = handle.get_result_async()
            while not result.done():
                if self.stop_reason:
                    canceled = handle.cancel_goal_async()
                    spin_until(lambda: result.done() and canceled.done(), timeout=CANCEL_GRACE,
                               stop_on_signal=False)
                    break
                spin_until(result.done, timeout=SPIN_SLICE * 4)
                if time.monotonic() - last[0] > args.timeout and not result.done():
                    return self._fail(f"no feedback or result from {where} for {args.timeout:g} s")
            if not result.done():
                self._fail(f"the goal did not end within {CANCEL_GRACE:g} s of the cancel")
                return self._interrupted()
            answer = result.result()
            status = {GoalStatus.STATUS_SUCCEEDED: "succeeded", GoalStatus.STATUS_ABORTED: "aborted",
                      GoalStatus.STATUS_CANCELED: "canceled"}.get(answer.status, f"status {answer.status}")
            _print(result_record(answer.result, status=status), as_json=args.json)
            if self.stop_reason:
                return self._interrupted()
            return 0 if answer.status == GoalStatus.STATUS_SUCCEEDED and answer.result.success else 1
        finally:
            client.destroy()
            executor.remove_node(node)
            node.destroy_node()


def run(args: argparse.Namespace) -> int:
    """Check the arguments, send the goal, print what comes back; return the exit status."""
    _check(args)
    return _Fly(args).run()
