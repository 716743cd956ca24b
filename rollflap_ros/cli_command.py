"""`rollflap command`: send one roll command to running nodes by hand and print the answer and the flown result.

The plain-machine equivalent of ``ros2 topic pub --once /roll_command rollflap_ros/msg/RollCommand ...``. It uses
the environment's ROS_DOMAIN_ID and discovery range, so it reaches nodes started in the same environment.
"""
from __future__ import annotations

import argparse
import json
import math

from rollflap_ros.cli import ranged
from rollflap_ros.model.kinematics import STROKE_DURATION_RANGE


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("command", help="send a roll command to a running planner (and sim or driver)",
                                   description=__doc__.splitlines()[0])
    # One down-stroke: half a turn at most either way (as `rollflap plan` and a campaign plan's roll_deg).
    parser.add_argument("--roll-deg", action=ranged(-180.0, 180.0, unit="deg"), required=True,
                        help="requested roll [deg], + is a right bank")
    parser.add_argument("--stroke-duration", action=ranged(*STROKE_DURATION_RANGE, unit="s", zero=True), default=0.0,
                        help="down-stroke duration [s]; 0 = the planner's default")
    parser.add_argument("--timeout", action=ranged(0.0, 3600.0, above=True, unit="s"), default=10.0,
                        help="how long to wait for the planner [s]")
    parser.add_argument("--rig-timeout", action=ranged(0.0, 3600.0, unit="s"), default=2.0,
                        help="how long to wait for a sim or driver to fly the stroke [s]; 0 = plan only")
    parser.add_argument("--namespace", default="/",
                        help="ROS namespace of the rig's planner and sim or driver, e.g. /rig_a (default: the root)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import rclpy

    from rollflap_ros.commander import Commander

    rclpy.init()
    commander = Commander(namespace=args.namespace)
    try:
        if not commander.wait_for_planner(timeout=args.timeout):
            topic = f"{args.namespace.rstrip('/')}/roll_command"
            print(f"no planner is subscribed to {topic} (is planner_node running, in this ROS_DOMAIN_ID and "
                  f"namespace?)")
            return 2
        # A rig (sim or driver) is optional: without one the command is only planned.
        if commander.wait_for_rig(timeout=args.rig_timeout):
            commander.spin_for(0.2)  # the graph shows the rig before its topics have matched ours
        exchange = commander.send(roll=math.radians(args.roll_deg), stroke_duration=args.stroke_duration,
                                  plan_timeout=args.timeout)
    finally:
        commander.destroy_node()
        rclpy.try_shutdown()
    report = summary(exchange)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for key, value in report.items():
            print(f"{key:>22}: {value}")
    return 0 if report["answered"] else 1


def summary(exchange) -> dict:
    """The command's answer and flown result as plain values (degrees for people, radians kept too)."""
    profile, result = exchange.profile, exchange.result
    report = {"command_id": exchange.command.id, "requested_roll_deg": math.degrees(exchange.command.roll_angle),
              "answered": profile is not None}
    if profile is not None:
        report.update(feasible=profile.feasible, reason=profile.reason, profile=profile.profile,
                      sweep_right_deg=math.degrees(profile.sweep_right),
                      sweep_left_deg=math.degrees(profile.sweep_left),
                      peak_time_right=profile.peak_time_right, peak_time_left=profile.peak_time_left,
                      predicted_roll_deg=math.degrees(profile.predicted_roll),
                      round_trip_ms=exchange.latency * 1e3)
    report["flown"] = result is not None
    if result is not None:
        report.update(flown_roll_deg=math.degrees(result.flown_roll), roll_error_deg=math.degrees(result.roll_error),
                      final_roll_rate=result.final_roll_rate, servo_model=result.servo_model)
    return report
