"""An emulated device served from a child process and controlled over a pipe (the fault suite's and the HIL tests').

Why a process of its own: a device loop (1 ms ticks, the rig's physics) must not share the test process's GIL with
rclpy, or a busy test makes the emulated device late, and a late device trips its own watchdog: a fault the test did
not inject. ``serve(conn, *args)`` runs in the child: it first sends ``("ready", pty_path)``, then answers each
``(command, args)`` it receives (an exception object is raised here) and returns on ``"stop"``.
"""
from __future__ import annotations

import multiprocessing
import time
from typing import Any, Callable


class ChildDevice:
    """``serve(conn, *args)`` in a spawned child process; :meth:`call` sends it commands."""

    def __init__(self, serve: Callable[..., None], *args: Any, name: str = "device") -> None:
        self.name = name
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._proc = context.Process(target=serve, args=(child, *args), daemon=True)
        self._proc.start()  # not waited for here: other processes can start meanwhile (see wait_ready)
        self._pty_path: str | None = None

    def wait_ready(self, timeout: float = 60.0) -> "ChildDevice":
        """Wait until the device serves its pty (generous: a cold start of the child imports numpy and the model)."""
        if self._pty_path is None:
            deadline = time.monotonic() + timeout
            while not self._conn.poll(0.2):
                if not self._proc.is_alive():
                    raise RuntimeError(f"{self.name} emulator process died at start (exit {self._proc.exitcode})")
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{self.name} emulator process did not start within {timeout} s")
            ready, self._pty_path = self._conn.recv()
            assert ready == "ready", ready
        return self

    @property
    def pty_path(self) -> str:
        return self.wait_ready()._pty_path

    def call(self, command: str, args: Any = None, timeout: float = 20.0) -> Any:
        """Send ``command`` (with ``args``) and return the answer; an exception the child sent back is raised."""
        self.wait_ready()
        self._conn.send((command, args))
        if not self._conn.poll(timeout):
            raise RuntimeError(f"{self.name} emulator process did not answer {command!r}")
        answer = self._conn.recv()
        if isinstance(answer, Exception):
            raise answer
        return answer

    def stop(self) -> None:
        if self._proc.is_alive():
            try:
                self.call("stop")
            except (RuntimeError, OSError, EOFError):
                pass
            self._proc.join(5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(5.0)
