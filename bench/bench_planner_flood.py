"""planner_node under floods, over DDS (issue 13 items 5 and 6), with the old command QoS as the baseline of the run.

Prints, for each flood (10,000 commands from 3 publishers as fast as they go; 1,000 commands/s for 5 s) and each
publisher QoS (``messages.COMMAND_QOS``, reliable KEEP_ALL, against the old ``RELIABLE_QOS``, reliable KEEP_LAST 1000),
how many commands were answered, how many DDS reported lost (the planner's /diagnostics), how many are unaccounted
for (must be 0), and the answer rate. Then the round-trip latency of requests at the default stroke duration, one at
a time, with the table builder idle and while it builds tables of new durations (u_star > 0), and their ratio.

Every participant stays on loopback in a domain of this run (``isolate_ros_environment``).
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

from rollflap_ros.harness.isolation import isolate_ros_environment  # noqa: E402
from rollflap_ros.harness.node_process import NodeProcess, installed_executable  # noqa: E402

PLANNER = "rollflap_ros: planner"


class Client:
    """A node with answer and /diagnostics subscriptions, command publishers and a /plan_roll client."""

    def __init__(self, context, planner: NodeProcess) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        from rollflap_ros.messages import ANSWER_QOS, PLAN_SERVICE_QOS
        from rollflap_ros.msg import DownstrokeProfile
        from rollflap_ros.srv import PlanRoll

        self.planner = planner
        self.node = rclpy.create_node("bench_flood_client", context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.answers: dict[int, float] = {}
        self.diag: dict[str, str] = {}
        self.node.create_subscription(DownstrokeProfile, "/downstroke_profile", self._on_answer, ANSWER_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.plan = self.node.create_client(PlanRoll, "/plan_roll", qos_profile=PLAN_SERVICE_QOS)
        if not self.plan.wait_for_service(timeout_sec=60.0):
            raise RuntimeError(f"no planner\n{planner.output()[-2000:]}")

    def _on_answer(self, msg) -> None:
        self.answers.setdefault(msg.command_id, time.perf_counter())

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            if status.name == PLANNER:
                self.diag = {kv.key: kv.value for kv in status.values}

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def publishers(self, qos, n: int):
        from rollflap_ros.msg import RollCommand

        pubs = [self.node.create_publisher(RollCommand, "/roll_command", qos) for _ in range(n)]
        self.spin_until(lambda: all(p.get_subscription_count() for p in pubs), 30.0)
        self.spin_until(lambda: False, 0.5)
        return pubs

    def count(self, key: str) -> int:
        return int(self.diag.get(key, 0))

    def destroy(self) -> None:
        self.node.destroy_node()


def flood(client: Client, qos, *, n: int, period: float, first: int) -> dict:
    """Publish ``n`` commands round robin over 3 publishers, one per ``period`` s (0: as fast as they go)."""
    from rollflap_ros.msg import RollCommand

    pubs = client.publishers(qos, 3)
    received0, lost0 = client.count("commands_received"), client.count("commands_lost")
    start = time.perf_counter()
    for k in range(n):
        pubs[k % 3].publish(RollCommand(id=first + k, roll_angle=0.1))
        while period and time.perf_counter() < start + (k + 1) * period:
            client.executor.spin_once(timeout_sec=0)
        if not period and k % 100 == 0:
            client.executor.spin_once(timeout_sec=0)
    sent_s = time.perf_counter() - start
    ids = range(first, first + n)
    def settled() -> bool:
        received = client.count("commands_received") - received0
        return (received + client.count("commands_lost") - lost0 >= n
                and sum(i in client.answers for i in ids) >= received)
    client.spin_until(settled, 300.0)
    answered = [client.answers[i] for i in ids if i in client.answers]
    lost = client.count("commands_lost") - lost0
    for p in pubs:
        client.node.destroy_publisher(p)
    last = max(answered) - start if answered else math.nan
    return {"sent": n, "sent_s": sent_s, "answered": len(answered), "lost": lost,
            "unaccounted": n - len(answered) - lost, "last_answer_s": last,
            "rate": len(answered) / last if answered else 0.0}


def round_trips(client: Client, publisher, *, n: int, first: int, feed=None) -> np.ndarray:
    """Latency [ms] of ``n`` commands at the default duration, one at a time; ``feed()`` is called between them."""
    from rollflap_ros.msg import RollCommand

    out = np.empty(n)
    for k in range(n):
        if feed is not None:
            feed()
        rid = first + k
        t0 = time.perf_counter()
        publisher.publish(RollCommand(id=rid, roll_angle=0.1 + 1e-4 * k))
        client.spin_until(lambda: rid in client.answers, 10.0)
        out[k] = (client.answers[rid] - t0) * 1e3
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--burst", type=int, default=10_000, help="commands of the unpaced flood")
    parser.add_argument("--paced-seconds", type=float, default=5.0, help="seconds of the 1 kHz flood")
    parser.add_argument("--latency", type=int, default=300, help="round trips per latency case")
    parser.add_argument("--no-floods", action="store_true", help="only the latency part")
    args = parser.parse_args(argv)
    isolate_ros_environment()
    import rclpy

    from rollflap_ros.messages import COMMAND_QOS, RELIABLE_QOS

    log_dir = Path(tempfile.mkdtemp(prefix="rollflap_bench_planner_flood-"))
    context = rclpy.context.Context()
    rclpy.init(context=context)
    started = time.perf_counter()
    rows = []
    try:
        for label, qos in (() if args.no_floods else (("COMMAND_QOS (KEEP_ALL)", COMMAND_QOS),
                                                      ("old RELIABLE_QOS (KEEP_LAST 1000)", RELIABLE_QOS))):
            for name, n, period in (("10k unpaced, 3 publishers", args.burst, 0.0),
                                    ("1 kHz paced, 3 publishers", int(args.paced_seconds * 1000), 1e-3)):
                planner = NodeProcess([installed_executable("planner_node")], log_dir / f"planner-{len(rows)}.log")
                client = Client(context, planner)
                try:
                    rows.append((name, label, flood(client, qos, n=n, period=period, first=1_000_000)))
                finally:
                    client.destroy()
                    planner.stop()

        planner = NodeProcess([installed_executable("planner_node"), "--ros-args", "-p", "u_star:=1.5"],
                              log_dir / "planner-builds.log")
        client = Client(context, planner)
        try:
            (pub,) = client.publishers(COMMAND_QOS, 1)
            idle = round_trips(client, pub, n=args.latency, first=2_000_000)
            durations = iter(0.2 + 0.001 * k for k in range(100_000))
            from rollflap_ros.msg import RollCommand

            def keep_builder_busy():
                # A new duration every time: the queue stays full, the worker never idles.
                pub.publish(RollCommand(id=3_500_000, roll_angle=0.1, stroke_duration=next(durations)))
            busy = round_trips(client, pub, n=args.latency, first=3_000_000, feed=keep_builder_busy)
            client.spin_until(lambda: False, 1.5)
            built = client.count("tables_built")
        finally:
            client.destroy()
            planner.stop()
    finally:
        rclpy.shutdown(context=context)

    print(f"{'flood':<28}{'publisher QoS':<36}{'sent':>7}{'answered':>10}{'lost':>7}{'unacc.':>8}"
          f"{'send s':>8}{'last s':>8}{'ans/s':>8}")
    for name, label, r in rows:
        print(f"{name:<28}{label:<36}{r['sent']:>7}{r['answered']:>10}{r['lost']:>7}{r['unaccounted']:>8}"
              f"{r['sent_s']:>8.2f}{r['last_answer_s']:>8.2f}{r['rate']:>8.0f}")
    print("lost = reported by DDS to the planner (/diagnostics commands_lost); unaccounted = sent - answered - lost")
    p = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    print(f"\nround trip at the default t_f, u_star 1.5, one at a time ({args.latency} each):")
    print(f"  builder idle : p50 {p(idle, 50):7.2f} ms  p99 {p(idle, 99):7.2f} ms  max {idle.max():7.2f} ms")
    print(f"  builder busy : p50 {p(busy, 50):7.2f} ms  p99 {p(busy, 99):7.2f} ms  max {busy.max():7.2f} ms"
          f"  ({built} tables built meanwhile)")
    print(f"  ratio busy/idle: p50 {p(busy, 50) / p(idle, 50):.1f}, p99 {p(busy, 99) / p(idle, 99):.1f} "
          f"(the worker thread shares the GIL; no answer waits for a build)")
    print(f"(total {time.perf_counter() - started:.0f} s; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} "
          f"CPUs; child logs in {log_dir})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
