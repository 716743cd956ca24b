"""A Pololu Maestro on a pty: targets, speed limits, Get Position/Errors, serial timeout."""

from __future__ import annotations

import argparse
from typing import Sequence

from rollflap_ros.base import checks
from rollflap_ros.emulators.pty_device import PtyDevice, common_arguments, run_from_command_line
from rollflap_ros.hardware import maestro
from rollflap_ros.hardware.maestro import CommandParser, MaestroError, Op

__all__ = ["MaestroEmulator", "main"]

_CHANNELS = 24


class MaestroEmulator(PtyDevice):
    """Emulated Mini Maestro 24.

    Parameters
    ----------
    protocol_crc
        The device's "Enable CRC" setting.
    device_number
        Pololu-protocol device number it answers to.
    serial_timeout
        The device's serial timeout, s (0 = off): with no valid command for this long it sets
        error bit 5 and sends every channel home.
    home
        Home target per channel, quarter-us (0 = "off", the Maestro's default).
    **kwargs
        :class:`~rollflap_ros.emulators.pty_device.PtyDevice` parameters.

    Attributes
    ----------
    targets, positions
        Per channel, quarter-us. Positions follow targets at the channel's speed limit.
    log
        ``(perf_counter time, Command)`` of every valid command received (cleared by the caller).
    """

    def __init__(self, *, protocol_crc: bool = False, device_number: int = maestro.DEFAULT_DEVICE_NUMBER,
                 serial_timeout: float = 0.0, home: Sequence[int] | None = None, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._crc = protocol_crc
        self.device_number = device_number
        self.serial_timeout = serial_timeout
        self.home = list(home) if home is not None else [0] * _CHANNELS
        self.log: list[tuple[float, maestro.Command]] = []
        self.on_power_up()

    def on_power_up(self) -> None:
        self.parser = CommandParser(crc=self._crc)
        self.targets = list(self.home)
        self.positions = list(self.home)
        self.speeds = [0] * _CHANNELS
        self.errors = MaestroError(0)
        self._last_command = None
        self._last_tick = None

    def on_bytes(self, data: bytes, now: float) -> None:
        crc_before, proto_before = self.parser.crc_errors, self.parser.protocol_errors
        commands = self.parser.feed(data)
        if self.parser.crc_errors != crc_before:
            self.errors |= MaestroError.SERIAL_CRC
        if self.parser.protocol_errors != proto_before:
            self.errors |= MaestroError.SERIAL_PROTOCOL
        for command in commands:
            if command.device_number not in (None, self.device_number):
                continue
            self._last_command = now
            self.log.append((now, command))
            self._apply(command)

    def _apply(self, command: maestro.Command) -> None:
        op, channel, values = command.op, command.channel, command.values
        if op is Op.SET_TARGET:
            self.targets[channel] = values[0]
        elif op is Op.SET_MULTIPLE_TARGETS:
            for offset, value in enumerate(values):
                self.targets[channel + offset] = value
        elif op is Op.SET_SPEED:
            self.speeds[channel] = values[0]
        elif op is Op.GET_POSITION:
            self.send(bytes((self.positions[channel] & 0xFF, self.positions[channel] >> 8)))
        elif op is Op.GET_ERRORS:
            value = int(self.errors)
            self.errors = MaestroError(0)
            self.send(bytes((value & 0xFF, value >> 8)))
        elif op is Op.GO_HOME:
            self.targets = list(self.home)

    def on_tick(self, now: float) -> None:
        if self.serial_timeout and self._last_command is not None and now - self._last_command > self.serial_timeout:
            self.errors |= MaestroError.SERIAL_TIMEOUT
            self.targets = list(self.home)
            self._last_command = None
        elapsed = 0.0 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        for ch in range(_CHANNELS):
            target, position, speed = self.targets[ch], self.positions[ch], self.speeds[ch]
            if speed == 0 or target == 0 or position == 0:
                self.positions[ch] = target
            else:
                step = max(1, int(speed * elapsed / 0.01))  # speed unit: 0.25 us per 10 ms
                self.positions[ch] = position + max(-step, min(step, target - position))


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m rollflap_ros.emulators.maestro``: serve an emulated Maestro."""
    run_from_command_line(argv=argv, description=__doc__, add_arguments=add_arguments, build=build,
                          argv_description="Maestro emulator")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common_arguments(parser)
    parser.add_argument("--crc", action="store_true", help="expect a CRC-7 byte after each packet")
    parser.add_argument("--serial-timeout", type=float, default=0.0, help="serial timeout, s (0 = off)")


def build(args: argparse.Namespace) -> MaestroEmulator:
    checks.within("--serial-timeout", args.serial_timeout, 0.0, 3600.0, unit="s")
    return MaestroEmulator(port=args.port, protocol_crc=args.crc, serial_timeout=args.serial_timeout)


if __name__ == "__main__":
    main()
