"""Planner latency end to end over DDS between two processes, next to the in-process planner and a plain DDS floor.

Prints one table (issue 4, "Speed", the DDS part), all measured in this run, one request at a time:

- in process: ``RollPlanner.plan`` alone (``bench_planner.run_inprocess``), and plan + ``profile_msg`` (the message
  the node builds, with its JointTrajectory sampled at the default 1 kHz);
- end to end: ``planner_node`` as a child process with its default parameters; this client publishes a RollCommand
  and times until the DownstrokeProfile with that id arrives (>= 500 random reachable requests);
- floors: a small std_msgs/UInt64 round trip to an echo child process, and the same ping answered by the echo with a
  prebuilt DownstrokeProfile of the planner's size (DDS and (de)serialisation of the answer, no planning).

Goal: end-to-end p99 <= 5 ms. Every participant stays on loopback in a domain of this run
(``isolate_ros_environment``). ``python bench/bench_planner_dds.py --echo`` is the echo child.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from rollflap_ros.harness.isolation import isolate_ros_environment  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, installed_executable  # noqa: E402

GOAL_P99_MS = 5.0
WARMUP = 20


def _default_planner():
    from rollflap_ros.planner_node import PLANNER_PARAMS, planner_from

    values = {spec.name: spec.default for spec in PLANNER_PARAMS}
    return planner_from(values), values


def _qos():
    from rollflap_ros.messages import COMMAND_QOS

    return COMMAND_QOS  # the planner's command/profile QoS: reliable KEEP_ALL (ANSWER_QOS is the same profile)


def _prebuilt_profile():
    from rollflap_ros.messages import profile_msg

    planner, values = _default_planner()
    plan = planner.plan(roll=math.radians(20.0), stroke_duration=values["stroke_duration"])
    return profile_msg(plan, command_id=0, trajectory_rate=values["trajectory_rate"])


def echo_main() -> int:
    """Child: answers /bench_ping (UInt64) with /bench_pong, and /bench_ping_profile with a prebuilt profile."""
    import rclpy
    from std_msgs.msg import UInt64

    from rollflap_ros.msg import DownstrokeProfile
    from rollflap_ros.node_main import spin_node

    def make_echo():
        node = rclpy.create_node("bench_echo")
        qos = _qos()
        pong = node.create_publisher(UInt64, "/bench_pong", qos)
        pong_profile = node.create_publisher(DownstrokeProfile, "/bench_pong_profile", qos)
        profile = _prebuilt_profile()

        def on_profile_ping(msg: UInt64) -> None:
            profile.command_id = msg.data
            pong_profile.publish(profile)

        node.create_subscription(UInt64, "/bench_ping", lambda m: pong.publish(m), qos)
        node.create_subscription(UInt64, "/bench_ping_profile", on_profile_ping, qos)
        return node

    return spin_node(make_echo, argv=[])


class RoundTrips:
    """Publish one request, spin until its answer (matched by id) arrives, repeat; latencies in ms."""

    def __init__(self, node, executor, *, request_type, request_topic, answer_type, answer_topic, answer_id) -> None:
        self._executor = executor
        self._pub = node.create_publisher(request_type, request_topic, _qos())
        self._answers: dict[int, float] = {}
        self._answer_id = answer_id
        node.create_subscription(answer_type, answer_topic, self._on_answer, _qos())
        self._node, self._answer_topic = node, answer_topic

    def _on_answer(self, msg) -> None:
        self._answers.setdefault(self._answer_id(msg), time.perf_counter())

    def wait_for_peer(self, timeout: float, log: NodeProcess) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not (self._pub.get_subscription_count() > 0
                                                    and self._node.count_publishers(self._answer_topic) > 0):
            self._executor.spin_once(timeout_sec=0.02)
        if self._pub.get_subscription_count() == 0:
            raise RuntimeError(f"no subscriber on {self._pub.topic_name}\n{log.output()[-2000:]}")
        end = time.monotonic() + 0.3  # let the reliable endpoints match both ways
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=0.02)

    def run(self, requests: list, ids: list[int], timeout: float = 5.0) -> np.ndarray:
        latency = np.empty(len(requests))
        for k, (request, rid) in enumerate(zip(requests, ids)):
            t0 = time.perf_counter()
            self._pub.publish(request)
            deadline = time.monotonic() + timeout
            while rid not in self._answers:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"request {rid} got no answer within {timeout} s")
                self._executor.spin_once(timeout_sec=timeout)
            latency[k] = (self._answers[rid] - t0) * 1e3
        return latency


def _row(name: str, ms: np.ndarray, note: str = "") -> str:
    p50, p99 = np.percentile(ms, [50, 99])
    return f"{name:<54}{ms.size:>6}{p50:>9.3f}{p99:>9.3f}{ms.max():>9.3f}  {note}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--requests", type=int, default=1000, help="random reachable requests (>= 500)")
    parser.add_argument("--pings", type=int, default=1000)
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    isolate_ros_environment()
    if args.echo:
        return echo_main()
    started = time.perf_counter()

    import rclpy
    from std_msgs.msg import UInt64

    from bench_planner import run_inprocess
    from rollflap_ros.messages import profile_msg
    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.msg import DownstrokeProfile, RollCommand

    planner, values = _default_planner()
    duration = values["stroke_duration"]
    low, high = planner.reachable_range(stroke_duration=duration)
    rolls = np.random.default_rng(7).uniform(low, high, args.requests + WARMUP)

    # In process, same model and limits as the node's defaults.
    inproc = run_inprocess(params=ModelParams(c_star=values["c_star"], i_star=values["i_star"],
                                              u_star=values["u_star"]), profile=values["profile"],
                           stroke_duration=duration, n_requests=args.requests, n_baseline=0)
    with_msg = np.empty(args.requests)
    for k, roll in enumerate(rolls[WARMUP:]):
        t0 = time.perf_counter()
        plan = planner.plan(roll=float(roll), stroke_duration=duration)
        profile_msg(plan, command_id=k, trajectory_rate=values["trajectory_rate"])
        with_msg[k] = (time.perf_counter() - t0) * 1e3
    points = len(_prebuilt_profile().trajectory.points)

    log_dir = Path(tempfile.mkdtemp(prefix="rollflap_bench_planner_dds-"))
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_planner_client", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    planner_exe = installed_executable("planner_node")
    planner_proc = NodeProcess([planner_exe], log_dir / "planner.log")
    echo = NodeProcess([str(Path(__file__).resolve()), "--echo"], log_dir / "echo.log")
    try:
        planned = RoundTrips(node, executor, request_type=RollCommand, request_topic="/roll_command",
                             answer_type=DownstrokeProfile, answer_topic="/downstroke_profile",
                             answer_id=lambda m: m.command_id)
        small = RoundTrips(node, executor, request_type=UInt64, request_topic="/bench_ping", answer_type=UInt64,
                           answer_topic="/bench_pong", answer_id=lambda m: m.data)
        sized = RoundTrips(node, executor, request_type=UInt64, request_topic="/bench_ping_profile",
                           answer_type=DownstrokeProfile, answer_topic="/bench_pong_profile",
                           answer_id=lambda m: m.command_id)
        planned.wait_for_peer(30.0, planner_proc)
        small.wait_for_peer(30.0, echo)
        sized.wait_for_peer(30.0, echo)

        base_id = int(time.time()) % 1_000_000 * 10_000
        commands, ids = [], []
        for k, roll in enumerate(rolls):
            ids.append(base_id + k)
            command = RollCommand(id=ids[-1], roll_angle=float(roll), stroke_duration=0.0)
            commands.append(command)
        e2e = planned.run(commands, ids)[WARMUP:]
        planner_proc.stop()
        gone = time.monotonic() + 5.0
        while time.monotonic() < gone and node.count_publishers("/downstroke_profile") > 0:
            executor.spin_once(timeout_sec=0.02)
        # The same requests to a planner that samples its JointTrajectory at 100 Hz (11 points instead of 101).
        planner_proc = NodeProcess([planner_exe, "--ros-args", "-p", "trajectory_rate:=100.0"], log_dir / "planner-100hz.log")
        planned.wait_for_peer(30.0, planner_proc)
        for command in commands:
            command.id += 5000
        e2e_coarse = planned.run(commands, [i + 5000 for i in ids])[WARMUP:]
        n_ping = args.pings + WARMUP
        floor = small.run([UInt64(data=base_id + k) for k in range(n_ping)], [base_id + k for k in range(n_ping)])
        floor_sized = sized.run([UInt64(data=base_id + k) for k in range(n_ping)],
                                [base_id + k for k in range(n_ping)])
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        planner_proc.stop()
        echo.stop()
    floor, floor_sized = floor[WARMUP:], floor_sized[WARMUP:]

    print(f"planner over DDS: {values['profile']} C*={values['c_star']} I*={values['i_star']} U={values['u_star']}, "
          f"t_f={duration} s, reachable [{math.degrees(low):.1f}, {math.degrees(high):.1f}] deg; one request at a "
          f"time; goal end-to-end p99 <= {GOAL_P99_MS} ms")
    print(f"{'what':<54}{'n':>6}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    print(f"{'in process: RollPlanner.plan (run_inprocess)':<54}{inproc['n_requests']:>6}{inproc['p50_ms']:>9.3f}"
          f"{inproc['p99_ms']:>9.3f}{inproc['max_ms']:>9.3f}  construction {inproc['construct_s']:.2f} s")
    print(_row("in process: plan + profile_msg (what the node builds)", with_msg, f"{points} trajectory points"))
    print(_row("end to end: RollCommand -> DownstrokeProfile", e2e,
               f"{'meets' if np.percentile(e2e, 99) <= GOAL_P99_MS else 'misses'} the {GOAL_P99_MS} ms goal"))
    print(_row("end to end, planner with trajectory_rate:=100 (11 pts)", e2e_coarse,
               f"{'meets' if np.percentile(e2e_coarse, 99) <= GOAL_P99_MS else 'misses'} the goal; "
               "not the default"))
    print(_row("floor: std_msgs/UInt64 round trip", floor))
    print(_row("floor: UInt64 ping -> prebuilt DownstrokeProfile", floor_sized, "DDS + the answer's size, no planning"))
    p99 = lambda a: float(np.percentile(a, 99))  # noqa: E731
    print(f"ratios of p99: end to end / small floor {p99(e2e) / p99(floor):.1f}, "
          f"end to end / sized floor {p99(e2e) / p99(floor_sized):.1f}; end to end p50 minus sized floor p50 "
          f"{np.median(e2e) - np.median(floor_sized):.3f} ms vs in-process plan + msg p50 {np.median(with_msg):.3f} ms")
    print(f"(total {time.perf_counter() - started:.0f} s; load average {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} CPUs; child logs in {log_dir})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
