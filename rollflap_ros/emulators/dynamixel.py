"""Dynamixel X-series servos on a pty (Protocol 2.0): Ping, Read, Write, Sync Read/Write, Bus Watchdog.

Bus Watchdog (address 98, as the X-series e-Manual describes it): with torque on and a value of 1..127, no instruction
packet on the bus for value x 20 ms sets it to -1 (0xFF); the servo stops where it is (goal := present position) and
its Goal Position is read-only (a Write of it is answered with a Data Range Error, a Sync Write of it ignored) until
0 is written to it.
"""

from __future__ import annotations

import argparse
import struct
from typing import Sequence

from rollflap_ros.base import checks
from rollflap_ros.emulators.pty_device import PtyDevice, common_arguments, run_from_command_line
from rollflap_ros.hardware import dynamixel
from rollflap_ros.hardware.dynamixel import (ADDR_BUS_WATCHDOG, ADDR_GOAL_POSITION, ADDR_PRESENT_POSITION,
                                             ADDR_TORQUE_ENABLE, BROADCAST_ID, BUS_WATCHDOG_ERROR, BUS_WATCHDOG_MAX,
                                             BUS_WATCHDOG_UNIT, ERROR_DATA_RANGE, Instruction, PacketReader)

__all__ = ["DynamixelEmulator", "main"]

MODEL_XL430_W250 = 1060
_ERR_INSTRUCTION = 0x02


class DynamixelEmulator(PtyDevice):
    """Emulated X-series servos sharing one bus.

    Parameters
    ----------
    ids
        Servo IDs on the bus.
    initial_position
        Present position at power-up, position units (2048 = centre).
    max_speed_units
        Slew of the present position toward the goal, units/s (0 = instant).
    **kwargs
        :class:`~rollflap_ros.emulators.pty_device.PtyDevice` parameters.

    Attributes
    ----------
    tables
        ``{id: control table bytearray}``.
    goal_log
        ``(perf_counter time, {id: goal})`` per Sync Write received (also the goals a tripped Bus Watchdog refused).
    watchdog_trips
        Times a Bus Watchdog fired (since construction).
    """

    def __init__(self, *, ids: Sequence[int] = (1, 2), initial_position: int = 2048,
                 max_speed_units: float = 0.0, model_number: int = MODEL_XL430_W250, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.ids = tuple(ids)
        self._initial = initial_position
        self._model = model_number
        self.max_speed_units = max_speed_units
        self.goal_log: list[tuple[float, dict[int, int]]] = []
        self.watchdog_trips = 0
        self.on_power_up()

    def on_power_up(self) -> None:
        self.reader = PacketReader()
        self.tables = {i: bytearray(256) for i in self.ids}
        self._exact = {}
        for dxl_id, table in self.tables.items():
            struct.pack_into("<HxxxxB", table, 0, self._model, 52)  # model number, firmware version
            struct.pack_into("<i", table, ADDR_PRESENT_POSITION, self._initial)
            struct.pack_into("<i", table, ADDR_GOAL_POSITION, self._initial)
            self._exact[dxl_id] = float(self._initial)
        self._last_tick = None
        self._last_packet: float | None = None

    def present(self, dxl_id: int) -> int:
        """Present position of ``dxl_id``, units."""
        return struct.unpack_from("<i", self.tables[dxl_id], ADDR_PRESENT_POSITION)[0]

    def goal(self, dxl_id: int) -> int:
        return struct.unpack_from("<i", self.tables[dxl_id], ADDR_GOAL_POSITION)[0]

    def torque(self, dxl_id: int) -> bool:
        return bool(self.tables[dxl_id][ADDR_TORQUE_ENABLE])

    def bus_watchdog(self, dxl_id: int) -> int:
        """Bus Watchdog register of ``dxl_id``: 0 off, 1..127 on (x 20 ms), -1 fired."""
        return struct.unpack_from("<b", self.tables[dxl_id], ADDR_BUS_WATCHDOG)[0]

    def _reply(self, dxl_id: int, *, error: int = 0, params: bytes = b"") -> None:
        self.send(dynamixel.status(dxl_id=dxl_id, error=error, params=params))

    def _write(self, dxl_id: int, address: int, data: bytes) -> int:
        """Apply a write; return the status error (0 = done)."""
        table = self.tables[dxl_id]
        if address == ADDR_GOAL_POSITION and table[ADDR_BUS_WATCHDOG] == BUS_WATCHDOG_ERROR:
            return ERROR_DATA_RANGE  # goal values are read-only after the Bus Watchdog fired
        if address == ADDR_BUS_WATCHDOG and data and not (data[0] <= BUS_WATCHDOG_MAX):
            return ERROR_DATA_RANGE
        # Goal writes are ignored with torque off, as on the real servo's EEPROM/RAM lock rules.
        if address == ADDR_GOAL_POSITION and not table[ADDR_TORQUE_ENABLE]:
            return 0
        table[address:address + len(data)] = data
        return 0

    def on_bytes(self, data: bytes, now: float) -> None:
        for packet in self.reader.feed(data):
            ins, params, target = packet.instruction, packet.params, packet.dxl_id
            if ins != Instruction.STATUS:
                self._last_packet = now
            addressed = [target] if target in self.tables else list(self.ids) if target == BROADCAST_ID else []
            if ins == Instruction.PING:
                for dxl_id in addressed:
                    self._reply(dxl_id, params=bytes(self.tables[dxl_id][0:2]) + bytes((self.tables[dxl_id][6],)))
            elif ins == Instruction.READ and target in self.tables:
                address, length = struct.unpack_from("<HH", params)
                self._reply(target, params=bytes(self.tables[target][address:address + length]))
            elif ins == Instruction.WRITE and addressed:
                address = struct.unpack_from("<H", params)[0]
                errors = {dxl_id: self._write(dxl_id, address, params[2:]) for dxl_id in addressed}
                if target != BROADCAST_ID:
                    self._reply(target, error=errors[target])
            elif ins == Instruction.SYNC_WRITE:
                address, length = struct.unpack_from("<HH", params)
                goals = {}
                for offset in range(4, len(params) - length + 1, length + 1):
                    dxl_id, chunk = params[offset], params[offset + 1:offset + 1 + length]
                    if dxl_id in self.tables:
                        self._write(dxl_id, address, chunk)
                        if address == ADDR_GOAL_POSITION and length == 4:
                            goals[dxl_id] = struct.unpack("<i", chunk)[0]
                self.goal_log.append((now, goals))
            elif ins == Instruction.SYNC_READ:
                address, length = struct.unpack_from("<HH", params)
                for dxl_id in params[4:]:
                    if dxl_id in self.tables:
                        self._reply(dxl_id, params=bytes(self.tables[dxl_id][address:address + length]))
            elif target in self.tables:
                self._reply(target, error=_ERR_INSTRUCTION)

    def on_tick(self, now: float) -> None:
        elapsed = 0.0 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        for dxl_id, table in self.tables.items():
            if not table[ADDR_TORQUE_ENABLE]:
                continue
            watchdog = table[ADDR_BUS_WATCHDOG]
            if (1 <= watchdog <= BUS_WATCHDOG_MAX and self._last_packet is not None
                    and now - self._last_packet > watchdog * BUS_WATCHDOG_UNIT):
                table[ADDR_BUS_WATCHDOG] = BUS_WATCHDOG_ERROR
                self.watchdog_trips += 1
                struct.pack_into("<i", table, ADDR_GOAL_POSITION, int(round(self._exact[dxl_id])))  # stops here
            goal, exact = self.goal(dxl_id), self._exact[dxl_id]
            if self.max_speed_units <= 0:
                exact = float(goal)
            else:
                step = self.max_speed_units * elapsed
                exact += max(-step, min(step, goal - exact))
            self._exact[dxl_id] = exact
            struct.pack_into("<i", table, ADDR_PRESENT_POSITION, int(round(exact)))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common_arguments(parser)
    parser.add_argument("--ids", type=int, nargs="+", default=[1, 2], help="servo IDs on the bus")


def build(args: argparse.Namespace) -> DynamixelEmulator:
    if len(set(args.ids)) != len(args.ids):
        checks.fail("--ids", "different IDs", args.ids)
    for dxl_id in args.ids:
        checks.within("--ids", dxl_id, 0, dynamixel.MAX_ID)
    return DynamixelEmulator(port=args.port, ids=args.ids)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m rollflap_ros.emulators.dynamixel``: serve emulated Dynamixel servos."""
    run_from_command_line(argv=argv, description=__doc__, add_arguments=add_arguments, build=build,
                          argv_description="Dynamixel emulator")


if __name__ == "__main__":
    main()
