"""A serial port that notices when it vanishes and reconnects with exponential backoff.

Nothing here blocks for long: :meth:`SerialLink.poll` makes at most one reconnect attempt when
one is due, so a node timer can drive it.

A port is a device path and nothing else: ``/dev/ttyACM0``, a ``/dev/serial/by-id/...`` link, an emulator's pty
link. It is opened with :class:`serial.Serial` (never pyserial's ``serial_for_url``, whose URLs open sockets,
``spy://`` log files and more), only after checking that it names a tty character device, and a name with a URL
scheme (``socket://``, ``spy://``, ``rfc2217://``, ``loop://``) is refused with that reason. Only code, never a
parameter, can ask for pyserial's ``loop://`` (``allow_loopback``, for tests).
"""

from __future__ import annotations

import enum
import os
import re
import stat
import time
from typing import Callable

import serial

from rollflap_ros.base import checks

try:
    from termios import error as _TermiosError  # a POSIX port's tcflush/tcsetattr on a vanished device
except ImportError:  # no termios (not POSIX): pyserial raises only SerialException and OSError there
    class _TermiosError(Exception):
        pass

# What a port's I/O raises when its device goes away: pyserial's own errors, the OS's (EIO on a pty whose other end
# closed) and termios's (an Exception, not an OSError: tcflush of an unplugged pty, caught in a loaded run).
_IO_ERRORS = (serial.SerialException, OSError, _TermiosError)

__all__ = ["LOOPBACK_URL", "LinkState", "SerialLink", "check_port", "is_tty_device"]

# The one URL a SerialLink can be asked for, by code (tests), never by a port name.
LOOPBACK_URL = "loop://"
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]*)://")


# Character-device majors of serial ttys (Linux Documentation/admin-guide/devices.txt), for devices sysfs does not list
# (Unix98 pty slaves, a container's /sys): 4 ttyS, 136-143 pty slaves, 166 ttyACM, 188 ttyUSB, 204 low-density serial
# (ttyAMA, ...), 207 (ttymxc), 229 (hvc).
_TTY_MAJORS = frozenset((4, *range(136, 144), 166, 188, 204, 207, 229))


def is_tty_device(path: str) -> bool:
    """Whether ``path`` (links followed) is a character device of the tty class, checked without opening it.

    Opening is not harmless for every device (opening ``/dev/watchdog`` arms the machine's watchdog): sysfs says which
    class a device belongs to; where it does not list the device, its major number must be a serial tty's.
    """
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return False
    if not stat.S_ISCHR(info.st_mode):
        return False
    major, minor = os.major(info.st_rdev), os.minor(info.st_rdev)
    subsystem = f"/sys/dev/char/{major}:{minor}/subsystem"
    if os.path.exists(subsystem):
        return os.path.basename(os.path.realpath(subsystem)) == "tty"
    return major in _TTY_MAJORS


def check_port(port: str) -> None:
    """Refuse a port name that is not a device path.

    Parameters
    ----------
    port
        The name given for the port.

    Raises
    ------
    ValueError
        ``port`` is empty, has a URL scheme (``socket://``, ``spy://``, ...) or contains a NUL character; the message
        says which.
    """
    if not isinstance(port, str) or not port:
        checks.fail("port", "a non-empty device path (e.g. /dev/ttyACM0)")
    scheme = _SCHEME.match(port)
    if scheme:
        raise ValueError(f"port {port!r} is a URL ({scheme.group(1)}://): only device paths are ports "
                         "(e.g. /dev/ttyACM0, /dev/serial/by-id/...); pyserial URLs are not opened")
    if "\0" in port:
        raise ValueError("port must not contain a NUL character")


class LinkState(str, enum.Enum):
    CLOSED = "closed"        # never opened, or closed on purpose
    CONNECTED = "connected"
    DOWN = "down"            # lost; reconnect attempts pending


class SerialLink:
    """pyserial port with link-state tracking and reconnect-with-backoff.

    Parameters
    ----------
    port
        Device path (``/dev/ttyACM0``, a ``/dev/serial/by-id`` link, a pty link): see :func:`check_port`.
    baud
        Baud rate, bits/s (> 0).
    backoff_initial, backoff_max
        First and largest delay between reconnect attempts, s; the delay doubles per failure.
    write_timeout
        Longest a write may block, s; a device that stops draining counts a write failure.
    clock
        Monotonic clock in s (injectable for tests).
    allow_loopback
        Accept ``port=LOOPBACK_URL`` (pyserial's in-memory loopback, for tests); no other URL is ever opened.

    Raises
    ------
    ValueError
        ``port`` is not a device path (see :func:`check_port`), or a setting is out of range.

    Attributes
    ----------
    bytes_written, bytes_read, disconnects, reconnects, reconnect_attempts, write_failures
        Counters since construction.
    last_error
        Text of the last serial error, '' if none.
    """

    def __init__(self, *, port: str, baud: int, backoff_initial: float = 0.05,
                 backoff_max: float = 2.0, write_timeout: float = 0.5,
                 clock: Callable[[], float] = time.monotonic, allow_loopback: bool = False) -> None:
        self._loopback = allow_loopback and port == LOOPBACK_URL
        if not self._loopback:
            check_port(port)
        if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
            checks.fail("SerialLink: baud", "a positive integer", baud)
        if not 0 < backoff_initial <= backoff_max:
            raise ValueError("SerialLink: need 0 < backoff_initial <= backoff_max")
        self.port = port
        self.baud = baud
        self._backoff_initial = backoff_initial
        self._backoff_max = backoff_max
        self._write_timeout = write_timeout
        self._clock = clock
        self._serial: serial.Serial | None = None
        self.state = LinkState.CLOSED
        self._backoff = backoff_initial
        self._next_attempt = 0.0
        self.bytes_written = 0
        self.bytes_read = 0
        self.disconnects = 0
        self.reconnects = 0
        self.reconnect_attempts = 0
        self.write_failures = 0
        self.last_error = ""

    def _connect(self) -> None:
        if self._loopback:
            port = serial.serial_for_url(LOOPBACK_URL, baudrate=self.baud, timeout=0,
                                         write_timeout=self._write_timeout)
        else:
            # Only a tty is opened (a serial port, a pty): not a regular file, a FIFO, a socket or another device
            # that the name might point at. It is checked again once open, in case the name was re-pointed between.
            os.stat(self.port)  # a missing port fails here, with its own reason (the reconnect loop waits for it)
            if not is_tty_device(self.port):
                raise serial.SerialException(f"{self.port} is not a serial device (not a tty character device)")
            port = serial.Serial(self.port, baudrate=self.baud, timeout=0, write_timeout=self._write_timeout)
            try:
                opened_ok = stat.S_ISCHR(os.fstat(port.fileno()).st_mode) and os.isatty(port.fileno())
            except (OSError, AttributeError):
                opened_ok = False
            if not opened_ok:
                port.close()
                raise serial.SerialException(f"{self.port} is not a serial device (not a tty character device)")
        self._serial = port
        self.state = LinkState.CONNECTED
        self._backoff = self._backoff_initial

    def open(self) -> None:
        """Open the port now.

        Raises
        ------
        serial.SerialException
            If the port cannot be opened (the message names it).
        """
        try:
            self._connect()
        except (*_IO_ERRORS, ValueError) as exc:
            self.last_error = str(exc)
            raise serial.SerialException(f"cannot open serial port {self.port!r}: {exc}") from exc

    def close(self) -> None:
        """Close the port and stop reconnecting."""
        self._release()
        self.state = LinkState.CLOSED

    def _release(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except _IO_ERRORS:
                pass  # closing a vanished port may fail; it is gone either way
            self._serial = None

    def mark_down(self, reason: str) -> None:
        """Declare the link lost (I/O error, or a device that stopped answering its handshake)."""
        if self.state is LinkState.CONNECTED:
            self.disconnects += 1
        self.last_error = reason
        self._release()
        if self.state is not LinkState.CLOSED:
            self.state = LinkState.DOWN
            self._next_attempt = self._clock() + self._backoff

    def poll(self) -> bool:
        """Make one reconnect attempt if the link is down and the backoff has elapsed.

        Returns
        -------
        bool
            True exactly when this call re-established the link (the caller re-handshakes).
        """
        if self.state is not LinkState.DOWN or self._clock() < self._next_attempt:
            return False
        self.reconnect_attempts += 1
        try:
            self._connect()
        except (*_IO_ERRORS, ValueError) as exc:
            self.last_error = str(exc)
            self._backoff = min(self._backoff * 2, self._backoff_max)
            self._next_attempt = self._clock() + self._backoff
            return False
        self.reconnects += 1
        return True

    def write(self, data: bytes) -> bool:
        """Write all of ``data``; False (and link marked down on I/O error) if it did not go out."""
        if self._serial is None:
            return False
        try:
            self._serial.write(data)
        except serial.SerialTimeoutException as exc:
            self.write_failures += 1
            self.last_error = str(exc)
            return False
        except _IO_ERRORS as exc:
            self.write_failures += 1
            self.mark_down(f"write failed: {exc}")
            return False
        self.bytes_written += len(data)
        return True

    def read(self) -> bytes:
        """Return whatever bytes are waiting, without blocking (b'' if none or link down)."""
        if self._serial is None:
            return b""
        try:
            data = self._serial.read(max(self._serial.in_waiting, 1))
        except _IO_ERRORS as exc:
            self.mark_down(f"read failed: {exc}")
            return b""
        self.bytes_read += len(data)
        return data

    def reset_input(self) -> None:
        """Discard bytes received but not read yet (stale replies after a reconnect)."""
        if self._serial is not None:
            try:
                self._serial.reset_input_buffer()
            except _IO_ERRORS as exc:
                self.mark_down(f"flush failed: {exc}")
