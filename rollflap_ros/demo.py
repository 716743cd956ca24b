"""`make demo`: the planner and the simulated rig as ROS 2 node processes, open loop and then closed loop.

1. Open loop: starts the installed ``planner_node`` and ``sim_node`` (what ``ros2 launch rollflap_ros
   sim.launch.py trial_from_rest:=true`` starts on a distro) with the package's parameter file and the sim in trial
   mode (every stroke a trial from rest, as the paper's), sends a series of roll commands including one out of reach
   and one invalid, prints a table and writes a plot of ψ(t) and the wing angles (``demo.png``).
2. Closed loop (what ``sim.launch.py controller:=true`` starts): in the namespace ``/closed_loop``, a planner that
   assumes C* = 1, I* = 0, a continuous sim that is the "real" rig (C* = 1.5, I* = 0.1) and ``controller_node``;
   ``rollflap fly --roll-deg 120`` (beyond one stroke's reach) as a child process; writes the measured ψ(t) with the
   target and each stroke's end (``demo_closed_loop.png``).

Exits 0 only if every feasible command was flown within tolerance, every command got its answer, and the closed-loop
goal ended within its tolerance as /roll_state measures it.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from rollflap_ros.files.writing import write_figure
from rollflap_ros.harness.isolation import isolate_ros_environment
from rollflap_ros.harness.node_process import NodeProcess, installed_executable

TOLERANCE_DEG = 0.05
SCRIPT_DEG = (10.0, -20.0, 30.0, -40.0, 50.0, 89.0, math.nan)
# The closed-loop part: the target (beyond one stroke's ±63.8°), the controller's tolerance, the "real" rig's model.
GOAL_DEG, GOAL_TOLERANCE_DEG = 120.0, 0.5
RIG = {"c_star": 1.5, "i_star": 0.1}
CLOSED_LOOP_NS = "/closed_loop"


def start_nodes(out: Path, params_file: Path) -> list[NodeProcess]:
    """The open loop's planner and sim (trials from rest: each command's stroke flies from ψ = 0 at rest)."""
    own = {"planner_node": [], "sim_node": ["-p", "trial_from_rest:=true"]}
    return [NodeProcess([installed_executable(node), "--ros-args", "--params-file", str(params_file), *own[node]],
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
    write_figure(figure=fig, path=path, overwrite=True, what="the demo's figure")  # replaced on every run


def closed_loop(out: Path, params_file: Path) -> tuple[bool, str]:
    """The closed-loop part: a 120° FlyRoll goal on a continuous sim whose model the planner does not know.

    Returns whether the rig ended within the goal's tolerance (read on /roll_state) and a one-line summary.
    """
    import subprocess

    import rclpy
    from rclpy.qos import qos_profile_sensor_data

    from rollflap_ros.messages import RELIABLE_QOS
    from rollflap_ros.msg import RollState, StrokeResult

    ns = ["--ros-args", "-r", f"__ns:={CLOSED_LOOP_NS}", "--params-file", str(params_file)]
    # The sim runs fast (10 kHz physics, its own clock): the fit uses its stamps, which then describe the physics.
    rig = ["-p", "trial_from_rest:=false", "-p", "time_mode:=fast", "-p", "physics_rate:=10000.0",
           *(a for name, value in RIG.items() for a in ("-p", f"{name}:={value}"))]
    processes = [NodeProcess([installed_executable("planner_node"), *ns], out / "closed_loop_planner.log"),
                 NodeProcess([installed_executable("sim_node"), *ns, *rig], out / "closed_loop_sim.log"),
                 NodeProcess([installed_executable("controller_node"), *ns], out / "closed_loop_controller.log")]
    rclpy.init()
    node = rclpy.create_node("rollflap_demo", namespace=CLOSED_LOOP_NS)
    states, ends = [], []
    node.create_subscription(RollState, "roll_state", lambda m: states.append(m), qos_profile_sensor_data)
    node.create_subscription(StrokeResult, "stroke_result", lambda m: ends.append(m), RELIABLE_QOS)
    try:
        deadline = time.monotonic() + 30.0
        while not states and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        fly = subprocess.Popen([sys.executable, "-m", "rollflap_ros", "fly", "--roll-deg", str(GOAL_DEG),
                                "--relative", "--tolerance-deg", str(GOAL_TOLERANCE_DEG), "--namespace",
                                CLOSED_LOOP_NS, "--timeout", "60"], stdout=subprocess.PIPE, text=True)
        while fly.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.05)
        for _ in range(20):  # the states after the result
            rclpy.spin_once(node, timeout_sec=0.05)
        printed = fly.stdout.read()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for process in processes:
            process.stop()
    print(printed.rstrip())
    if len(states) < 2:
        return False, "closed loop: no roll_state"
    stamp = lambda m: m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # noqa: E731
    goal_start = next((stamp(s) for s in states if abs(s.wing_right) > 1e-3 or abs(s.wing_left) > 1e-3),
                      stamp(states[0]))
    before = [s for s in states if stamp(s) < goal_start] or states[:1]
    start_roll, final = before[-1].roll, states[-1]
    target = start_roll + math.radians(GOAL_DEG)
    error_deg = math.degrees(target - final.roll)
    plot_closed_loop(states, ends, goal_start=goal_start, target=target, path=out / "demo_closed_loop.png")
    ok = fly.returncode == 0 and abs(error_deg) <= GOAL_TOLERANCE_DEG
    return ok, (f"closed loop: {GOAL_DEG:+.0f} deg relative on a rig with C* {RIG['c_star']}, I* {RIG['i_star']} "
                f"(controller started at C* 1, I* 0): {len(ends)} strokes, /roll_state error {error_deg:+.3f} deg, "
                f"rate {final.roll_rate:+.4f} rad/s; plot {out / 'demo_closed_loop.png'}")


def plot_closed_loop(states, ends, *, goal_start: float, target: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stamp = lambda m: m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # noqa: E731
    t0 = goal_start - 0.2
    kept = [s for s in states if stamp(s) >= t0]
    t = [stamp(s) - t0 for s in kept]
    fig, (ax_roll, ax_wings) = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
    ax_roll.plot(t, [math.degrees(s.roll) for s in kept], color="k", label="ψ (/roll_state)")
    ax_roll.axhline(math.degrees(target), color="tab:green", linestyle="--", label=f"target ({GOAL_DEG:+.0f}° relative)")
    for n, end in enumerate(ends, start=1):
        when = stamp(end) - t0
        ax_roll.axvline(when, color="tab:gray", alpha=0.4)
        ax_roll.annotate(f"{n}", (when, math.degrees(target)), textcoords="offset points", xytext=(2, 4))
    ax_roll.set_ylabel("roll ψ [deg]")
    ax_roll.legend(loc="lower right")
    ax_roll.grid(True, alpha=0.3)
    ax_wings.plot(t, [math.degrees(s.wing_right) for s in kept], label="right wing")
    ax_wings.plot(t, [math.degrees(s.wing_left) for s in kept], label="left wing")
    ax_wings.set_ylabel("wing angle [deg]")
    ax_wings.set_xlabel("rig time [s] (each stroke: down-stroke, then its planned return; grey: stroke results)")
    ax_wings.legend()
    ax_wings.grid(True, alpha=0.3)
    fig.suptitle("rollflap_ros demo: FlyRoll closed loop beyond one stroke's reach, the model corrected in flight")
    fig.tight_layout()
    write_figure(figure=fig, path=path, overwrite=True, what="the demo's figure")  # replaced on every run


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
    print(f"\nclosed loop in {CLOSED_LOOP_NS}: rollflap fly --roll-deg {GOAL_DEG:g} --relative")
    closed_ok, summary = closed_loop(args.out, params_file)
    print(f"{'PASS' if closed_ok else 'FAIL'}: {summary}")
    return 0 if all_ok and closed_ok else 1


if __name__ == "__main__":
    sys.exit(main())
