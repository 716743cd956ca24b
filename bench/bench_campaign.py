"""Campaign speed: a 100-trial campaign on the sim in fast mode, against the same trials sent one by one, same run.

planner_node and sim_node (fast mode) run as the installed executables in child processes, in a ROS domain of this
run's own (``isolate_ros_environment``). Both sides fly the same 100 roll requests (10 rolls x 10 repeats, 0.1 s
strokes) against the same nodes, one after the other in this process:

- campaign: ``rollflap campaign PLAN --out DIR --json`` in this process (:func:`rollflap_ros.cli.main`): the
  in-process MCAP recording of every topic, the rest between trials (``--rest``, rig time), trials.csv rewritten after
  every trial, the progress bar off, report.png and plan.yaml at the end. Timed from the call to its return (node
  discovery included).
- baseline: a bare :class:`rollflap_ros.commander.Commander` sending the same requests with ``send()``, each waiting
  for its StrokeResult: no recording, no rest, no files. Timed the same way (discovery included).

``python bench/bench_campaign.py [--repeats 10] [--rest 0.0]`` prints both wall times, trials per second and the
ratio campaign/baseline.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rollflap_ros.harness.isolation import isolate_ros_environment  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, installed_executable  # noqa: E402

ROLLS = [10, -20, 30, -35, 25, -10, 5, -5, 15, -25]


def baseline(n_repeats: int) -> tuple[float, int]:
    import rclpy

    from rollflap_ros.commander import Commander

    start = time.perf_counter()
    rclpy.init()
    try:
        commander = Commander()
        assert commander.wait_for_planner(timeout=30.0) and commander.wait_for_rig(timeout=30.0)
        commander.spin_for(0.3)
        flown = 0
        for _ in range(n_repeats):
            for roll in ROLLS:
                exchange = commander.send(roll=math.radians(roll), stroke_duration=0.1, fly_timeout=10.0)
                flown += exchange.result is not None and exchange.result.status == "flown"
        commander.destroy_node()
    finally:
        rclpy.try_shutdown()
    return time.perf_counter() - start, flown


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10, help="passes over the 10 rolls (default 10: 100 trials)")
    parser.add_argument("--rest", type=float, default=0.0, help="the campaign's rest between trials [s of sim time]")
    args = parser.parse_args()
    domain = isolate_ros_environment()
    work = Path(tempfile.mkdtemp(prefix="bench_campaign-"))
    nodes = [NodeProcess([installed_executable("planner_node")], work / "planner.log"),
             NodeProcess([installed_executable("sim_node"), "--ros-args", "-p", "time_mode:=fast",
                         "-p", "trial_from_rest:=true"], work / "sim.log")]  # trials from rest, as measured in the README
    try:
        from rollflap_ros.cli import main as rollflap

        plan = work / "plan.yaml"
        plan.write_text(yaml.safe_dump({"roll_deg": ROLLS, "repeats": args.repeats, "stroke_duration": 0.1,
                                        "rest": args.rest}))
        out = work / "campaign"
        start = time.perf_counter()
        import contextlib
        import io

        captured = io.StringIO()
        with contextlib.redirect_stdout(captured):
            status = rollflap(["campaign", str(plan), "--out", str(out), "--json"])
        campaign_s = time.perf_counter() - start
        document = json.loads(captured.getvalue())
        assert status == 0, status
        baseline_s, baseline_flown = baseline(args.repeats)
    finally:
        for node in nodes:
            node.stop()
    n = len(ROLLS) * args.repeats
    print(f"ROS_DOMAIN_ID={domain}, sim fast mode, {n} roll trials of 0.1 s, campaign rest {args.rest:g} s")
    print(f"campaign : {campaign_s:7.2f} s  {n / campaign_s:6.2f} trials/s  flown {document['n_flown']}/{n}, "
          f"{document['recorded_messages']} messages recorded, missed {document['recording_missed'] or 0}")
    print(f"baseline : {baseline_s:7.2f} s  {n / baseline_s:6.2f} trials/s  flown {baseline_flown}/{n} "
          f"(Commander.send one by one, no recording, no rest)")
    print(f"ratio campaign / baseline: {campaign_s / baseline_s:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
