"""The one ``main()`` of every node executable: init, spin until Ctrl-C, SIGTERM or shutdown, wind down, clean up.

A node that must do something before it goes (the driver parks the wings) defines ``begin_exit()``: it is called
once, when the first SIGINT or SIGTERM arrives, and returns a predicate that is true once the node may be destroyed.
The executor keeps spinning (timers, topics) until then, for at most :data:`EXIT_GRACE` seconds.

Signals are handled here, not by rclpy: one or more SIGINT/SIGTERM (``ros2 launch`` forwards a second SIGINT while a
node cleans up) only ask for the exit, so the process always ends with status 0 and no traceback.
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Callable

import rclpy
import rclpy.logging
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

# Longest wind-down after the first signal [s]: a node whose begin_exit() predicate is not true by then is destroyed.
EXIT_GRACE = 5.0
# Longest a spin waits for work [s]: how soon a signal is noticed.
_SPIN_SLICE = 0.05


def spin_node(make_node: Callable[[], Node], argv: list[str] | None = None, *,
              executor: Callable[[], Executor] = SingleThreadedExecutor) -> int:
    """Run the node ``make_node()`` builds until it is interrupted; return the process exit status.

    ``executor()`` builds the executor that spins it (a MultiThreadedExecutor for a node whose callbacks wait for
    others, e.g. an action's execute callback that awaits service answers).

    Returns 0 after SIGINT, SIGTERM or an rclpy shutdown; 2 when the node refuses its start-up parameters
    (ValueError), with the reason logged instead of a traceback.
    """
    exit_requested = threading.Event()

    def request_exit(signum, frame) -> None:  # noqa: ARG001 - signal handler signature
        exit_requested.set()
        # Later signals are ignored, also while the interpreter finalises (which puts a Python handler back to
        # the default action, so a second Ctrl-C there would kill the process with -2; SIG_IGN it keeps).
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_exit)
    try:
        rclpy.init(args=argv if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = make_node()
        except ValueError as error:
            rclpy.logging.get_logger("rollflap_ros").fatal(f"invalid start-up parameters: {error}")
            return 2
        spinner = executor()
        spinner.add_node(node)
        try:
            _spin(spinner, until=exit_requested.is_set)
            if exit_requested.is_set() and hasattr(node, "begin_exit"):
                done = node.begin_exit()
                deadline = time.monotonic() + EXIT_GRACE
                _spin(spinner, until=lambda: done() or time.monotonic() > deadline)
        finally:
            spinner.remove_node(node)
            node.destroy_node()
        return 0
    finally:
        rclpy.try_shutdown()


def _spin(executor: Executor, *, until: Callable[[], bool]) -> None:
    """Spin ``executor`` until ``until()`` is true or the context is shut down."""
    try:
        while rclpy.ok() and not until():
            executor.spin_once(timeout_sec=_SPIN_SLICE)
    except ExternalShutdownException:
        pass
