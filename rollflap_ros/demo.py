"""`make demo`: the planner and the simulated rig as two ROS 2 node processes, flying scripted roll commands.

Starts the installed ``planner_node`` and ``sim_node`` (what ``ros2 launch rollflap_ros sim.launch.py`` starts on a
distro) with the package's parameter file, sends a series of roll commands including one out of reach and one
invalid, prints a table, writes a plot of ψ(t) and the wing angles, and exits 0 only if every feasible command was
flown within tolerance and every command got its answer.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from rollflap_ros.harness.isolation import isolate_ros_environment
from rollflap_ros.harness.node_process import NodeProcess, installed_executable

TOLERANCE_DEG = 0.05
SCRIPT_DEG = (10.0, -20.0, 30.0, -40.0, 50.0, 89.0, math.nan)


def start_nodes(out: Path, params_file: Path) -> list[NodeProcess]:
    return [NodeProcess([installed_executable(node), "--ros-args", "--params-file", str(params_file)],
                        out / f"{node}.log") for node in ("planner_node", "sim_node")]


def row(exchange) -> tuple[str, bool]:
    """One table row and whether this command's outcome is acceptable."""
    requested = math.degrees(exchange.command.roll_angle)
    profile, result = exchange.profile, exchange.result
    if profile is None:
        return f"{requested:8.2f}  NO ANSWER", False
    deg = math.degrees
    sweeps = f"{deg(profile.sweep_right):6.1f} {deg(profile.sweep_left):6.1f}"
    peaks = f"{profile.peak_time_right:5.3f} {profile.peak_time_left:5.3f}"
    plan_ms = f"{exchange.latency * 1e3:6.2f}"
    if not math.isfinite(profile.predicted_roll):
        return f"{requested:8.2f}  {'-':>13}  {'-':>11}  {'-':>9}  {'-':>8}  {'-':>8}  {plan_ms}  " \
               f"infeasible: {profile.reason}", not profile.feasible
    if result is None:
        return f"{requested:8.2f}  {sweeps}  {peaks}  {deg(profile.predicted_roll):9.3f}  NOT FLOWN", False
    error = deg(result.flown_roll - profile.predicted_roll)
    status = "ok" if profile.feasible else f"infeasible, nearest flown: {profile.reason}"
    ok = abs(error) <= TOLERANCE_DEG
    if not ok:
        status = f"ERROR {error:+.3f} deg > {TOLERANCE_DEG} deg"
    return (f"{requested:8.2f}  {sweeps}  {peaks}  {deg(profile.predicted_roll):9.3f}  "
            f"{deg(result.flown_roll):8.3f}  {error:+8.4f}  {plan_ms}  {status}"), ok


def plot(states, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = states[0][0]
    t = [s[0] - t0 for s in states]
    fig, (ax_roll, ax_wings) = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
    ax_roll.plot(t, [math.degrees(s[1].roll) for s in states], color="k")
    ax_roll.set_ylabel("roll ψ [deg]")
    ax_roll.grid(True, alpha=0.3)
    ax_wings.plot(t, [math.degrees(s[1].wing_right) for s in states], label="right wing")
    ax_wings.plot(t, [math.degrees(s[1].wing_left) for s in states], label="left wing")
    ax_wings.set_ylabel("wing angle, down-stroke + [deg]")
    ax_wings.set_xlabel("time since the first command [s] (each stroke is a trial from rest)")
    ax_wings.legend()
    ax_wings.grid(True, alpha=0.3)
    fig.suptitle("rollflap_ros demo: planner + simulated rig (/roll_state)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rollflap-demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("demo_output"), help="folder for the plot and node logs")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    domain = isolate_ros_environment(log_dir=args.out / "ros")
    params_file = Path(sys.prefix) / "share" / "rollflap_ros" / "launch" / "rollflap.yaml"
    print(f"rollflap_ros demo: planner_node + sim_node, ROS_DOMAIN_ID={domain}, loopback only; "
          f"parameters {params_file}")

    import rclpy

    from rollflap_ros.commander import Commander

    started = time.monotonic()
    first_command = math.inf
    processes = start_nodes(args.out, params_file)
    rclpy.init()
    commander = Commander(record_states=True)
    try:
        for what, wait in (("planner", commander.wait_for_planner), ("sim", commander.wait_for_rig)):
            if not wait(timeout=30.0):
                print(f"the {what} did not come up; see the logs in {args.out}")
                return 1
        commander.spin_for(1.5)  # discovery between the planner and the sim, which this process cannot see
        first_command = time.perf_counter()
        exchanges = [commander.send(roll=math.radians(d)) for d in SCRIPT_DEG]
        commander.spin_for(0.2)  # the last states after the final stroke
    finally:
        states = [s for s in commander.states if s[0] >= first_command - 0.05]
        commander.destroy_node()
        rclpy.try_shutdown()
        for process in processes:
            process.stop()

    print(f"\n{'req[deg]':>8}  {'sweep R   L':>13}  {'peak R  L':>11}  {'pred[deg]':>9}  {'flown':>8}  "
          f"{'err[deg]':>8}  {'ms':>6}  status")
    results = [row(e) for e in exchanges]
    for text, _ in results:
        print(text)
    all_ok = all(ok for _, ok in results)
    if states:
        plot(states, args.out / "demo.png")
        print(f"\nplot: {args.out / 'demo.png'} ({len(states)} roll states)")
    print(f"{'PASS' if all_ok else 'FAIL'}: every feasible command flown within {TOLERANCE_DEG} deg of its "
          f"prediction; every command answered ({time.monotonic() - started:.1f} s)")
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
