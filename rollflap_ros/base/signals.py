"""SIGINT and SIGTERM as a request to stop, for a process's main loop: :class:`StopRequest` and :func:`catch_stop`.

A process that must finish something before it exits (close a recording, remove a pty link) takes the first SIGINT
or SIGTERM as a flag its main loop reads, and ignores every later one (a terminal's Ctrl-C plus the SIGINT
``ros2 launch`` forwards, or a SIGTERM after it), so that nothing interrupts the wind-down. Main thread only (Python
delivers signals there).
"""
from __future__ import annotations

import signal


class StopRequest:
    """Set by a signal handler, read by the main loop: a plain flag, no lock.

    Not a ``threading.Event``: ``Event.set()`` takes the event's lock, and a handler that runs while the main thread
    holds it (inside ``Event.wait()``, between waking up and returning) deadlocks the process for good.

    Attributes
    ----------
    signal_name
        What stopped it first ("SIGINT", "SIGTERM", or the name given to :meth:`set`); "" while not set.
    """

    def __init__(self) -> None:
        self.signal_name = ""

    def set(self, signal_name: str = "stop") -> None:
        """Request the stop, naming why; a later call keeps the first name."""
        self.signal_name = self.signal_name or signal_name

    def is_set(self) -> bool:
        """Whether a stop was requested."""
        return bool(self.signal_name)


def catch_stop(stop: StopRequest) -> StopRequest:
    """Make SIGINT and SIGTERM set ``stop`` (with the signal's name) instead of ending the process; return it.

    The first signal sets it and makes both signals ignored from then on, also while the interpreter finalises.
    """

    def request_stop(signum, frame) -> None:  # noqa: ARG001 - signal handler signature
        stop.set(signal.Signals(signum).name)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    return stop
