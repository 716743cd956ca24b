"""Pololu Maestro backend: hobby servos, commanded positions only.

The Maestro cannot sense a hobby servo, so telemetry reports the commanded positions with
``measured=False``. Its own serial timeout (set in the Maestro Control Center, not over serial: no serial command
sets it, so the driver cannot configure it) is the hardware watchdog: when commands stop, the servos go home and
Get Errors reports bit 5.

Loss of the servos' true position (an e-stop, a serial timeout to an "off" home, a Maestro restart): Get Position
then reads 0 and the limiter keeps its last commanded position (see :meth:`MaestroBackend._handshake`). The
handshake also sets each channel's Set Speed from the calibration's ``max_speed``, so the Maestro itself limits
every move while its pulses are on.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from rollflap_ros.hardware import maestro
from rollflap_ros.hardware.backend import DeviceError, ServoBackend, Telemetry
from rollflap_ros.hardware.maestro import MaestroError, Op
from rollflap_ros.hardware.serial_link import SerialLink

__all__ = ["MaestroBackend"]


class MaestroBackend(ServoBackend):
    """Backend for a Pololu Maestro.

    Parameters
    ----------
    protocol, device_number, crc
        Passed to :class:`~rollflap_ros.hardware.maestro.Encoder`.
    multiple_targets
        Send both wings in one Set Multiple Targets (Mini Maestro 12/18/24, channels adjacent);
        otherwise two Set Target commands (Micro Maestro 6).
    **kwargs
        :class:`~rollflap_ros.hardware.backend.ServoBackend` parameters.

    Attributes
    ----------
    errors
        Maestro error bits OR-ed over every Get Errors reply since the handshake.
    """

    name = "maestro"
    provides_feedback = False

    def __init__(self, *, protocol: str = "compact", device_number: int = maestro.DEFAULT_DEVICE_NUMBER,
                 crc: bool = False, multiple_targets: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.encoder = maestro.Encoder(protocol=protocol, device_number=device_number, crc=crc)
        right, left = self.calibration.right.channel, self.calibration.left.channel
        if multiple_targets and abs(right - left) != 1:
            raise ValueError("MaestroBackend: multiple_targets needs adjacent channels for the two wings")
        self._multiple = multiple_targets
        self._pending: deque[Op] = deque()  # replies still owed, in request order
        self._rx = bytearray()
        self.errors = MaestroError(0)
        self._positions: dict[Op, list[int]] = {}
        self._requested_at = 0.0
        self._dropped = 0

    def _request(self, op: Op, packet: bytes) -> bytes:
        self._pending.append(op)
        self._requested_at = self._clock()
        return packet

    def _handshake(self, link: SerialLink) -> tuple[float | None, float | None]:
        cal = self.calibration
        self.errors = MaestroError(0)
        self._send(self._request(Op.GET_ERRORS, self.encoder.get_errors()))
        self._wait_for(link, lambda: not self._pending, "Get Errors reply")
        # The Maestro's own speed limit, in (0.25 us)/(10 ms), backs up the host limiter on the
        # device; 0 would mean "unlimited", so the floor is 1.
        for joint in cal.joints:
            speed = max(1, math.floor(joint.max_speed * joint.scale * 0.01))
            self._send(self.encoder.set_speed(channel=joint.channel, speed=min(speed, maestro.MAX_TARGET)))
        self._positions.clear()
        for joint in cal.joints:
            self._send(self._request(Op.GET_POSITION, self.encoder.get_position(channel=joint.channel)))
        self._wait_for(link, lambda: not self._pending, "Get Position reply")
        positions = self._positions.get(Op.GET_POSITION, [])
        self._positions.clear()
        if len(positions) != 2:
            raise DeviceError("maestro: Get Position replies lost")
        # Target 0 means "no pulses": after power-up, an e-stop or a serial timeout to an "off" home the servo is
        # unpowered and stays about where it was last sent, which the Maestro no longer knows. None keeps the
        # limiter's last commanded position (the safe pose before the first setpoint of this process), so the first
        # pulse is a limited step from there; the Maestro applies no speed limit to the first pulse after "off",
        # and starting from the safe pose instead made that first pulse a jump (0.83 rad in one 2 ms tick).
        return tuple(None if value == 0 else joint.from_device(value)
                     for joint, value in zip(cal.joints, positions))

    def _setpoint_bytes(self, right: int, left: int, *, sample_time: float) -> bytes:
        del sample_time  # the Maestro protocols have no time field: a target applies when it arrives
        cal = self.calibration
        self._receive_telemetry(Telemetry(stamp=self._clock(), right=cal.right.from_device(right),
                                          left=cal.left.from_device(left), measured=False,
                                          status=int(self.errors)))
        if self._multiple:
            pairs = sorted(((cal.right.channel, right), (cal.left.channel, left)))
            return self.encoder.set_multiple_targets(first_channel=pairs[0][0], targets=[t for _, t in pairs])
        return (self.encoder.set_target(channel=cal.right.channel, target=right)
                + self.encoder.set_target(channel=cal.left.channel, target=left))

    def _keepalive_bytes(self) -> bytes:
        if self._pending:
            if self._clock() - self._requested_at < self._silence_timeout:
                return b""  # one outstanding query at a time, so a silent device cannot pile them up
            self.timeouts += 1
            self._reset_parsers()
        return self._request(Op.GET_ERRORS, self.encoder.get_errors())

    def _estop_bytes(self) -> bytes:
        # Target 0 stops the pulses: a hobby servo without pulses stops driving.
        cal = self.calibration
        return (self.encoder.set_target(channel=cal.right.channel, target=0)
                + self.encoder.set_target(channel=cal.left.channel, target=0))

    def _handle_rx(self, data: bytes) -> None:
        self._rx += data
        while len(self._rx) >= 2:
            if not self._pending:
                # Bytes nobody asked for: line noise; drop them rather than misalign later replies.
                self._dropped += len(self._rx)
                self._rx.clear()
                return
            value = maestro.decode_u16(bytes(self._rx[:2]))
            del self._rx[:2]
            self.frames_received += 1
            op = self._pending.popleft()
            if op is Op.GET_ERRORS:
                if value:
                    self.device_errors += 1
                self.errors |= MaestroError(value)
            else:
                self._positions.setdefault(op, []).append(value)

    def _reset_parsers(self) -> None:
        self._pending.clear()
        self._rx.clear()

    def _parser_counters(self) -> tuple[int, int, int]:
        return (0, 0, self._dropped)
