"""Rig microcontroller backend: the project's own link (docs/rig-protocol.md).

The device streams TELEMETRY (roll encoder + servo positions, device-timestamped) at the rate
agreed in the HELLO exchange; the host sends SETPOINT frames, and HEARTBEAT when idle so the
device watchdog stays fed. Protocol v2: every SETPOINT carries the host clock's time the pair was
sampled at (``send_setpoints(sample_time=...)``), which the device uses to play the stream out on the
host's time base, so the link's delay jitter does not move the wings in time (docs/rig-protocol.md,
"Setpoint playout").

Protocol v3 (the handshake agrees on the lower of the two versions; a v2 device keeps the stream): the host may
hand a whole stroke to the device (:meth:`RigBackend.send_stroke`), which plays it on its own clock from an instant
given on that clock and reports its start and ends (:meth:`RigBackend.take_stroke_events`); the host sends nothing
but HEARTBEAT while it plays. Only where the device's joint frame is the package's (neutral 0, 1e6 units per rad,
direction +1 for both wings, as ``launch_scripts/calibration/rig.yaml``): elsewhere :attr:`RigBackend.plays_strokes`
is False and strokes are streamed.

A device that restarted in place (its controller reset, the port staying up) comes back unarmed and answers
SETPOINT with ERROR NOT_ARMED: the next :meth:`RigBackend.poll` then handshakes again (a new device session, the
limiter restarted from the measured wings), as after a reconnect. The rig's own watchdog (no SETPOINT or HEARTBEAT
for its timeout: wings to the stroke-start pose) is the firmware's; the host cannot set it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rollflap_ros.base import checks
from rollflap_ros.hardware import riglink
from rollflap_ros.hardware.backend import DeviceError, ServoBackend, Telemetry
from rollflap_ros.hardware.clock_map import ClockMap
from rollflap_ros.hardware.riglink import FrameReader, MsgType, Role
from rollflap_ros.hardware.serial_link import LinkState, SerialLink

__all__ = ["DeviceStrokeEvent", "RigBackend"]


@dataclass(frozen=True)
class DeviceStrokeEvent:
    """A STROKE_EVENT of the device, with its instant on the device's clock and mapped onto the host's.

    Attributes
    ----------
    stroke_id
        The id :meth:`RigBackend.send_stroke` returned.
    kind
        :class:`~rollflap_ros.hardware.riglink.StrokeEventKind`.
    code
        :class:`~rollflap_ros.hardware.riglink.StrokeRefusal` (NONE unless refused or aborted).
    device_time
        The event's instant on the device clock, s.
    host_time
        The same instant on the host's monotonic clock, s (the telemetry's clock map), as
        :attr:`~rollflap_ros.hardware.backend.Telemetry.sampled` times a frame.
    session
        The backend session the event came in.
    """

    stroke_id: int
    kind: riglink.StrokeEventKind
    code: riglink.StrokeRefusal
    device_time: float
    host_time: float
    session: int


class RigBackend(ServoBackend):
    """Backend for the rig microcontroller.

    Parameters
    ----------
    telemetry_rate_hz
        TELEMETRY rate to request in the HELLO, Hz (1..10000; 0 = the device's default).
    **kwargs
        :class:`~rollflap_ros.hardware.backend.ServoBackend` parameters.

    Attributes
    ----------
    device_hello
        The device's HELLO from the last handshake.
    last_error
        The last ERROR frame the device sent, or None.
    protocol_errors
        CRC-valid frames that would not decode (unknown type, wrong length or version).
    restarts_detected
        Handshakes made because the device answered NOT_ARMED (it restarted in place).
    session_version
        The protocol version agreed in the last handshake (2 or 3; 0 before one).
    """

    name = "rig"
    provides_feedback = True
    playout_delay = riglink.PLAYOUT_DELAY

    def __init__(self, *, telemetry_rate_hz: int = 500, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not isinstance(telemetry_rate_hz, int) or not 0 <= telemetry_rate_hz <= 10000:
            checks.fail("RigBackend: telemetry_rate_hz", "an integer 0..10000", telemetry_rate_hz)
        self._rate = telemetry_rate_hz
        self._reader = FrameReader()
        self._seq = 0
        self.device_hello: riglink.Hello | None = None
        self.last_error: riglink.ErrorReply | None = None
        self.last_telemetry_frame: riglink.Telemetry | None = None
        self.protocol_errors = 0
        self.restarts_detected = 0
        self._unarmed = False
        self._hello_seq = 0
        self._device_clock = ClockMap()  # TELEMETRY stamps -> host time
        self.session_version = 0
        self._stroke_seq = 0
        self._stroke_events: list[DeviceStrokeEvent] = []

    @property
    def seq(self) -> int:
        """Sequence number the next frame will carry (mod 2**16)."""
        return self._seq

    @property
    def plays_strokes(self) -> bool:
        """Whether the device plays whole strokes itself (a v3 session, and the package's joint frame on the
        device: see the module docstring)."""
        return self.session_version >= 3 and all(
            joint.neutral == 0 and joint.scale == 1e6 and joint.direction == 1 for joint in self.calibration.joints)

    def send_stroke(self, *, stroke: Any, return_stroke: Any | None, start: float) -> tuple[int, float] | None:
        """Hand one stroke (and its planned return) to the device, to start at host time ``start`` [s].

        Parameters
        ----------
        stroke
            The down-stroke (:class:`~rollflap_ros.domain.stroke.Stroke`).
        return_stroke
            Its return (:class:`~rollflap_ros.domain.stroke.ReturnStroke`), or None: the wings then hold the
            down-stroke's end pose.
        start
            The stroke's first instant on the host's monotonic clock, s; sent on the device's clock (the telemetry's
            clock map).

        Returns
        -------
        tuple of (int, float) or None
            The stroke's id, which the device's events carry, and its start on the device's clock [s] as sent; None
            if it was not sent (the device does not play strokes, the link is down, the e-stop is latched, or the
            device's clock is beyond what a STROKE can carry).
        """
        if not self.plays_strokes or self.estopped:
            return None
        stroke_id = self._stroke_seq
        start_us = round((start - self._device_clock.offset) * 1e6)
        if not 0 <= start_us < 2**63:  # a device clock no stroke can be given on (a broken or hostile stamp)
            return None
        frame = riglink.StrokeFrame(
            stroke_id=stroke_id, start_us=start_us, profile=stroke.profile,
            duration=stroke.duration, sweep_right=stroke.sweep_right, sweep_left=stroke.sweep_left,
            peak_right=stroke.peak_right, peak_left=stroke.peak_left,
            return_right=return_stroke.duration_right if return_stroke is not None else 0.0,
            return_left=return_stroke.duration_left if return_stroke is not None else 0.0)
        if not self._send(self._frame(frame)):
            return None
        self._stroke_seq = (self._stroke_seq + 1) & 0xFFFF
        return stroke_id, start_us * 1e-6

    def stop_stroke(self, *, stroke_id: int) -> bool:
        """Ask the device to end stroke ``stroke_id`` now, the wings held where they are (STROKE_STOP); it answers with
        an ABORTED (or REFUSED) event stamped with the instant from which they are held. False if not sent."""
        if not self.plays_strokes:
            return False
        return self._send(self._frame(riglink.StrokeStop(stroke_id=stroke_id)))

    def take_stroke_events(self) -> tuple[DeviceStrokeEvent, ...]:
        """The device's stroke events received since the last call, oldest first."""
        events, self._stroke_events = tuple(self._stroke_events), []
        return events

    def _frame(self, message: riglink.Message) -> bytes:
        frame = riglink.encode_frame(message=message, seq=self._seq, version=self.session_version or
                                     riglink.PROTOCOL_VERSION)
        self._seq = (self._seq + 1) & 0xFFFF
        return frame

    def _handshake(self, link: SerialLink) -> tuple[float, float]:
        self.device_hello = None
        self.session_version = 0  # this HELLO offers the host's own version
        self._device_clock.reset()  # a new session: the device's clock may have restarted
        self._unarmed = False
        self._hello_seq = self._seq
        self._send(self._frame(riglink.Hello(role=Role.HOST, telemetry_rate_hz=self._rate)))
        self._wait_for(link, lambda: self.device_hello is not None, "HELLO")
        hello = self.device_hello
        if hello.version not in riglink.SUPPORTED_VERSIONS or hello.version > riglink.PROTOCOL_VERSION:
            # No fallback to v1: a v1 firmware would time setpoints by their arrival, and the flown roll would be off
            # by the link's jitter without anything saying so.
            raise DeviceError(f"rig: device speaks protocol v{hello.version}, this host speaks "
                              f"v{riglink.SUPPORTED_VERSIONS[0]}..v{riglink.PROTOCOL_VERSION} (SETPOINT host "
                              "timestamps); update the rig firmware")
        if hello.role != Role.DEVICE:
            raise DeviceError(f"rig: the device's HELLO claims role {hello.role.name}, expected DEVICE")
        self._wait_for(link, lambda: self._telemetry is not None, "TELEMETRY")
        return self._telemetry.right, self._telemetry.left

    def _setpoint_bytes(self, right: int, left: int, *, sample_time: float) -> bytes:
        # Device units are micro-radians in the device's own joint frame (the calibration maps it). The stamp is
        # when the pair was sampled, not when it is encoded: a tick preempted between the two (under CPU load) put
        # the flown roll up to 1.56 deg off on a 20 deg command when stamped at encoding, 0.07 deg when stamped at
        # sampling (tests/hil/test_hil_roll.py).
        return self._frame(riglink.Setpoint(right=right / 1e6, left=left / 1e6,
                                            host_time_us=riglink.host_time_us(seconds=sample_time)))

    def _keepalive_bytes(self) -> bytes:
        return self._frame(riglink.Heartbeat())

    def _estop_bytes(self) -> bytes:
        return self._frame(riglink.Estop(reason=1))

    def poll(self) -> None:
        """As :meth:`ServoBackend.poll`; a device that answered NOT_ARMED (restarted in place) is handshaken again."""
        super().poll()
        link = self._require_link()
        if self._unarmed and link.state is LinkState.CONNECTED:
            self._unarmed = False
            self.restarts_detected += 1
            try:
                self.handshake()
            except DeviceError as exc:
                link.mark_down(f"handshake after the device restarted failed: {exc}")

    def heartbeat(self) -> None:
        """Send a HEARTBEAT now."""
        self._send(self._keepalive_bytes())

    def _handle_rx(self, data: bytes) -> None:
        cal = self.calibration
        for frame in self._reader.feed(data):
            try:
                message = frame.message()
            except ValueError:
                self.protocol_errors += 1
                continue
            if frame.version != (self.session_version or riglink.PROTOCOL_VERSION) and frame.type != MsgType.HELLO:
                self.protocol_errors += 1
                continue
            self.frames_received += 1
            if isinstance(message, riglink.Telemetry):
                self.last_telemetry_frame = message
                # The frame describes the device's state at its own timestamp: on the host's clock that is the
                # stamp plus the offset of the fastest frames, not the arrival (which a busy host may delay).
                arrival = self._clock()
                device_time = self._device_clock.observe(stamp_us=message.timestamp_us, arrival=arrival)
                self._receive_telemetry(Telemetry(
                    stamp=arrival,
                    right=cal.right.from_device(round(message.right * 1e6)),
                    left=cal.left.from_device(round(message.left * 1e6)),
                    measured=True, device_time=message.timestamp_us * 1e-6, roll=message.roll,
                    roll_rate=message.roll_rate, status=int(message.status),
                    sample_time=device_time + self._device_clock.offset))
            elif isinstance(message, riglink.StrokeEvent):
                device_time = message.device_time_us * 1e-6
                self._stroke_events.append(DeviceStrokeEvent(
                    stroke_id=message.stroke_id, kind=message.kind, code=message.code, device_time=device_time,
                    host_time=device_time + self._device_clock.offset, session=self.session))
            elif isinstance(message, riglink.Hello):
                # Only the answer a handshake waits for sets the session's version: a HELLO out of turn (line noise
                # with a valid CRC, a confused device) must not switch a running session's frames to another version.
                if self.device_hello is None and riglink.SUPPORTED_VERSIONS[0] <= message.version <= \
                        riglink.PROTOCOL_VERSION:
                    self.session_version = message.version  # the frames that follow speak it
                self.device_hello = message if self.device_hello is None else self.device_hello
            elif isinstance(message, riglink.ErrorReply):
                self.device_errors += 1
                self.last_error = message
                # Only for a frame sent after this session's HELLO: a reply to one sent before it is stale.
                after_hello = 0 < ((message.ref_seq - self._hello_seq) & 0xFFFF) < 0x8000
                if message.code == riglink.ErrorCode.NOT_ARMED and after_hello:
                    self._unarmed = True

    def _reset_parsers(self) -> None:
        self._reader.clear()

    def _parser_counters(self) -> tuple[int, int, int]:
        r = self._reader
        return (r.crc_errors, r.framing_errors + self.protocol_errors, r.bytes_dropped)
