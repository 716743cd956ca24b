"""Closed loop against open loop: the FlyRoll controller and today's single stroke, on the same rig, same run.

planner_node (C* = 1, I* = 0), sim_node (continuous, ``trial_from_rest:=false``, the "real" rig C* = 1.5,
I* = 0.1) and controller_node run as the installed executables in child processes, in a ROS domain of this run's own.
For each target the rig is re-centred (``/sim/reset``) and then flown twice, one after the other in this process:

- open loop: one RollCommand for the target (``Commander.send``), today's interface: the planner's single stroke,
  which cannot reach beyond ±63.8° and whose model is wrong; the wings then rest at the stroke's end pose.
- closed loop: one FlyRoll goal (``rollflap fly --relative --json`` in this process), strokes until the measured roll
  is within 0.5° with the body at rest.

Each side's final error is read from /roll_state (the rig, not the controller's result) 1 s after it ended, when a
body left rolling has drifted on. Printed: strokes, wall time, final error, residual rate, and the ratios. The
controller learns C*, I* on the first goal and keeps them: later goals show what a corrected model does.

``python bench/bench_fly.py [--targets 30 120 -170]``.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rollflap_ros.harness.isolation import isolate_ros_environment  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, installed_executable  # noqa: E402

HIDDEN = {"c_star": 1.5, "i_star": 0.1}
DRIFT = 1.0  # s after the end at which the rig's roll is read


def _roll_after(commander, seconds: float) -> tuple[float, float]:
    commander.spin_for(seconds)
    state = commander.states[-1][1]
    return state.roll, state.roll_rate


def _reset(node, client) -> None:
    from std_srvs.srv import Trigger

    future = client.call_async(Trigger.Request())
    node.spin_until(future.done, timeout=10.0)
    assert future.done() and future.result().success, "sim reset failed"
    node.spin_for(0.3)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", type=float, nargs="+", default=[30.0, 120.0, -170.0], help="targets [deg]")
    args = parser.parse_args()
    domain = isolate_ros_environment()
    work = Path(tempfile.mkdtemp(prefix="bench_fly-"))
    rig = ["-p", "trial_from_rest:=false", *(a for name, value in HIDDEN.items() for a in ("-p", f"{name}:={value}"))]
    nodes = [NodeProcess([installed_executable("planner_node")], work / "planner.log"),
             NodeProcess([installed_executable("sim_node"), "--ros-args", *rig], work / "sim.log"),
             NodeProcess([installed_executable("controller_node")], work / "controller.log")]
    import rclpy
    from std_srvs.srv import Trigger

    from rollflap_ros.cli import main as rollflap
    from rollflap_ros.commander import Commander

    rows = []
    rclpy.init()
    try:
        commander = Commander(record_states=True)
        reset = commander.create_client(Trigger, "sim/reset")
        assert commander.wait_for_planner(timeout=30.0) and commander.wait_for_rig(timeout=30.0)
        assert reset.wait_for_service(timeout_sec=30.0)
        commander.spin_for(1.0)
        for target_deg in args.targets:
            target = math.radians(target_deg)
            _reset(commander, reset)
            start = time.perf_counter()
            exchange = commander.send(roll=target, fly_timeout=10.0)
            open_s = time.perf_counter() - start
            open_roll, open_rate = _roll_after(commander, DRIFT)
            feasible = exchange.profile is not None and exchange.profile.feasible

            _reset(commander, reset)
            captured = io.StringIO()
            start = time.perf_counter()
            with contextlib.redirect_stdout(captured):
                status = rollflap(["fly", "--roll-deg", str(target_deg), "--relative", "--json", "--timeout", "60"])
            closed_s = time.perf_counter() - start
            lines = [json.loads(line) for line in captured.getvalue().splitlines() if line.strip()]
            result = lines[-1] if lines else {}
            closed_roll, closed_rate = _roll_after(commander, DRIFT)
            rows.append((target_deg, feasible, open_s, open_roll, open_rate, status, result.get("strokes", 0),
                         closed_s, closed_roll, closed_rate, result.get("reason", "")))
        commander.destroy_node()
    finally:
        rclpy.try_shutdown()
        for node in nodes:
            node.stop()

    print(f"ROS_DOMAIN_ID={domain}; rig C* {HIDDEN['c_star']}, I* {HIDDEN['i_star']}, never re-centred within a "
          f"flight; planner and controller start from C* 1, I* 0; errors read from /roll_state {DRIFT:g} s after the end")
    print(f"{'target':>7} | {'open loop: 1 stroke':^38} | {'closed loop (FlyRoll)':^52}")
    print(f"{'[deg]':>7} | {'time[s]':>7} {'error[deg]':>10} {'rate[rad/s]':>11} {'':>6} | {'strokes':>7} {'time[s]':>7} "
          f"{'error[deg]':>10} {'rate[rad/s]':>11} exit reason")
    for (target_deg, feasible, open_s, open_roll, open_rate, status, strokes, closed_s, closed_roll, closed_rate,
         reason) in rows:
        open_err = target_deg - math.degrees(open_roll)
        closed_err = target_deg - math.degrees(closed_roll)
        print(f"{target_deg:7.1f} | {open_s:7.2f} {open_err:10.3f} {open_rate:11.4f} {'' if feasible else 'reach':>6} | "
              f"{strokes:7d} {closed_s:7.2f} {closed_err:10.3f} {closed_rate:11.4f} {status:4d} {reason}")
        ratio = abs(open_err) / max(abs(closed_err), 1e-6)
        print(f"{'':7}   ratio |error| open / closed: {ratio:.1f}; time closed / open: {closed_s / open_s:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
