"""`rollflap emulate` as a process: SIGINT (once, or twice as a terminal's Ctrl-C plus the one `ros2 launch` forwards)
and SIGTERM end it with exit status 0, no traceback, and its pty link removed, as the nodes end.

No launch needed: the process is started as hil.launch.py starts it (`rollflap emulate --backend B -- --port P`).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.device

# Gaps between the signals [s]: 0 is two at once (what `ros2 launch` and a terminal do), 0.05 lands in the
# wind-down (the serving thread's join, the link's removal).
WAYS = {
    "sigint": [(signal.SIGINT, 0.0)],
    "sigint_twice_at_once": [(signal.SIGINT, 0.0), (signal.SIGINT, 0.0)],
    "sigint_twice_in_the_wind_down": [(signal.SIGINT, 0.0), (signal.SIGINT, 0.05)],
    "sigterm": [(signal.SIGTERM, 0.0)],
    "sigint_then_sigterm": [(signal.SIGINT, 0.0), (signal.SIGTERM, 0.01)],
}


def rollflap() -> str:
    """The installed `rollflap` command (beside this interpreter, as in a venv; else on PATH)."""
    beside = Path(sys.executable).parent / "rollflap"
    found = str(beside) if beside.exists() else shutil.which("rollflap")
    if found is None:
        pytest.fail("the `rollflap` command is not installed (pip install the package, or `make interfaces`)")
    return found


def serve(tmp_path: Path, backend: str) -> tuple[subprocess.Popen, Path, Path]:
    link = tmp_path / f"{backend}-tty"
    log = tmp_path / f"{backend}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([rollflap(), "emulate", "--backend", backend, "--", "--port", str(link)],
                                stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60.0  # a cold start imports numpy and the model
    while "serving on" not in log.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the emulator did not start (exit {proc.poll()}): {log.read_text()}")
        time.sleep(0.05)
    assert os.path.islink(link) and os.path.exists(link), log.read_text()  # a link to a live pty
    return proc, link, log


@pytest.mark.parametrize("way", WAYS)
def test_the_rig_emulator_exits_0_and_removes_its_link_on_every_stop_signal(tmp_path, way):
    proc, link, log = serve(tmp_path, "rig")
    for sig, gap in WAYS[way]:
        time.sleep(gap)
        proc.send_signal(sig)
    status = proc.wait(timeout=20.0)
    output = log.read_text()
    assert status == 0, output
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output
    assert not os.path.lexists(link), output
    assert f"stopped; {link} removed" in output, output


@pytest.mark.parametrize("backend", ["maestro", "dynamixel"])
def test_the_servo_emulators_exit_0_and_remove_their_link_on_sigint_twice(tmp_path, backend):
    proc, link, log = serve(tmp_path, backend)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    status = proc.wait(timeout=20.0)
    output = log.read_text()
    assert status == 0 and "Traceback" not in output, output
    assert not os.path.lexists(link), output
