"""ROBOTIS Dynamixel Protocol 2.0 codec: packets, byte stuffing, CRC-16, incremental reader.

Packet on the wire::

    FF FF FD 00 | ID | LEN_L LEN_H | INSTRUCTION | PARAMS (stuffed) | CRC_L CRC_H

LEN counts the stuffed parameters + 3 (instruction + CRC). Inside the packet after the header,
``FF FF FD`` is sent as ``FF FF FD FD`` so the header never appears in a body. The CRC-16
(:func:`~rollflap_ros.hardware.crc.crc16`) covers the transmitted bytes from the first header
byte to the last parameter. Status packets carry instruction 0x55 and an error byte first.

Positions are X-series units, 4096 per turn; registers are little-endian.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

from rollflap_ros.base import checks
from rollflap_ros.hardware.crc import crc16

__all__ = [
    "ADDR_BUS_WATCHDOG",
    "ADDR_GOAL_POSITION",
    "ADDR_PRESENT_POSITION",
    "ADDR_TORQUE_ENABLE",
    "BROADCAST_ID",
    "HEADER",
    "Instruction",
    "Packet",
    "PacketReader",
    "BAUD_RATES",
    "build_packet",
    "check_baud",
    "ping",
    "read",
    "status",
    "stuff",
    "sync_read",
    "sync_read_present_position",
    "sync_write",
    "sync_write_goal_position",
    "unstuff",
    "write",
    "write_bus_watchdog",
    "write_torque_enable",
]

HEADER = b"\xff\xff\xfd\x00"
# Baud rates an X-series servo can be set to (its Baud Rate register, address 8); any other rate cannot reach it.
BAUD_RATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000)
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
ADDR_TORQUE_ENABLE = 64   # 1 byte
# Bus Watchdog (RAM, 1 byte, firmware v38+): 0 = off and clears a watchdog error, 1..127 = on, in units of 20 ms;
# the servo sets it to -1 (0xFF) when no instruction packet came for that long with torque on: it stops, and its goal
# values (Goal Position among them) are read-only until 0 is written (ROBOTIS e-Manual, X series control table).
ADDR_BUS_WATCHDOG = 98
BUS_WATCHDOG_UNIT = 0.02  # s per unit
BUS_WATCHDOG_MAX = 127
BUS_WATCHDOG_ERROR = 0xFF  # -1 as the register's byte
# Status packet error field (low 7 bits; bit 7 is the hardware alert flag).
ERROR_INSTRUCTION = 0x02
ERROR_DATA_RANGE = 0x04
ADDR_GOAL_POSITION = 116  # 4 bytes
ADDR_PRESENT_POSITION = 132  # 4 bytes
# The largest packet this project sends or reads is < 64 bytes; a corrupted length field must
# not make the reader wait for kilobytes before it resynchronises.
MAX_LENGTH = 256
_PATTERN = b"\xff\xff\xfd"


class Instruction(enum.IntEnum):
    """Protocol 2.0 instruction bytes."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    STATUS = 0x55


def check_baud(baud: int) -> int:
    """``baud`` if an X-series servo can run at it (:data:`BAUD_RATES`), else ValueError naming the rates."""
    if baud not in BAUD_RATES:
        raise ValueError(f"baud {baud} is not a Dynamixel X-series rate {BAUD_RATES}")
    return baud


def _id(value: int, *, broadcast: bool) -> int:
    if not isinstance(value, int) or not (0 <= value <= MAX_ID or (broadcast and value == BROADCAST_ID)):
        checks.fail("Dynamixel: ID", f"0..{MAX_ID}{' or 0xFE' if broadcast else ''}", value)
    return value


def stuff(body: bytes) -> bytes:
    """Insert ``FD`` after every ``FF FF FD`` in ``body`` (instruction + parameters)."""
    return body.replace(_PATTERN, _PATTERN + b"\xfd")


def unstuff(body: bytes) -> bytes:
    """Undo :func:`stuff`."""
    return body.replace(_PATTERN + b"\xfd", _PATTERN)


def build_packet(*, dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """Frame one packet: header, ID, length, stuffed instruction + params, CRC-16 (LE)."""
    _id(dxl_id, broadcast=True)
    body = stuff(bytes((instruction,)) + bytes(params))
    length = len(body) + 2
    if length > MAX_LENGTH:
        raise ValueError(f"Dynamixel: packet length {length} exceeds {MAX_LENGTH}")
    head = HEADER + struct.pack("<BH", dxl_id, length)
    crc = crc16(head + body)
    return head + body + struct.pack("<H", crc)


def ping(*, dxl_id: int) -> bytes:
    """Ping instruction; the status reply carries model number (u16) and firmware version."""
    return build_packet(dxl_id=dxl_id, instruction=Instruction.PING)


def read(*, dxl_id: int, address: int, length: int) -> bytes:
    """Read ``length`` bytes of the control table from ``address``."""
    return build_packet(dxl_id=_id(dxl_id, broadcast=False), instruction=Instruction.READ,
                        params=struct.pack("<HH", address, length))


def write(*, dxl_id: int, address: int, data: bytes) -> bytes:
    """Write ``data`` to the control table at ``address`` (a status reply follows unless broadcast)."""
    return build_packet(dxl_id=dxl_id, instruction=Instruction.WRITE,
                        params=struct.pack("<H", address) + bytes(data))


def write_torque_enable(*, dxl_id: int, enable: bool) -> bytes:
    """Write Torque Enable (address 64, 1 byte)."""
    return write(dxl_id=dxl_id, address=ADDR_TORQUE_ENABLE, data=bytes((1 if enable else 0,)))


def write_bus_watchdog(*, dxl_id: int, units: int) -> bytes:
    """Write Bus Watchdog (address 98, 1 byte): ``units`` x 20 ms, 1..127; 0 turns it off and clears its error."""
    if isinstance(units, bool) or not isinstance(units, int) or not 0 <= units <= BUS_WATCHDOG_MAX:
        checks.fail("Dynamixel: Bus Watchdog", f"an integer 0..{BUS_WATCHDOG_MAX} (x 20 ms)", units)
    return write(dxl_id=dxl_id, address=ADDR_BUS_WATCHDOG, data=bytes((units,)))


def sync_write(*, address: int, length: int, data: Mapping[int, bytes]) -> bytes:
    """Sync Write the same register (``length`` bytes at ``address``) on several IDs; no reply."""
    params = bytearray(struct.pack("<HH", address, length))
    for dxl_id, chunk in data.items():
        if len(chunk) != length:
            raise ValueError(f"Dynamixel: Sync Write data for ID {dxl_id} is {len(chunk)} bytes, expected {length}")
        params.append(_id(dxl_id, broadcast=False))
        params += chunk
    return build_packet(dxl_id=BROADCAST_ID, instruction=Instruction.SYNC_WRITE, params=bytes(params))


def sync_write_goal_position(*, positions: Mapping[int, int]) -> bytes:
    """Sync Write Goal Position (address 116, int32) for ``{id: position_units}``."""
    return sync_write(address=ADDR_GOAL_POSITION, length=4,
                      data={i: struct.pack("<i", p) for i, p in positions.items()})


def sync_read(*, address: int, length: int, ids: Sequence[int]) -> bytes:
    """Sync Read request; each ID answers with its own status packet, in the order given."""
    params = struct.pack("<HH", address, length) + bytes(_id(i, broadcast=False) for i in ids)
    return build_packet(dxl_id=BROADCAST_ID, instruction=Instruction.SYNC_READ, params=params)


def sync_read_present_position(*, ids: Sequence[int]) -> bytes:
    """Sync Read Present Position (address 132, int32)."""
    return sync_read(address=ADDR_PRESENT_POSITION, length=4, ids=ids)


def status(*, dxl_id: int, error: int = 0, params: bytes = b"") -> bytes:
    """Status packet (device side): error byte then parameters."""
    return build_packet(dxl_id=_id(dxl_id, broadcast=False), instruction=Instruction.STATUS,
                        params=bytes((error,)) + bytes(params))


@dataclass(frozen=True)
class Packet:
    """A received, CRC-checked, un-stuffed packet.

    Attributes
    ----------
    dxl_id
        Sender (status) or addressee (instruction).
    instruction
        Instruction byte (0x55 for a status packet).
    params
        Parameters after un-stuffing; for a status packet the error byte is removed.
    error
        Status error byte (bit 7 = hardware alert), None for instruction packets.
    """

    dxl_id: int
    instruction: int
    params: bytes
    error: int | None = None

    def position(self) -> int:
        """Decode a 4-byte signed position from a status reply's parameters."""
        if len(self.params) != 4:
            raise ValueError(f"Dynamixel: expected 4 position bytes, got {len(self.params)}")
        return struct.unpack("<i", self.params)[0]


class PacketReader:
    """Incremental Protocol 2.0 reader for either direction; resynchronises on the header.

    Attributes
    ----------
    crc_errors
        Candidate packets whose CRC did not match.
    framing_errors
        Impossible ID or length fields after a header.
    bytes_dropped
        Bytes discarded while hunting for a header or after a bad packet.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.framing_errors = 0
        self.bytes_dropped = 0

    def clear(self) -> None:
        """Forget buffered partial input (after a reconnect); counters are kept."""
        self._buf.clear()

    def _drop(self, count: int) -> None:
        del self._buf[:count]
        self.bytes_dropped += count

    def feed(self, data: bytes | Iterable[int]) -> list[Packet]:
        """Consume bytes; return the valid packets they complete, in order."""
        self._buf += bytes(data)
        packets: list[Packet] = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # Keep a possible partial header at the end.
                keep = next((k for k in (3, 2, 1) if buf.endswith(HEADER[:k])), 0)
                self._drop(len(buf) - keep)
                return packets
            if start:
                self._drop(start)
            if len(buf) < 7:
                return packets
            dxl_id = buf[4]
            length = buf[5] | (buf[6] << 8)
            if dxl_id in (0xFD, 0xFF) or not 3 <= length <= MAX_LENGTH:
                self.framing_errors += 1
                self._drop(1)
                continue
            total = 7 + length
            if len(buf) < total:
                return packets
            frame = bytes(buf[:total])
            if crc16(frame[:-2]) != (frame[-2] | (frame[-1] << 8)):
                self.crc_errors += 1
                self._drop(1)
                continue
            del buf[:total]
            body = unstuff(frame[7:-2])
            instruction = body[0]
            if instruction == Instruction.STATUS:
                if len(body) < 2:
                    self.framing_errors += 1
                    continue
                packets.append(Packet(dxl_id, instruction, body[2:], error=body[1]))
            else:
                packets.append(Packet(dxl_id, instruction, body[1:]))
