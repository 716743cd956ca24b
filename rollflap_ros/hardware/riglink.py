"""The rig microcontroller link: framed binary messages with CRC-16 (see docs/rig-protocol.md).

Frame (all integers little-endian)::

    A5 5A | version u8 | type u8 | seq u16 | length u8 | payload (length bytes) | crc u16

The CRC is :func:`~rollflap_ros.hardware.crc.crc16` (poly 0x8005, init 0) over everything from
the first sync byte to the end of the payload; covering the non-zero sync bytes means leading
zeros cannot slip past the zero initial value. Angles travel as int32 micro-radians, rates as
int32 micro-radians per second, the device clock as uint64 microseconds, the host's sample time of a
SETPOINT as uint32 microseconds of the host's monotonic clock (wrapping every 2**32 us, 71.6 min).

This is protocol version 3 (:data:`PROTOCOL_VERSION`): a v3 device plays whole strokes (STROKE, answered by
STROKE_EVENT reports on the device's clock); a v2 session (:data:`SUPPORTED_VERSIONS`) keeps the setpoint stream. The
HELLO layout is the same in every version, so each end can read the other's version; the session speaks the lower
of the two when both support it (docs/rig-protocol.md, "Versions").
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass
from typing import ClassVar, Union

from rollflap_ros.base import checks
from rollflap_ros.domain.stroke import ReturnStroke, Stroke
from rollflap_ros.hardware.crc import crc16
from rollflap_ros.model.kinematics import PROFILES

__all__ = [
    "MAX_PAYLOAD",
    "PROTOCOL_VERSION",
    "SYNC",
    "Ack",
    "ErrorCode",
    "ErrorReply",
    "Estop",
    "Frame",
    "FrameReader",
    "Heartbeat",
    "Hello",
    "Message",
    "MsgType",
    "Role",
    "SUPPORTED_VERSIONS",
    "Setpoint",
    "Status",
    "StrokeEventKind",
    "StrokeRefusal",
    "StrokeEvent",
    "StrokeFrame",
    "StrokeStop",
    "Telemetry",
    "decode_message",
    "host_time_us",
    "encode_frame",
    "frame_size",
]

SYNC = b"\xa5\x5a"
PROTOCOL_VERSION = 3  # v3: STROKE / STROKE_EVENT (v2: SETPOINT carries the host sample time; v1: none)
# The versions a session may speak: v2 keeps the setpoint stream; v1 (setpoints timed by arrival) is refused.
SUPPORTED_VERSIONS = (2, 3)
# Protocol v2's playout delay [s]: a SETPOINT is due this long after its host sample time on the device's clock
# (docs/rig-protocol.md, "Setpoint playout"), so the rig's state at a setpoint's instant is stamped this much later.
PLAYOUT_DELAY = 0.020
MAX_PAYLOAD = 64
# The farthest ahead of its own clock a v3 device schedules a stroke [s]; a start beyond is refused (TOO_EARLY), so a
# wrong clock estimate cannot leave a stroke pending for minutes.
MAX_STROKE_LEAD = 1.0
# Kinematics families on the wire (STROKE profile byte): their index in model.kinematics.PROFILES.
PROFILE_CODES = {name: code for code, name in enumerate(PROFILES)}
_HEAD = struct.Struct("<2sBBHB")
_CRC = struct.Struct("<H")
OVERHEAD = _HEAD.size + _CRC.size
_MICRO = 1e6


class MsgType(enum.IntEnum):
    HELLO = 0x01
    SETPOINT = 0x02
    TELEMETRY = 0x03
    HEARTBEAT = 0x04
    ESTOP = 0x05
    ACK = 0x06
    ERROR = 0x07
    STROKE = 0x08
    STROKE_EVENT = 0x09
    STROKE_STOP = 0x0A


class Role(enum.IntEnum):
    HOST = 0
    DEVICE = 1


class Status(enum.IntFlag):
    """TELEMETRY status bits."""

    ARMED = 1 << 0          # handshake done, setpoints accepted
    ESTOPPED = 1 << 1       # latched until the next HELLO
    WATCHDOG = 1 << 2       # no SETPOINT/HEARTBEAT within the device timeout: safe pose held
    SETPOINT_CLAMPED = 1 << 3  # the firmware's own limit check clamped the last setpoint
    ENCODER_FAULT = 1 << 4
    SERVO_FAULT = 1 << 5


class ErrorCode(enum.IntEnum):
    BAD_VERSION = 1
    UNKNOWN_TYPE = 2
    BAD_LENGTH = 3
    NOT_ARMED = 4
    ESTOPPED = 5
    BUSY = 6  # SETPOINT while a stroke is scheduled or playing (v3): ignored, the stroke goes on


class StrokeEventKind(enum.IntEnum):
    """What a STROKE_EVENT reports of a stroke (v3)."""

    STARTED = 1    # its first servo step, at the requested start instant
    FINISHED = 2   # the down-stroke's end
    RETURNED = 3   # the return stroke's end (only for a stroke with a return)
    REFUSED = 4    # not started: see the event's code (StrokeRefusal)
    ABORTED = 5    # cut short: see the event's code (StrokeRefusal)


class StrokeRefusal(enum.IntEnum):
    """Why a stroke was refused or aborted (the STROKE_EVENT code; 0 for the other kinds)."""

    NONE = 0
    LATE = 1          # the STROKE arrived after its start instant (or less than one servo period before it)
    BUSY = 2          # another stroke is scheduled or playing
    BAD_STROKE = 3    # a field out of the firmware's range (family, sweep, peak, duration)
    LIMITS = 4        # the stroke would leave the firmware's angle or speed limits
    ESTOPPED = 5      # e-stop latched (refused) or the e-stop cut it (aborted)
    NOT_ARMED = 6     # before the handshake
    WATCHDOG = 7      # the watchdog took the wings to the safe pose
    NEW_SESSION = 8   # a HELLO started a new session
    TOO_EARLY = 9     # its start is more than MAX_STROKE_LEAD ahead of the device's clock
    NOT_AT_START = 10  # the wings were not at the stroke-start pose at its start instant
    HOST_STOP = 11    # a STROKE_STOP came: the wings are held where they were at the event's instant


def _urad(value: float, what: str) -> int:
    if not math.isfinite(value):
        checks.fail(f"rig link: {what}", "finite", value)
    units = int(round(value * _MICRO))
    if not -(2**31) <= units < 2**31:
        raise ValueError(f"rig link: {what} = {value!r} does not fit int32 micro-units")
    return units


@dataclass(frozen=True)
class Hello:
    """Version handshake, sent by the host and answered by the device.

    Attributes
    ----------
    version
        Protocol version the sender speaks.
    role
        :class:`Role` of the sender.
    telemetry_rate_hz
        Host: requested TELEMETRY rate (0 = device default). Device: the rate it will send.
    device_id
        Device serial number (0 from the host).
    """

    version: int = PROTOCOL_VERSION
    role: Role = Role.HOST
    telemetry_rate_hz: int = 0
    device_id: int = 0
    TYPE: ClassVar[MsgType] = MsgType.HELLO
    _FMT: ClassVar[struct.Struct] = struct.Struct("<BBHI")

    def pack(self) -> bytes:
        return self._FMT.pack(self.version, self.role, self.telemetry_rate_hz, self.device_id)

    @classmethod
    def unpack(cls, payload: bytes) -> "Hello":
        version, role, rate, device_id = cls._FMT.unpack(payload)
        return cls(version, Role(role), rate, device_id)


def host_time_us(*, seconds: float) -> int:
    """The SETPOINT time field for host monotonic time ``seconds`` [s]: microseconds modulo 2**32.

    The device only ever uses differences of these stamps (unwrapped as signed 32-bit steps), so the
    wrap every 71.6 min and the host clock's arbitrary origin do not matter.
    """
    if not math.isfinite(seconds):
        checks.fail("rig link: host time", "finite", seconds)
    return int(round(seconds * _MICRO)) & 0xFFFFFFFF


@dataclass(frozen=True)
class Setpoint:
    """Wing setpoints, rad, down-stroke positive (sent as int32 micro-radians), and when the host sampled them.

    Attributes
    ----------
    right, left
        Wing setpoints, rad.
    host_time_us
        Host monotonic time the pair was sampled, us modulo 2**32 (:func:`host_time_us`). The device
        plays the pair at this time plus its estimate of the host-to-device clock offset plus its
        playout delay, so the jitter of the link no longer moves the wings in time.
    """

    right: float
    left: float
    host_time_us: int = 0
    TYPE: ClassVar[MsgType] = MsgType.SETPOINT
    _FMT: ClassVar[struct.Struct] = struct.Struct("<Iii")

    def pack(self) -> bytes:
        if not 0 <= self.host_time_us <= 0xFFFFFFFF:
            raise ValueError(f"rig link: host_time_us = {self.host_time_us!r} does not fit uint32")
        return self._FMT.pack(self.host_time_us, _urad(self.right, "right"), _urad(self.left, "left"))

    @classmethod
    def unpack(cls, payload: bytes) -> "Setpoint":
        t_us, right, left = cls._FMT.unpack(payload)
        return cls(right / _MICRO, left / _MICRO, t_us)


@dataclass(frozen=True)
class Telemetry:
    """Device state.

    Attributes
    ----------
    timestamp_us
        Device clock, microseconds since power-up.
    roll, roll_rate
        Roll-encoder angle (rad, REP 103: positive = right bank) and rate (rad/s).
    right, left
        Servo positions, rad, down-stroke positive.
    status
        :class:`Status` bits.
    setpoint_seq
        ``seq`` of the last SETPOINT the device applied.
    """

    timestamp_us: int
    roll: float
    roll_rate: float
    right: float
    left: float
    status: Status
    setpoint_seq: int
    TYPE: ClassVar[MsgType] = MsgType.TELEMETRY
    _FMT: ClassVar[struct.Struct] = struct.Struct("<QiiiiHH")

    def pack(self) -> bytes:
        return self._FMT.pack(
            self.timestamp_us, _urad(self.roll, "roll"), _urad(self.roll_rate, "roll_rate"),
            _urad(self.right, "right"), _urad(self.left, "left"), int(self.status), self.setpoint_seq)

    @classmethod
    def unpack(cls, payload: bytes) -> "Telemetry":
        t_us, roll, rate, right, left, status, seq = cls._FMT.unpack(payload)
        return cls(t_us, roll / _MICRO, rate / _MICRO, right / _MICRO, left / _MICRO,
                   Status(status), seq)


@dataclass(frozen=True)
class Heartbeat:
    """Keeps the device watchdog fed when no SETPOINT is due; empty payload."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT

    def pack(self) -> bytes:
        return b""

    @classmethod
    def unpack(cls, payload: bytes) -> "Heartbeat":
        if payload:
            raise struct.error("HEARTBEAT has no payload")
        return cls()


@dataclass(frozen=True)
class Estop:
    """Emergency stop: the device cuts servo power (latched until the next HELLO)."""

    reason: int = 0
    TYPE: ClassVar[MsgType] = MsgType.ESTOP
    _FMT: ClassVar[struct.Struct] = struct.Struct("<B")

    def pack(self) -> bytes:
        return self._FMT.pack(self.reason)

    @classmethod
    def unpack(cls, payload: bytes) -> "Estop":
        return cls(*cls._FMT.unpack(payload))


@dataclass(frozen=True)
class Ack:
    """Acknowledges a HELLO or ESTOP (by type and seq)."""

    acked_type: int
    acked_seq: int
    TYPE: ClassVar[MsgType] = MsgType.ACK
    _FMT: ClassVar[struct.Struct] = struct.Struct("<BH")

    def pack(self) -> bytes:
        return self._FMT.pack(self.acked_type, self.acked_seq)

    @classmethod
    def unpack(cls, payload: bytes) -> "Ack":
        return cls(*cls._FMT.unpack(payload))


@dataclass(frozen=True)
class ErrorReply:
    """The device refused a frame (:class:`ErrorCode`, seq of the refused frame)."""

    code: int
    ref_seq: int
    TYPE: ClassVar[MsgType] = MsgType.ERROR
    _FMT: ClassVar[struct.Struct] = struct.Struct("<BH")

    def pack(self) -> bytes:
        return self._FMT.pack(self.code, self.ref_seq)

    @classmethod
    def unpack(cls, payload: bytes) -> "ErrorReply":
        return cls(*cls._FMT.unpack(payload))


def _us(value: float, what: str) -> int:
    if not (math.isfinite(value) and 0.0 <= value):
        checks.fail(f"rig link: {what}", "finite and >= 0", value)
    units = int(round(value * _MICRO))
    if units >= 2**32:
        raise ValueError(f"rig link: {what} = {value!r} does not fit uint32 microseconds")
    return units


@dataclass(frozen=True)
class StrokeFrame:
    """One whole stroke for a v3 device to play on its own clock: the down-stroke and, if planned, its return.

    Attributes
    ----------
    stroke_id
        The host's number for this stroke (u16); the device's STROKE_EVENTs carry it.
    start_us
        Device clock [us] of the stroke's first instant (its t = 0), at least one servo period after the frame
        arrives and at most :data:`MAX_STROKE_LEAD` ahead of the device's clock.
    profile
        Kinematics family: "triangular" or "smooth" (:data:`PROFILE_CODES`).
    duration
        Down-stroke duration t_f [s].
    sweep_right, sweep_left
        Sweeps [rad], down-stroke positive, from the stroke-start pose (sent as int32 micro-radians).
    peak_right, peak_left
        Peak-speed times as fractions of the down-stroke, [0, 1] (sent as uint32 millionths).
    return_right, return_left
        Each wing's return duration [s]; 0 for no return (both 0: the wings hold the down-stroke's end pose).
    """

    stroke_id: int
    start_us: int
    profile: str
    duration: float
    sweep_right: float
    sweep_left: float
    peak_right: float
    peak_left: float
    return_right: float = 0.0
    return_left: float = 0.0
    TYPE: ClassVar[MsgType] = MsgType.STROKE
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HQBIiiIIII")

    @property
    def has_return(self) -> bool:
        return self.return_right > 0.0 or self.return_left > 0.0

    def strokes(self) -> tuple[Stroke, ReturnStroke | None]:
        """The down-stroke and its return (None without one) this frame describes, in the package's kinematics.

        Raises
        ------
        ValueError
            A field is out of the stroke's range (family, sweep, peak time, duration), named.
        """
        down = Stroke(profile=self.profile, sweep_right=self.sweep_right, sweep_left=self.sweep_left,
                      peak_right=self.peak_right, peak_left=self.peak_left, duration=self.duration)
        back = (ReturnStroke(profile=self.profile, sweep_right=self.sweep_right, sweep_left=self.sweep_left,
                             duration_right=self.return_right, duration_left=self.return_left)
                if self.has_return else None)
        return down, back

    def pack(self) -> bytes:
        if self.profile not in PROFILE_CODES:
            checks.fail("rig link: stroke profile", f"one of {sorted(PROFILE_CODES)}", self.profile)
        if not 0 <= self.start_us < 2**64:
            raise ValueError(f"rig link: stroke start_us = {self.start_us!r} does not fit uint64")
        peaks = []
        for what, value in (("peak_right", self.peak_right), ("peak_left", self.peak_left)):
            checks.fraction(f"rig link: {what}", value)
            peaks.append(int(round(value * _MICRO)))
        return self._FMT.pack(self.stroke_id & 0xFFFF, self.start_us, PROFILE_CODES[self.profile],
                              _us(self.duration, "stroke duration"), _urad(self.sweep_right, "sweep_right"),
                              _urad(self.sweep_left, "sweep_left"), *peaks,
                              _us(self.return_right, "return_right"), _us(self.return_left, "return_left"))

    @classmethod
    def unpack(cls, payload: bytes) -> "StrokeFrame":
        sid, start, code, dur, s_r, s_l, p_r, p_l, r_r, r_l = cls._FMT.unpack(payload)
        names = {v: k for k, v in PROFILE_CODES.items()}
        if code not in names:
            raise ValueError(f"unknown profile code {code}")
        return cls(sid, start, names[code], dur / _MICRO, s_r / _MICRO, s_l / _MICRO, p_r / _MICRO, p_l / _MICRO,
                   r_r / _MICRO, r_l / _MICRO)


@dataclass(frozen=True)
class StrokeStop:
    """Ends the stroke ``stroke_id`` now (v3): the device holds the wings where they are and answers with a
    STROKE_EVENT ABORTED (REFUSED if it had not started) of code HOST_STOP, stamped with the instant from which they
    are held; a stop for a stroke that is not scheduled or playing is answered the same way (the wings are held)."""

    stroke_id: int
    TYPE: ClassVar[MsgType] = MsgType.STROKE_STOP
    _FMT: ClassVar[struct.Struct] = struct.Struct("<H")

    def pack(self) -> bytes:
        return self._FMT.pack(self.stroke_id & 0xFFFF)

    @classmethod
    def unpack(cls, payload: bytes) -> "StrokeStop":
        return cls(*cls._FMT.unpack(payload))


@dataclass(frozen=True)
class StrokeEvent:
    """What a v3 device did with a stroke, and when on its own clock.

    Attributes
    ----------
    stroke_id
        The STROKE's ``stroke_id``.
    kind
        :class:`StrokeEventKind`.
    code
        :class:`StrokeRefusal` for REFUSED and ABORTED, else NONE; a code this host does not know is kept as its
        int (a newer firmware's reason is still an answer).
    device_time_us
        Device clock [us] of the event: the stroke's actual start, the down-stroke's or the return's end, the cut, or
        the refusal.
    """

    stroke_id: int
    kind: StrokeEventKind
    code: StrokeRefusal | int
    device_time_us: int
    TYPE: ClassVar[MsgType] = MsgType.STROKE_EVENT
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HBBQ")

    def pack(self) -> bytes:
        return self._FMT.pack(self.stroke_id & 0xFFFF, int(self.kind), int(self.code), self.device_time_us)

    @classmethod
    def unpack(cls, payload: bytes) -> "StrokeEvent":
        sid, kind, code, t_us = cls._FMT.unpack(payload)
        known = code in StrokeRefusal._value2member_map_
        return cls(sid, StrokeEventKind(kind), StrokeRefusal(code) if known else code, t_us)


Message = Union[Hello, Setpoint, Telemetry, Heartbeat, Estop, Ack, ErrorReply, StrokeFrame, StrokeEvent, StrokeStop]
_BY_TYPE = {cls.TYPE: cls for cls in (Hello, Setpoint, Telemetry, Heartbeat, Estop, Ack, ErrorReply, StrokeFrame,
                                      StrokeEvent, StrokeStop)}


def frame_size(message_type: MsgType) -> int:
    """Bytes on the wire for one frame of ``message_type``."""
    cls = _BY_TYPE[message_type]
    payload = cls._FMT.size if hasattr(cls, "_FMT") else 0
    return OVERHEAD + payload


def encode_frame(*, message: Message, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """Frame ``message`` with sequence number ``seq`` (taken modulo 2**16)."""
    payload = message.pack()
    head = _HEAD.pack(SYNC, version, message.TYPE, seq & 0xFFFF, len(payload))
    return head + payload + _CRC.pack(crc16(head + payload))


def decode_message(*, message_type: int, payload: bytes) -> Message:
    """Decode a payload of a known type.

    Raises
    ------
    ValueError
        Unknown type or a payload of the wrong length.
    """
    cls = _BY_TYPE.get(message_type)
    if cls is None:
        raise ValueError(f"rig link: unknown message type 0x{message_type:02x}")
    try:
        return cls.unpack(payload)
    except (struct.error, ValueError) as exc:
        raise ValueError(f"rig link: bad {cls.TYPE.name} payload ({len(payload)} bytes): {exc}") from exc


@dataclass(frozen=True)
class Frame:
    """One CRC-checked frame."""

    version: int
    type: int
    seq: int
    payload: bytes

    def message(self) -> Message:
        """Decode the payload (raises ValueError for an unknown type or wrong length)."""
        return decode_message(message_type=self.type, payload=self.payload)


class FrameReader:
    """Incremental frame reader: resynchronises on the sync bytes after garbage or bad frames.

    Attributes
    ----------
    crc_errors
        Candidate frames whose CRC did not match.
    framing_errors
        Impossible length fields after a sync word.
    bytes_dropped
        Bytes discarded while hunting for sync or skipping a bad frame's first byte.
    frames
        Valid frames returned.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.framing_errors = 0
        self.bytes_dropped = 0
        self.frames = 0

    def clear(self) -> None:
        """Forget buffered partial input (after a reconnect); counters are kept."""
        self._buf.clear()

    def _drop(self, count: int) -> None:
        del self._buf[:count]
        self.bytes_dropped += count

    def feed(self, data: bytes) -> list[Frame]:
        """Consume bytes; return the valid frames they complete, in order."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            start = buf.find(SYNC)
            if start < 0:
                self._drop(len(buf) - (1 if buf.endswith(SYNC[:1]) else 0))
                return out
            if start:
                self._drop(start)
            if len(buf) < _HEAD.size:
                return out
            _, version, msg_type, seq, length = _HEAD.unpack_from(buf)
            if length > MAX_PAYLOAD:
                self.framing_errors += 1
                self._drop(1)
                continue
            end = _HEAD.size + length
            if len(buf) < end + _CRC.size:
                return out
            if crc16(buf[:end]) != _CRC.unpack_from(buf, end)[0]:
                self.crc_errors += 1
                self._drop(1)
                continue
            out.append(Frame(version, msg_type, seq, bytes(buf[_HEAD.size:end])))
            self.frames += 1
            del buf[:end + _CRC.size]
