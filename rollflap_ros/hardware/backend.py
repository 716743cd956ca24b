"""The interface every servo backend implements, and what it reports.

A backend owns its :class:`~rollflap_ros.hardware.serial_link.SerialLink` and the
:class:`~rollflap_ros.domain.limits.SetpointLimiter`: :meth:`ServoBackend.send_setpoints`
limits before it encodes, so no backend can put an unchecked setpoint on the wire.

Call pattern from a timer: ``poll()`` (reconnect, read, keep-alive), then ``send_setpoints(...)``
and ``read_telemetry()``. Only ``open()`` and the re-handshake after a reconnect wait for the device
(at most ``handshake_timeout``).

Every handshake starts a new device *session* (:attr:`ServoBackend.session`): after a reconnect, a device restart
or an e-stop release the device's state may have changed, so the streamer treats a stroke that spans two sessions
as interrupted. Where the device reports its servos' positions (Dynamixel, rig) the limiter restarts from them;
where it cannot (the Maestro reports only its own targets, 0 after an e-stop, a serial timeout or a restart) the
limiter keeps the last position it commanded, so the first motion after the loss is a limited one from where the
servos were last sent, never a jump from the safe pose.
"""

from __future__ import annotations

import abc
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, ClassVar

from rollflap_ros.base import checks
from rollflap_ros.domain.limits import LimitedSetpoint
from rollflap_ros.hardware.calibration import Calibration
from rollflap_ros.hardware.serial_link import LinkState, SerialLink

__all__ = ["BackendStats", "DeviceError", "DeviceTimeout", "ServoBackend", "Telemetry"]


# Telemetry frames kept for take_telemetry(): 2 s of a 500 Hz device between two takes.
_MAX_FRAMES = 1024


class DeviceError(RuntimeError):
    """The device answered, but wrongly (version mismatch, unexpected model, error status)."""


class DeviceTimeout(DeviceError, TimeoutError):
    """The device did not answer within the timeout (silent, wrong port, wrong baud)."""


@dataclass(frozen=True)
class Telemetry:
    """Latest state from the device.

    Attributes
    ----------
    stamp
        Host monotonic time the data arrived, s.
    right, left
        Servo positions, rad, down-stroke positive.
    measured
        True if the positions were measured by the device; False if they are the commanded
        setpoints (Maestro: it cannot sense the servo).
    device_time
        Device clock, s, or None if the device has none (Maestro, Dynamixel here).
    roll, roll_rate
        Roll-encoder angle (rad, REP 103) and rate (rad/s), or None without an encoder.
    status
        Backend-specific status bits (rig link :class:`~rollflap_ros.hardware.riglink.Status`,
        Maestro error bits, Dynamixel error byte OR-ed over both servos).
    sample_time
        Host monotonic time the state describes, s: the device's clock mapped onto the host's, for a device that
        stamps its frames (the rig); None otherwise (see :attr:`sampled`).
    """

    stamp: float
    right: float
    left: float
    measured: bool
    device_time: float | None = None
    roll: float | None = None
    roll_rate: float | None = None
    status: int = 0
    sample_time: float | None = None

    @property
    def sampled(self) -> float:
        """Host monotonic time the state describes, s: :attr:`sample_time`, or the arrival :attr:`stamp` for a device
        whose frames carry no time."""
        return self.stamp if self.sample_time is None else self.sample_time


@dataclass(frozen=True)
class BackendStats:
    """Counters for diagnostics (all since the backend was built).

    ``nonfinite``, ``angle_clamps`` and ``rate_limits`` are the limiter's setpoint pairs rejected, clamped and
    rate-limited (:class:`~rollflap_ros.domain.limits.SetpointLimiter`: per pair, as in StrokeResult).
    """

    link_state: str
    frames_sent: int
    frames_received: int
    crc_errors: int
    framing_errors: int
    bytes_dropped: int
    disconnects: int
    reconnects: int
    write_failures: int
    timeouts: int
    device_errors: int
    nonfinite: int
    angle_clamps: int
    rate_limits: int
    last_error: str


class ServoBackend(abc.ABC):
    """Common behaviour of the Maestro, Dynamixel and rig-link backends.

    Parameters
    ----------
    calibration
        Both wings' calibration (its ``backend`` must match this class).
    handshake_timeout
        Longest wait for the device during the handshake, s.
    silence_timeout
        No byte from the device for this long while connected means :meth:`silent` is True, s.
    keepalive_period
        When nothing else asked the device for a reply for this long, :meth:`poll` sends a
        harmless query (or HEARTBEAT) so silence is detected even when not streaming, s.
    clock
        Monotonic clock in s.
    """

    name: ClassVar[str]
    provides_feedback: ClassVar[bool]
    #: How long after its sample time a setpoint moves the servos, s, as the device's telemetry times it: the rig's
    #: protocol plays each setpoint a fixed delay after its host sample time; 0 for a device that moves on arrival.
    playout_delay: ClassVar[float] = 0.0

    def __init__(self, *, calibration: Calibration, handshake_timeout: float = 0.5,
                 silence_timeout: float = 0.3, keepalive_period: float = 0.05,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if calibration.backend != self.name:
            raise ValueError(
                f"{type(self).__name__}: calibration is for backend {calibration.backend!r}, not {self.name!r}")
        for what, value in (("handshake_timeout", handshake_timeout), ("silence_timeout", silence_timeout),
                            ("keepalive_period", keepalive_period)):
            if not value > 0:
                checks.fail(f"{type(self).__name__}: {what}", "> 0 s", value)
        self.calibration = calibration
        self.limiter = calibration.limiter()
        self._handshake_timeout = handshake_timeout
        self._silence_timeout = silence_timeout
        self._keepalive_period = keepalive_period
        self._clock = clock
        self._link: SerialLink | None = None
        self._estopped = False
        self._last_rx = 0.0
        self._last_query = 0.0
        self._telemetry: Telemetry | None = None
        self._frames: deque[Telemetry] = deque(maxlen=_MAX_FRAMES)  # received since the last take_telemetry()
        self.session = 0
        self.frames_sent = 0
        self.frames_received = 0
        self.timeouts = 0
        self.device_errors = 0

    # ---- lifecycle -------------------------------------------------------------------------
    def open(self, *, port: str, baud: int, allow_loopback: bool = False) -> None:
        """Open ``port`` at ``baud`` and check the device (handshake).

        Parameters
        ----------
        port
            Device path (:func:`~rollflap_ros.hardware.serial_link.check_port`).
        baud
            Baud rate, bit/s.
        allow_loopback
            Accept pyserial's ``loop://`` (tests only; no other URL is opened).

        Raises
        ------
        ValueError
            ``port`` is not a device path (a URL, empty).
        serial.SerialException
            The port cannot be opened, or is not a character device.
        DeviceTimeout, DeviceError
            The device is silent or answers wrongly; the port is closed again.
        """
        self._link = SerialLink(port=port, baud=baud, clock=self._clock, allow_loopback=allow_loopback)
        self._link.open()
        try:
            self.handshake()
        except DeviceError:
            self._link.close()
            raise

    def handshake(self) -> None:
        """(Re-)check the device, start a new :attr:`session` and restart the limiter from the servos' reported
        positions, so the first setpoint ramps from where they are. A joint whose position the device cannot report
        keeps the limiter's last commanded position (see the module docstring). A latched e-stop stays latched: see
        :meth:`clear_estop`."""
        link = self._require_link()
        link.reset_input()
        self._reset_parsers()
        self._telemetry = None
        self._frames.clear()
        self.session += 1
        right, left = self._handshake(link)
        last = self.limiter.last
        self.limiter.reset(right=last[0] if right is None else right, left=last[1] if left is None else left)
        self._last_rx = self._last_query = self._clock()
        if self._estopped:
            # A reconnect to a device that restarted, or whose handshake releases its own latch (the rig's HELLO):
            # cut it again at once, so the e-stop holds on the device too, not only here.
            self._send(self._estop_bytes())

    def clear_estop(self) -> None:
        """Check the device again (:meth:`handshake`) and release a latched e-stop.

        Only an explicit call releases it: a reconnect re-handshakes but keeps the latch, so a replugged or
        rebooted device does not start moving after an e-stop.
        """
        self._estopped = False
        try:
            self.handshake()
        except Exception:
            self._estopped = True
            raise

    def close(self) -> None:
        """Close the port (nothing is sent: park first with :meth:`step_to_safe_pose` if wanted)."""
        if self._link is not None:
            self._link.close()

    # ---- streaming -------------------------------------------------------------------------
    def poll(self) -> None:
        """Reconnect if due (then re-handshake), read and parse what arrived, keep the device
        talking. Never raises for link trouble: see :attr:`link_state` and :meth:`stats`."""
        link = self._require_link()
        if link.poll():
            try:
                self.handshake()
            except DeviceError as exc:
                link.mark_down(f"handshake after reconnect failed: {exc}")
                return
        if link.state is not LinkState.CONNECTED:
            return
        self._receive(link)
        now = self._clock()
        if now - self._last_query >= self._keepalive_period:
            self._last_query = now
            self._send(self._keepalive_bytes())

    def send_setpoints(self, *, right: float, left: float, dt: float,
                       sample_time: float | None = None) -> LimitedSetpoint:
        """Limit and send one setpoint pair.

        Parameters
        ----------
        right, left
            Requested joint angles, rad, down-stroke positive (anything, including NaN/inf).
        dt
            Time since the previous setpoint, s (> 0): sets the rate limit's largest step.
        sample_time
            When the pair was sampled from its trajectory, s on this backend's clock (default: now). A protocol
            that carries it (the rig link) lets the device play the stream out on the host's time base, so the
            time between sampling and sending (a preempted tick) does not move the wings in time.

        Returns
        -------
        LimitedSetpoint
            What was (or, with the link down or e-stop latched, would have been) sent.
        """
        limited = self.limiter.limit(right=right, left=left, dt=dt)
        if not self._estopped:
            self._write_limited(limited, sample_time=self._clock() if sample_time is None else sample_time)
        return limited

    def step_to_safe_pose(self, *, dt: float, speed: float | None = None,
                          sample_time: float | None = None) -> LimitedSetpoint:
        """Send one limited step towards the calibration's safe pose (parking).

        Parameters
        ----------
        dt
            Time since the previous setpoint, s (> 0).
        speed
            Wing speed to park at, rad/s (> 0); None for the calibrated speed limit. The limiter caps it at the
            speed limit either way: the wings are never sent to the safe pose in one jump.
        sample_time
            As for :meth:`send_setpoints`.

        Returns
        -------
        LimitedSetpoint
            What was (or, with the link down or e-stop latched, would have been) sent.
        """
        target = self.calibration.safe_pose
        if speed is not None:
            checks.positive("step_to_safe_pose: speed", speed, unit="rad/s")
            step = speed * min(dt, self.limiter.max_step_time)
            target = tuple(q + min(max(goal - q, -step), step) for q, goal in zip(self.limiter.last, target))
        return self.send_setpoints(right=target[0], left=target[1], dt=dt, sample_time=sample_time)

    @property
    def plays_strokes(self) -> bool:
        """Whether the device plays whole strokes on its own clock (the rig link v3); False: strokes are streamed."""
        return False

    def send_stroke(self, *, stroke: object, return_stroke: object | None, start: float) -> tuple[int, float] | None:
        """Hand a whole stroke to a device that plays strokes (see :attr:`plays_strokes`); returns its id and its
        start on the device's clock [s], or None if not sent (always None here: this device is streamed)."""
        return None

    def stop_stroke(self, *, stroke_id: int) -> bool:
        """Ask a device that plays strokes to end one now, the wings held (False here: nothing to stop)."""
        return False

    def take_stroke_events(self) -> tuple:
        """The device's reports of the strokes it plays, since the last call (none here)."""
        return ()

    def at_safe_pose(self) -> bool:
        """Whether the last limited setpoint is the safe pose."""
        return self.limiter.last == tuple(self.calibration.safe_pose)

    def estop(self) -> None:
        """Cut the servos (backend-specific) and latch: setpoints are not sent until
        :meth:`clear_estop`."""
        self._estopped = True
        self._send(self._estop_bytes())

    def read_telemetry(self) -> Telemetry | None:
        """The latest telemetry (after a :meth:`poll`), or None if none arrived since the
        handshake. Backends without feedback report the commanded positions, ``measured=False``."""
        return self._telemetry

    def take_telemetry(self) -> tuple[Telemetry, ...]:
        """Every telemetry frame received since the last call (at most the last 1024), oldest first: what a
        recording of the device's state needs, where :meth:`read_telemetry` gives only the latest."""
        frames = tuple(self._frames)
        self._frames.clear()
        return frames

    def _receive_telemetry(self, telemetry: Telemetry) -> None:
        """A new telemetry frame (from :meth:`_handle_rx`, or a backend's commanded positions)."""
        self._telemetry = telemetry
        self._frames.append(telemetry)

    def silent(self) -> bool:
        """True if connected but nothing has come from the device for ``silence_timeout``."""
        return (self.link_state is LinkState.CONNECTED
                and self._clock() - self._last_rx > self._silence_timeout)

    @property
    def estopped(self) -> bool:
        return self._estopped

    @property
    def link_state(self) -> LinkState:
        return LinkState.CLOSED if self._link is None else self._link.state

    def stats(self) -> BackendStats:
        """Counters for diagnostics."""
        link = self._link
        crc, framing, dropped = self._parser_counters()
        return BackendStats(
            link_state=self.link_state.value, frames_sent=self.frames_sent,
            frames_received=self.frames_received, crc_errors=crc, framing_errors=framing,
            bytes_dropped=dropped, disconnects=link.disconnects if link else 0,
            reconnects=link.reconnects if link else 0,
            write_failures=link.write_failures if link else 0, timeouts=self.timeouts,
            device_errors=self.device_errors, nonfinite=self.limiter.nonfinite_count,
            angle_clamps=self.limiter.angle_clamp_count, rate_limits=self.limiter.rate_limit_count,
            last_error=link.last_error if link else "")

    # ---- helpers for subclasses ------------------------------------------------------------
    def _require_link(self) -> SerialLink:
        if self._link is None:
            raise ValueError(f"{type(self).__name__}: call open() first")
        return self._link

    def _send(self, data: bytes) -> bool:
        link = self._require_link()
        if not data or link.state is not LinkState.CONNECTED:
            return False
        sent = link.write(data)
        if sent:
            self.frames_sent += 1
        return sent

    def _receive(self, link: SerialLink) -> None:
        data = link.read()
        if data:
            self._last_rx = self._clock()
            self._handle_rx(data)

    def _wait_for(self, link: SerialLink, done: Callable[[], bool], what: str) -> None:
        """Read until ``done()`` or the handshake timeout (then raise DeviceTimeout)."""
        deadline = self._clock() + self._handshake_timeout
        while not done():
            if link.state is not LinkState.CONNECTED:
                raise DeviceError(f"{self.name}: link lost while waiting for {what}: {link.last_error}")
            if self._clock() > deadline:
                self.timeouts += 1
                raise DeviceTimeout(
                    f"{self.name}: no {what} from {link.port} within {self._handshake_timeout} s "
                    "(device silent, wrong port or wrong baud?)")
            self._receive(link)
            time.sleep(0.0005)

    def _write_limited(self, limited: LimitedSetpoint, *, sample_time: float) -> None:
        right = self.calibration.right.to_device(limited.right)
        left = self.calibration.left.to_device(limited.left)
        self._send(self._setpoint_bytes(right, left, sample_time=sample_time))

    @abc.abstractmethod
    def _handshake(self, link: SerialLink) -> tuple[float | None, float | None]:
        """Check the device; return the servos' current (right, left) positions in rad, None for a joint whose
        position the device cannot report (the limiter then keeps its last commanded position)."""

    @abc.abstractmethod
    def _setpoint_bytes(self, right: int, left: int, *, sample_time: float) -> bytes:
        """Encode one setpoint pair given in device units, sampled at ``sample_time`` (s, this backend's clock)."""

    @abc.abstractmethod
    def _keepalive_bytes(self) -> bytes:
        """A request that makes the device answer (or feeds its watchdog)."""

    @abc.abstractmethod
    def _estop_bytes(self) -> bytes:
        """What cuts the servos."""

    @abc.abstractmethod
    def _handle_rx(self, data: bytes) -> None:
        """Parse received bytes; update ``_telemetry`` and counters."""

    @abc.abstractmethod
    def _reset_parsers(self) -> None:
        """Forget partial input (after a reconnect)."""

    @abc.abstractmethod
    def _parser_counters(self) -> tuple[int, int, int]:
        """(crc_errors, framing_errors, bytes_dropped) of the receive parser."""
