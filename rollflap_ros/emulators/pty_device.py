"""A pseudo-terminal that plays a serial device in a background thread (base of the emulators).

The host opens :attr:`PtyDevice.port`, a symlink that stays put across :meth:`~PtyDevice.unplug`
/ :meth:`~PtyDevice.replug`, exactly like a udev ``/dev/serial/by-id`` link: unplugging closes the
pty (the host sees EIO) and removes the link; replugging makes a new pty and re-points the link.
A pty ignores the baud rate: bytes move as fast as the two processes copy them.
"""

from __future__ import annotations

import abc
import argparse
import errno
import os
import select
import shutil
import tempfile
import threading
import time
import tty
import weakref
from typing import Callable, Sequence

from rollflap_ros.base.signals import StopRequest, catch_stop

__all__ = ["PtyDevice", "StopRequest", "run_from_command_line", "stop_on_signals"]


class PtyDevice(abc.ABC):
    """Serve a device protocol on a pty.

    Parameters
    ----------
    port
        Path of the stable symlink to create; None makes one in a fresh temporary directory.
    tick_period
        Longest time between :meth:`on_tick` calls, s (the device's main-loop period).

    Attributes
    ----------
    bytes_received, bytes_sent, bytes_not_sent
        Counters; ``bytes_not_sent`` counts output dropped because the host was not reading.
    silent
        While True the device reads and discards input and sends nothing (a hung device).
    """

    def __init__(self, *, port: str | None = None, tick_period: float = 0.001) -> None:
        self._own_dir = None
        self._remove_dir: Callable[[], None] = lambda: None
        if port is None:
            self._own_dir = tempfile.mkdtemp(prefix="rollflap-emu-")
            port = os.path.join(self._own_dir, "tty")
            # Removed by stop(), or when the device is collected or the interpreter exits without one.
            self._remove_dir = weakref.finalize(self, shutil.rmtree, self._own_dir, True)
        self.port = port
        self._tick_period = tick_period
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self.pty_path = ""
        self._thread: threading.Thread | None = None
        self._running = False
        self.silent = False
        self.bytes_received = 0
        self.bytes_sent = 0
        self.bytes_not_sent = 0

    # ---- plumbing ---------------------------------------------------------------------------
    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.pty_path = os.ttyname(slave)
        temp = f"{self.port}.{os.getpid()}.tmp"
        if os.path.lexists(temp):
            os.unlink(temp)
        os.symlink(self.pty_path, temp)
        os.replace(temp, self.port)

    def _unplug_locked(self) -> None:
        if os.path.lexists(self.port):
            os.unlink(self.port)
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def start(self) -> "PtyDevice":
        """Create the pty and start serving; returns self."""
        with self._lock:
            self._plug()
        self._running = True
        self._thread = threading.Thread(target=self._serve, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, close the pty, remove the link (and its temporary directory)."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._unplug_locked()
        self._remove_dir()

    def unplug(self) -> None:
        """Close the pty and remove the link, like pulling the USB cable."""
        with self._lock:
            self._unplug_locked()

    def replug(self) -> None:
        """Make a new pty and point the link at it; the device state restarts (power-up)."""
        with self._lock:
            self._unplug_locked()
            self.on_power_up()
            self._plug()

    def restart(self) -> None:
        """Restart the device in place, the port staying open (a UART-attached controller's reset or brown-out):
        its state restarts (power-up), the host sees no link loss."""
        with self._lock:
            self.on_power_up()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def __enter__(self) -> "PtyDevice":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def send(self, data: bytes) -> None:
        """Write ``data`` to the host; dropped (and counted) if silent, unplugged or host full."""
        if self.silent or self._master is None:
            return
        try:
            written = os.write(self._master, data)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
            written = 0
        self.bytes_sent += written
        self.bytes_not_sent += len(data) - written

    def _serve(self) -> None:
        while self._running:
            with self._lock:
                master = self._master
                if master is None:
                    data = b""
                else:
                    ready, _, _ = select.select([master], [], [], self._tick_period)
                    data = b""
                    if ready:
                        try:
                            data = os.read(master, 4096)
                        except OSError:
                            data = b""  # EIO: host closed its side; keep serving
                now = time.perf_counter()
                if data:
                    self.bytes_received += len(data)
                    if not self.silent:
                        self.on_bytes(data, now)
                if master is not None:
                    self.on_tick(now)
            if master is None:
                time.sleep(self._tick_period)

    # ---- the device ---------------------------------------------------------------------------
    @abc.abstractmethod
    def on_bytes(self, data: bytes, now: float) -> None:
        """Handle bytes from the host (``now``: ``time.perf_counter()`` at reception, s)."""

    def on_tick(self, now: float) -> None:
        """Periodic work (at least every ``tick_period``); called with the lock held."""

    def on_power_up(self) -> None:
        """Reset the device state on replug."""


def stop_on_signals() -> StopRequest:
    """Make SIGINT and SIGTERM set the returned flag instead of ending the process (main thread only).

    The first signal sets the flag; later ones (a terminal's Ctrl-C plus the SIGINT ``ros2 launch`` forwards, or a
    SIGTERM after it) are ignored, so that nothing interrupts the wind-down that removes the pty link. Called again,
    it returns the same flag (``rollflap emulate`` calls it before importing an emulator, whose ``main()`` calls it
    once more).
    """
    global _STOP
    if _STOP is None:
        _STOP = catch_stop(StopRequest())
    return _STOP


_STOP: StopRequest | None = None


def run_from_command_line(*, argv: Sequence[str] | None, description: str,
                          add_arguments: Callable[[argparse.ArgumentParser], None],
                          build: Callable[[argparse.Namespace], PtyDevice], argv_description: str) -> None:
    """An emulator's ``main()``: parse ``argv`` with the options ``add_arguments`` adds (``description`` is the
    ``--help`` text), ``build`` the device from them and serve it until SIGINT (Ctrl-C) or SIGTERM, printing the
    path the host should open.

    A signal, once or several times, ends it cleanly: the pty is closed and its link removed, and it returns
    normally (exit status 0), as the nodes do. In a thread other than the main one (no signal handlers there) it
    serves until KeyboardInterrupt.
    """
    parser = argparse.ArgumentParser(description=description)
    add_arguments(parser)
    args = parser.parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    stop = stop_on_signals() if in_main_thread else StopRequest()
    device = build(args)
    device.start()
    try:
        print(f"{argv_description} serving on {device.port} (pty {device.pty_path}); Ctrl-C to stop", flush=True)
        while not stop.is_set():
            time.sleep(0.1)  # a signal's handler runs at once; the loop sees its flag within 0.1 s
    except KeyboardInterrupt:
        pass
    finally:
        device.stop()
    print(f"{argv_description} stopped; {device.port} removed", flush=True)


def common_arguments(parser: argparse.ArgumentParser) -> None:
    """Options every emulator accepts on the command line."""
    parser.add_argument("--port", default=None,
                        help="symlink path to serve (default: a new temporary directory)")
