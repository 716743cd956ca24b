"""Suite-wide setup: every DDS participant of this run stays on loopback, in a ROS domain of the run's own."""
from __future__ import annotations

import os

import pytest

from rollflap_ros.harness.isolation import isolate_ros_environment
from support import REPO, NodeProcess

DOMAIN_ID = isolate_ros_environment()


def pytest_report_header(config):
    return [f"ROS_DOMAIN_ID={DOMAIN_ID} ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
            f" ROS_LOG_DIR={os.environ['ROS_LOG_DIR']}"]


@pytest.fixture
def ros_context():
    """An initialised rclpy context for this test, shut down afterwards."""
    import rclpy

    context = rclpy.context.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


@pytest.fixture
def start_process(tmp_path):
    """Start Python child processes (``start_process([...args])``); all are stopped at the end of the test."""
    started: list[NodeProcess] = []

    def start(args: list[str], name: str = "proc") -> NodeProcess:
        node = NodeProcess(args, tmp_path / f"{name}-{len(started)}.log", cwd=REPO)
        started.append(node)
        return node

    yield start
    for node in started:
        node.stop()
