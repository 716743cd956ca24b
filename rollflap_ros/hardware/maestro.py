"""Pololu Maestro serial codec: compact and Pololu protocols, optional CRC-7.

Targets are in quarter-microseconds of pulse width (1500 us = 6000); 0 stops the pulses on a
channel. Data bytes carry 7 bits, so 14-bit values are sent low 7 bits first.

Host side: the ``*_cmd`` functions build command packets; :func:`decode_u16` reads the 2-byte
replies of Get Position and Get Errors. Device side (the emulator): :class:`CommandParser` turns
a byte stream back into :class:`Command` objects.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Sequence

from rollflap_ros.base import checks
from rollflap_ros.hardware.crc import crc7

__all__ = [
    "DEFAULT_DEVICE_NUMBER",
    "MAX_TARGET",
    "Command",
    "CommandParser",
    "Encoder",
    "MaestroError",
    "Op",
    "decode_errors",
    "decode_u16",
]

DEFAULT_DEVICE_NUMBER = 12
MAX_TARGET = 0x3FFF
POLOLU_START = 0xAA


class Op(enum.IntEnum):
    """Compact-protocol command bytes (the Pololu protocol sends ``op & 0x7F``)."""

    SET_TARGET = 0x84
    SET_SPEED = 0x87
    SET_ACCELERATION = 0x89
    GET_POSITION = 0x90
    SET_MULTIPLE_TARGETS = 0x9F
    GET_ERRORS = 0xA1
    GO_HOME = 0xA2


class MaestroError(enum.IntFlag):
    """Bits of the Get Errors reply (Maestro user's guide, section 4.e)."""

    SERIAL_SIGNAL = 1 << 0
    SERIAL_OVERRUN = 1 << 1
    SERIAL_BUFFER_FULL = 1 << 2
    SERIAL_CRC = 1 << 3
    SERIAL_PROTOCOL = 1 << 4
    SERIAL_TIMEOUT = 1 << 5  # no command within the configured timeout: servos went home
    SCRIPT_STACK = 1 << 6
    SCRIPT_CALL_STACK = 1 << 7
    SCRIPT_PROGRAM_COUNTER = 1 << 8


# Data bytes that follow each op, before any Set-Multiple-Targets pairs.
_FIXED_DATA = {
    Op.SET_TARGET: 3,
    Op.SET_SPEED: 3,
    Op.SET_ACCELERATION: 3,
    Op.GET_POSITION: 1,
    Op.SET_MULTIPLE_TARGETS: 2,
    Op.GET_ERRORS: 0,
    Op.GO_HOME: 0,
}


def _u14(value: int, what: str) -> bytes:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_TARGET:
        checks.fail(f"Maestro: {what}", f"an integer in 0..{MAX_TARGET}", value)
    return bytes((value & 0x7F, (value >> 7) & 0x7F))


def _channel(channel: int) -> int:
    if isinstance(channel, bool) or not isinstance(channel, int) or not 0 <= channel <= 23:
        checks.fail("Maestro: channel", "an integer in 0..23", channel)
    return channel


@dataclass(frozen=True)
class Encoder:
    """Builds Maestro command packets.

    Parameters
    ----------
    protocol
        ``"compact"`` (``op, data...``) or ``"pololu"`` (``0xAA, device, op & 0x7F, data...``).
    device_number
        Pololu-protocol device number, 0..127 (default 12).
    crc
        Append the CRC-7 byte (only if CRC is enabled in the Maestro's serial settings).
    """

    protocol: str = "compact"
    device_number: int = DEFAULT_DEVICE_NUMBER
    crc: bool = False

    def __post_init__(self) -> None:
        if self.protocol not in ("compact", "pololu"):
            checks.fail("Maestro: protocol", "'compact' or 'pololu'", self.protocol)
        if not 0 <= self.device_number <= 127:
            checks.fail("Maestro: device_number", "0..127", self.device_number)

    def packet(self, op: Op, data: bytes = b"") -> bytes:
        """Frame one command: protocol header, data bytes, optional CRC-7."""
        head = bytes((op,)) if self.protocol == "compact" else bytes(
            (POLOLU_START, self.device_number, op & 0x7F))
        body = head + data
        return body + bytes((crc7(body),)) if self.crc else body

    def set_target(self, *, channel: int, target: int) -> bytes:
        """Set Target; ``target`` in quarter-microseconds (0 = stop pulses)."""
        return self.packet(Op.SET_TARGET, bytes((_channel(channel),)) + _u14(target, "target"))

    def set_multiple_targets(self, *, first_channel: int, targets: Sequence[int]) -> bytes:
        """Set Multiple Targets on consecutive channels (Mini Maestro 12/18/24 only)."""
        if not 1 <= len(targets) <= 24 or first_channel + len(targets) > 24:
            raise ValueError(f"Maestro: {len(targets)} targets from channel {first_channel} do not fit 24 channels")
        data = bytes((len(targets), _channel(first_channel)))
        return self.packet(Op.SET_MULTIPLE_TARGETS, data + b"".join(_u14(t, "target") for t in targets))

    def set_speed(self, *, channel: int, speed: int) -> bytes:
        """Set Speed; ``speed`` in (0.25 us)/(10 ms), 0 = unlimited."""
        return self.packet(Op.SET_SPEED, bytes((_channel(channel),)) + _u14(speed, "speed"))

    def set_acceleration(self, *, channel: int, acceleration: int) -> bytes:
        """Set Acceleration; in (0.25 us)/(10 ms)/(80 ms), 0..255, 0 = unlimited."""
        if not 0 <= acceleration <= 255:
            checks.fail("Maestro: acceleration", "0..255", acceleration)
        return self.packet(Op.SET_ACCELERATION, bytes((_channel(channel),)) + _u14(acceleration, "acceleration"))

    def get_position(self, *, channel: int) -> bytes:
        """Get Position; the reply is 2 bytes, the *commanded* pulse in quarter-us."""
        return self.packet(Op.GET_POSITION, bytes((_channel(channel),)))

    def get_errors(self) -> bytes:
        """Get Errors; the reply is 2 bytes of :class:`MaestroError` bits, cleared by reading."""
        return self.packet(Op.GET_ERRORS)

    def go_home(self) -> bytes:
        """Go Home: every channel to its configured home (or off)."""
        return self.packet(Op.GO_HOME)


def decode_u16(reply: bytes) -> int:
    """Decode a 2-byte little-endian reply (Get Position, Get Errors)."""
    if len(reply) != 2:
        raise ValueError(f"Maestro: a reply is 2 bytes, got {len(reply)}")
    return reply[0] | (reply[1] << 8)


def decode_errors(reply: bytes) -> MaestroError:
    """Decode a Get Errors reply into flags (unknown high bits are kept as their value)."""
    return MaestroError(decode_u16(reply))


@dataclass(frozen=True)
class Command:
    """One decoded command (device side).

    Attributes
    ----------
    op
        The compact-protocol op, whichever protocol carried it.
    channel
        First channel, or None for commands without one.
    values
        14-bit values: one for Set Target/Speed/Acceleration, one per channel for Set Multiple.
    device_number
        Pololu-protocol device number, None for compact.
    """

    op: Op
    channel: int | None = None
    values: tuple[int, ...] = field(default_factory=tuple)
    device_number: int | None = None


class CommandParser:
    """Incremental device-side parser of Maestro commands.

    A byte with the MSB set always starts a new packet, so a truncated packet is dropped when the
    next command byte arrives (counted as a protocol error, as the Maestro does).

    Attributes
    ----------
    protocol_errors
        Truncated packets, data bytes outside a packet, unknown ops.
    crc_errors
        Packets whose CRC-7 byte did not match (only with ``crc=True``).
    """

    def __init__(self, *, crc: bool = False) -> None:
        self._crc = crc
        self._buf = bytearray()
        self.protocol_errors = 0
        self.crc_errors = 0

    def _needed(self) -> int | None:
        """Total packet length for the buffered start, or None if not known yet."""
        buf = self._buf
        offset = 0
        if buf[0] == POLOLU_START:
            if len(buf) < 3:
                return None
            offset = 2
            op_byte = buf[2] | 0x80
        else:
            op_byte = buf[0]
        try:
            op = Op(op_byte)
        except ValueError:
            return -1
        length = offset + 1 + _FIXED_DATA[op]
        if op is Op.SET_MULTIPLE_TARGETS:
            if len(buf) < offset + 2:
                return None
            length += 2 * buf[offset + 1]
        return length + (1 if self._crc else 0)

    def feed(self, data: bytes) -> list[Command]:
        """Consume bytes; return the complete, valid commands they finish."""
        commands: list[Command] = []
        for byte in data:
            if byte & 0x80:
                if self._buf:
                    self.protocol_errors += 1
                self._buf = bytearray((byte,))
            elif not self._buf:
                self.protocol_errors += 1
                continue
            else:
                self._buf.append(byte)
            needed = self._needed()
            if needed == -1:
                self.protocol_errors += 1
                self._buf.clear()
            elif needed is not None and len(self._buf) == needed:
                command = self._decode(bytes(self._buf))
                self._buf.clear()
                if command is not None:
                    commands.append(command)
        return commands

    def _decode(self, packet: bytes) -> Command | None:
        if self._crc:
            packet, check = packet[:-1], packet[-1]
            if crc7(packet) != check:
                self.crc_errors += 1
                return None
        device = None
        if packet[0] == POLOLU_START:
            device, packet = packet[1], bytes((packet[2] | 0x80,)) + packet[3:]
        op = Op(packet[0])
        data = packet[1:]
        if op in (Op.GET_ERRORS, Op.GO_HOME):
            return Command(op=op, device_number=device)
        if op is Op.GET_POSITION:
            return Command(op=op, channel=data[0], device_number=device)
        if op is Op.SET_MULTIPLE_TARGETS:
            pairs = data[2:]
            values = tuple(pairs[i] | (pairs[i + 1] << 7) for i in range(0, len(pairs), 2))
            return Command(op=op, channel=data[1], values=values, device_number=device)
        return Command(op=op, channel=data[0], values=(data[1] | (data[2] << 7),), device_number=device)
