"""planner_node under load, over real DDS (issue 13 items 5 and 6): floods are answered or their losses counted on
/diagnostics, a slow consumer gets every answer, and table builds never hold up answers for built settings.

Assertions are on counts and on order, never on rates or wall-clock times (rates: bench/bench_planner_flood.py).
Run as a script (``--slow-consumer``) this file is the slow consumer child of one test.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

pytestmark = pytest.mark.ros

PLANNER = "rollflap_ros: planner"
# Floods count answers, not trajectory points: 11 points per answer instead of 51 keep the planner's work per answer
# (mostly building the JointTrajectory) and so the tests short.
LIGHT = "trajectory_rate:=100.0"


def _rss_mb(pid: int) -> float:
    """Resident memory of a process [MB] (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for {pid}")


class _Diagnostics:
    """Keeps the planner's latest /diagnostics status: level, message and values by key."""

    def __init__(self) -> None:
        self.level, self.message, self.values, self.count = None, "", {}, 0

    def __call__(self, msg) -> None:
        for status in msg.status:
            if status.name == PLANNER:
                self.level, self.message = status.level, status.message
                self.values = {kv.key: kv.value for kv in status.values}
                self.count += 1

    def get(self, key: str) -> int:
        return int(self.values.get(key, -1))


@pytest.fixture
def rig(ros_context, start_process):
    """Start a planner with extra ``--ros-args`` and a client node: ``rig.start(*args)``."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from rollflap_ros.messages import ANSWER_QOS, PLAN_SERVICE_QOS
    from rollflap_ros.msg import DownstrokeProfile
    from rollflap_ros.srv import PlanRoll
    from support import Collector, installed_executable, spin_until, wait_for_match

    class Rig:
        def start(self, *params: str):
            args = [installed_executable("planner_node"), "--ros-args", "-p", "stroke_duration:=0.1"]
            for p in params:
                args += ["-p", p]
            self.process = start_process(args, name="planner")
            self.node = rclpy.create_node("planner_load_client", context=ros_context)
            self.executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
            self.executor.add_node(self.node)
            self.answers = Collector()
            self.node.create_subscription(DownstrokeProfile, "/downstroke_profile", self.answers, ANSWER_QOS)
            self.diagnostics = _Diagnostics()
            self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics, 10)
            # KEEP_ALL requests and replies: a burst of calls from one client is queued, not overwritten.
            self.plan = self.node.create_client(PlanRoll, "/plan_roll", qos_profile=PLAN_SERVICE_QOS)
            assert self.plan.wait_for_service(timeout_sec=60.0), self.process.output()
            return self

        def publishers(self, qos, n: int = 1):
            from rollflap_ros.msg import RollCommand

            pubs = [self.node.create_publisher(RollCommand, "/roll_command", qos) for _ in range(n)]
            assert wait_for_match(self, *pubs, subscriber="/planner", timeout=20.0), self.process.output()
            return pubs

        def spin_until(self, predicate, timeout: float) -> bool:
            return spin_until(self.node, predicate, timeout=timeout, executor=self.executor)

        def answered(self) -> dict:
            return {m.command_id: m for m in self.answers.messages}

        def settle_diagnostics(self, predicate, timeout: float = 30.0) -> bool:
            """Spin until a /diagnostics status of the planner satisfies ``predicate(diagnostics)``."""
            return self.spin_until(lambda: self.diagnostics.count and predicate(self.diagnostics), timeout)

    r = Rig()
    yield r
    if hasattr(r, "node"):
        r.node.destroy_node()


def _paced(rig, publishers, commands, period: float = 1e-3) -> None:
    """Publish ``commands`` round robin over ``publishers``, one per ``period`` [s] (a pacing loop, not asserted)."""
    start = time.perf_counter()
    for k, command in enumerate(commands):
        publishers[k % len(publishers)].publish(command)
        while time.perf_counter() < start + (k + 1) * period:
            rig.executor.spin_once(timeout_sec=0)


def test_5000_commands_at_1khz_from_3_publishers_are_all_answered_and_a_slow_consumer_misses_none(rig, start_process,
                                                                                                   tmp_path):
    from rollflap_ros.messages import COMMAND_QOS
    from rollflap_ros.msg import RollCommand

    rig.start(LIGHT)
    received = tmp_path / "slow_consumer_ids.txt"
    # It sleeps 3 s at its first answer and then takes 1 ms per answer: always behind, by a few thousand.
    consumer = start_process([__file__, "--slow-consumer", str(received), "3.0", "0.001"], name="slow_consumer")
    assert rig.spin_until(lambda: rig.node.count_subscribers("/downstroke_profile") >= 2
                          and received.exists(), 30.0), consumer.output()
    publishers = rig.publishers(COMMAND_QOS, n=3)
    n, first = 5000, 100_000

    def consumer_ids():
        return {int(line) for line in received.read_text().split("\n")[:-1]}  # whole lines only
    # Warm up until the consumer has an answer: the planner's writer has matched it (answers are VOLATILE: a reader
    # the writer has not matched yet would miss the first ones, which is not what this test is about).
    warm = []
    while not consumer_ids() and len(warm) < 600:
        warm.append(RollCommand(id=first - 1 - len(warm), roll_angle=0.1))
        publishers[0].publish(warm[-1])
        rig.spin_until(lambda: False, 0.05)
    assert consumer_ids(), consumer.output()
    assert rig.spin_until(lambda: len(rig.answers) >= len(warm), 30.0), rig.process.output()
    rss_before = _rss_mb(rig.process.proc.pid)

    commands = [RollCommand(id=first + k, roll_angle=math.radians(-30.0 + 60.0 * k / n)) for k in range(n)]
    _paced(rig, publishers, commands)
    ids = set(range(first, first + n))
    assert rig.spin_until(lambda: ids <= set(rig.answered()), 120.0), \
        (len(ids - set(rig.answered())), str(rig.diagnostics.values), rig.process.output()[-3000:])
    rss_after = _rss_mb(rig.process.proc.pid)
    answers = [m for m in rig.answers.messages if m.command_id >= first]
    assert len(answers) == n  # exactly one answer each
    assert all(m.feasible for m in answers)

    # The slow consumer gets every one of them too, late.
    deadline = time.monotonic() + 120.0
    while not ids <= consumer_ids() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ids <= consumer_ids(), (len(ids - consumer_ids()), consumer.output()[-2000:])

    total = n + len(warm)
    assert rig.settle_diagnostics(lambda d: d.get("commands_received") == total), rig.diagnostics.values
    d = rig.diagnostics
    assert (d.get("commands_answered"), d.get("commands_lost"), d.get("answers_not_published"),
            d.get("internal_errors")) == (total, 0, 0, 0), d.values
    assert d.level == DiagnosticStatus.OK and d.message == "ok"
    # Memory stays bounded: the flood left no more than the DDS histories' worth behind (measured: ~10 MB).
    assert rss_after - rss_before < 150.0, (rss_before, rss_after)


def test_commands_a_keep_last_publisher_overwrites_are_counted_as_lost_and_the_rest_answered(rig):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rollflap_ros.msg import RollCommand

    rig.start(LIGHT)
    # A careless publisher: KEEP_LAST 10, as fast as it can, more than the planner's reader holds (about 5000).
    (publisher,) = rig.publishers(QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    n, first = 12_000, 200_000
    for k in range(n):
        publisher.publish(RollCommand(id=first + k, roll_angle=0.1))
        if k % 200 == 0:
            rig.executor.spin_once(timeout_sec=0)
    # Every command is either answered or counted lost by DDS, and /diagnostics says so.
    assert rig.settle_diagnostics(lambda d: d.get("commands_received") + d.get("commands_lost") == n, 60.0), \
        (rig.diagnostics.values, rig.process.output()[-2000:])
    d = rig.diagnostics
    assert d.get("commands_lost") > 0
    assert rig.spin_until(lambda: len(rig.answers) >= d.get("commands_received"), 30.0)
    rig.spin_until(lambda: False, 0.5)  # catch duplicates
    ids = [m.command_id for m in rig.answers.messages]
    assert len(ids) == len(set(ids)) == d.get("commands_received") == d.get("commands_answered")
    assert set(ids) <= set(range(first, first + n))
    assert d.level == DiagnosticStatus.WARN and "commands lost" in d.message, (d.level, d.message)


def test_answers_for_built_durations_never_wait_behind_table_builds(rig):
    from rollflap_ros.messages import COMMAND_QOS, PLAN_SERVICE_QOS
    from rollflap_ros.msg import RollCommand
    from rollflap_ros.srv import PlanRoll

    rig.start("u_star:=1.5")  # every stroke duration has its own U, so its own table (seconds to build)
    (publisher,) = rig.publishers(COMMAND_QOS)
    other = rig.node.create_client(PlanRoll, "/plan_roll", qos_profile=PLAN_SERVICE_QOS)
    assert other.wait_for_service(timeout_sec=10.0)
    new, default = {}, {}
    calls = []
    for k in range(50):  # 50 new durations on the topic and 50 on the service, each next to a default request
        new[10_000 + k] = 0.2 + 0.004 * k
        publisher.publish(RollCommand(id=10_000 + k, roll_angle=0.1, stroke_duration=new[10_000 + k]))
        default[20_000 + k] = 0.0
        publisher.publish(RollCommand(id=20_000 + k, roll_angle=0.1 + 0.002 * k))
        calls.append(("new", rig.plan.call_async(PlanRoll.Request(command=RollCommand(
            id=30_000 + k, roll_angle=-0.1, stroke_duration=0.5 + 0.004 * k)))))
        calls.append(("default", other.call_async(PlanRoll.Request(command=RollCommand(id=40_000 + k,
                                                                                       roll_angle=-0.1)))))
    everything = set(new) | set(default)
    assert rig.spin_until(lambda: everything <= set(rig.answered()) and all(f.done() for _, f in calls), 60.0), \
        (len(everything - set(rig.answered())), sum(not f.done() for _, f in calls), rig.process.output()[-3000:])
    # Ordering: the last builds queued are still waiting now that all 200 answers are in.
    answers = rig.answered()
    service = {kind: [f.result().profile for k, f in calls if k == kind] for kind in ("new", "default")}
    # Queued builds, asked for on the topic or the service: which of the two filled the bounded queue first is the
    # executor's order (a loaded run answered every topic request "queue full", the service's having come first).
    queued = [a for a in [*(answers[i] for i in new), *service["new"]] if "being built" in a.reason]
    assert queued, [a.reason for a in [*(answers[i] for i in new), *service["new"]]][:5]
    last = max(queued, key=lambda a: int(a.reason.split("(")[1].split()[0]))
    still = rig.plan.call_async(PlanRoll.Request(command=RollCommand(id=1, roll_angle=0.1,
                                                                     stroke_duration=last.stroke_duration)))
    assert rig.spin_until(still.done, 10.0)
    assert "being built" in still.result().profile.reason, still.result().profile.reason

    for answer in [*(answers[i] for i in default), *service["default"]]:
        assert answer.feasible, answer.reason
    for answer in [*(answers[i] for i in new), *service["new"]]:
        assert not answer.feasible and len(answer.trajectory.points) == 0
        assert ("being built" in answer.reason or answer.reason.startswith("table build queue full")) \
            and "retry" in answer.reason, answer.reason
    assert any(a.reason.startswith("table build queue full") for a in service["new"])  # the queue is bounded

    # The builds happen in the background: a retry of a queued duration is planned once its table is there.
    def planned():
        future = rig.plan.call_async(PlanRoll.Request(command=RollCommand(id=2, roll_angle=0.1,
                                                                          stroke_duration=queued[0].stroke_duration)))
        rig.spin_until(future.done, 10.0)
        return future.done() and future.result().profile.feasible
    deadline = time.monotonic() + 120.0
    while not planned() and time.monotonic() < deadline:
        rig.spin_until(lambda: False, 0.5)
    assert planned(), rig.process.output()[-2000:]
    assert rig.settle_diagnostics(lambda d: d.get("tables_built") >= 2 and d.get("table_builds_refused") > 0)
    assert rig.diagnostics.get("internal_errors") == 0


def slow_consumer_main(argv: list[str]) -> int:
    """Child: subscribe to /downstroke_profile (KEEP_ALL) and append each answer's id to a file; after the first
    answer stall ``stall`` s (so that a backlog builds up whatever the machine's speed), then take ``delay`` s per
    answer."""
    import rclpy

    from rollflap_ros.messages import ANSWER_QOS
    from rollflap_ros.msg import DownstrokeProfile

    out, stall, delay = Path(argv[0]), float(argv[1]), float(argv[2])
    rclpy.init()
    node = rclpy.create_node("slow_consumer")
    stalled = []
    with open(out, "a") as sink:
        def on_answer(msg) -> None:
            sink.write(f"{msg.command_id}\n")
            sink.flush()
            if not stalled:
                stalled.append(True)
                time.sleep(stall)
            time.sleep(delay)

        node.create_subscription(DownstrokeProfile, "/downstroke_profile", on_answer, ANSWER_QOS)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
            pass
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--slow-consumer"]:
        sys.exit(slow_consumer_main(sys.argv[2:]))
