"""Node processes started by the demo, the tests and the benchmarks: the installed executables, output to a file.

Output goes to a file, never to a pipe nobody reads: a node writing into an unread pipe blocks after about 64 KiB
and then drops messages.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path


def package_prefix() -> Path:
    """The install prefix of rollflap_ros, found as `ros2 run` finds it: through the ament index.

    On a plain machine without ``AMENT_PREFIX_PATH`` (the venv's Python run directly) it is the venv, ``sys.prefix``.
    """
    if os.environ.get("AMENT_PREFIX_PATH"):
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix

        try:
            return Path(get_package_prefix("rollflap_ros"))
        except PackageNotFoundError:
            pass
    return Path(sys.prefix)


def installed_executable(name: str) -> str:
    """Path of a node executable as installed for `ros2 run rollflap_ros <name>` (``<prefix>/lib/rollflap_ros/``)."""
    path = package_prefix() / "lib" / "rollflap_ros" / name
    if not path.exists():
        raise FileNotFoundError(f"{path} is not installed: run `make interfaces` (or `make test`, or `colcon build` "
                                f"and source the workspace) first")
    return str(path)


class NodeProcess:
    """A Python program (a node executable or script and its arguments) run by this interpreter as a child process.

    Parameters
    ----------
    args : list of str
        The script and its arguments, e.g. ``[installed_executable("planner_node"), "--ros-args", ...]``.
    log_path : Path
        Where its stdout and stderr go.
    """

    def __init__(self, args: list[str], log_path: Path, *, cwd: Path | None = None) -> None:
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w")  # noqa: SIM115 - closed by stop()
        self.proc = subprocess.Popen([sys.executable, *args], stdout=self._log, stderr=subprocess.STDOUT, cwd=cwd)

    def output(self) -> str:
        """Everything it has written so far."""
        self._log.flush()
        return self.log_path.read_text()

    def stop(self, timeout: float = 10.0) -> int:
        """Ctrl-C (SIGINT) it, as a user would, then terminate it if it does not exit; return its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                self.proc.wait(timeout=timeout)
        self._log.close()
        return self.proc.returncode
