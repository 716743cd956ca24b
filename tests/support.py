"""Helpers for tests that run ROS 2 nodes: child processes and spinning until something happens."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from rollflap_ros.harness.node_process import NodeProcess, installed_executable  # noqa: F401 - re-exported

REPO = Path(__file__).resolve().parents[1]


def spin_until(node, predicate, *, timeout: float, executor=None) -> bool:
    """Spin ``node`` until ``predicate()`` is true or ``timeout`` [s] passes; return whether it became true."""
    import rclpy

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if executor is not None:
            executor.spin_once(timeout_sec=0.02)
        else:
            rclpy.spin_once(node, timeout_sec=0.02)
    return predicate()


def wait_for_match(spinner: Any, *publishers: Any, timeout: float, count: int = 1,
                   subscriber: str | None = None) -> bool:
    """Spin until each of ``publishers`` has matched its topic's subscriptions; return whether they did in time.

    A reliable volatile message published before its publisher matched a subscription is never delivered to that
    subscription, and discovery takes a while on a busy machine: a test publishes to a node only once this is true
    (no sleep makes it so). Matched means: at least ``count`` subscriptions, and at least as many as the ROS graph
    shows on the topic (so one that was discovered but not matched yet is waited for), among them one of the node
    ``subscriber`` if given.

    Parameters
    ----------
    spinner
        What to spin: an rclpy ``Node`` (spun by its executor if it was added to one), or an object with ``node``
        and ``executor`` attributes (:class:`hil.driver_client.DriverClient`, :class:`faults.support_faults.Peer`,
        :class:`hil.support_hil.Wait`, a :func:`planner_client`). Its node's graph is asked about every topic.
    *publishers
        rclpy ``Publisher`` objects of nodes in the spinner's context.
    timeout
        Longest wait for all of them, s.
    count
        Fewest subscriptions each must match (a test's own subscription on the topic counts too).
    subscriber
        Fully qualified name of a node (e.g. ``"/driver"``) whose subscription must be on each topic.

    Returns
    -------
    bool
        Whether every publisher matched within ``timeout``.
    """
    node = getattr(spinner, "node", spinner)
    executor = getattr(spinner, "executor", None)

    def matched(publisher) -> bool:
        infos = node.get_subscriptions_info_by_topic(publisher.topic_name)
        names = {f"{info.node_namespace.rstrip('/')}/{info.node_name}" for info in infos}
        return (publisher.get_subscription_count() >= max(count, len(infos))
                and (subscriber is None or subscriber in names))

    return spin_until(node, lambda: all(matched(p) for p in publishers), timeout=timeout, executor=executor)


class Collector:
    """A subscription callback that keeps every message it gets."""

    def __init__(self) -> None:
        self.messages: list = []

    def __call__(self, msg) -> None:
        self.messages.append(msg)

    def __len__(self) -> int:
        return len(self.messages)


def planner_client(ros_context, planner, *, namespace: str = ""):
    """A test client (node, executor, profile collector, command publisher, plan_roll client, ``call``) for the running
    planner process ``planner`` whose topics and service sit under ``namespace``."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rollflap_ros.msg import DownstrokeProfile, RollCommand
    from rollflap_ros.srv import PlanRoll

    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)  # deep enough for a test's burst
    node = rclpy.create_node("planner_test_client", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    profiles = Collector()
    node.create_subscription(DownstrokeProfile, f"{namespace}/downstroke_profile", profiles, qos)
    commands = node.create_publisher(RollCommand, f"{namespace}/roll_command", qos)
    plan = node.create_client(PlanRoll, f"{namespace}/plan_roll")
    assert plan.wait_for_service(timeout_sec=20.0), planner.output()
    assert wait_for_match(node, commands, timeout=10.0), planner.output()

    class Client:
        pass

    c = Client()
    c.node, c.executor, c.profiles, c.commands, c.plan, c.process = node, executor, profiles, commands, plan, planner

    def call(service_client, request):
        future = service_client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), planner.output()
        return future.result()

    c.call = call
    return c


def answers_for(client, ids, timeout: float = 10.0) -> dict:
    """Spin a :func:`planner_client` until the planner answered every id in ``ids``; its answers by command id."""
    ok = spin_until(client.node, lambda: {m.command_id for m in client.profiles.messages} >= set(ids),
                    timeout=timeout, executor=client.executor)
    assert ok, client.process.output()
    return {m.command_id: m for m in client.profiles.messages}
