"""The emulators' pty plumbing leaves nothing behind: the temporary folder of a device's own port link goes with it."""
from __future__ import annotations

import gc
import os
import subprocess
import sys

from rollflap_ros.emulators.maestro import MaestroEmulator


def test_the_folder_of_a_devices_own_port_goes_at_stop_and_with_a_device_never_started():
    started = MaestroEmulator().start()
    folder = os.path.dirname(started.port)
    assert os.path.islink(started.port) and os.path.isdir(folder)
    started.stop()
    assert not os.path.lexists(folder)
    # Made and dropped without start/stop (a test that failed before its with-block): each CI run left 10 behind.
    unused = MaestroEmulator()
    folder = os.path.dirname(unused.port)
    assert os.path.isdir(folder)
    del unused
    gc.collect()
    assert not os.path.lexists(folder)


def test_a_device_still_running_when_its_process_exits_takes_its_folder_along():
    code = ("from rollflap_ros.emulators.maestro import MaestroEmulator\n"
            "device = MaestroEmulator().start()\nprint(device.port, flush=True)\n")
    port = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          check=True).stdout.strip()
    assert port.endswith("/tty") and not os.path.lexists(os.path.dirname(port))
