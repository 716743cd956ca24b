"""Dynamixel Protocol 2.0 backend (X series): Sync Write goal positions, Sync Read present ones.

The bus is half-duplex: the host must not talk while servos answer. Each setpoint goes out as a
Sync Write followed by a Sync Read, and the next setpoint first waits (at most ``reply_timeout``)
for the previous Sync Read's status packets.

Bus Watchdog: the handshake sets each servo's Bus Watchdog (address 98) to ``bus_watchdog``, so when the host stops
talking (a crash, a pulled cable) the servos stop where they are, torque on, and refuse goal positions until a new
handshake clears the watchdog (writes 0). A pause of the host's own packets longer than half of it (a stalled
process) may have tripped it: the next :meth:`DynamixelBackend.poll` or setpoint re-handshakes first (a new device
session, the limiter restarted from the measured positions). An X-series servo has no watchdog that parks it.

E-stop: Torque Enable 0, broadcast. A handshake while the e-stop is latched (a reconnect) leaves the torque off;
only :meth:`~rollflap_ros.hardware.backend.ServoBackend.clear_estop` turns it on again.
"""

from __future__ import annotations

import math
import time
from typing import Any

from rollflap_ros.base import checks
from rollflap_ros.domain.limits import LimitedSetpoint
from rollflap_ros.hardware import dynamixel
from rollflap_ros.hardware.backend import DeviceError, ServoBackend, Telemetry
from rollflap_ros.hardware.dynamixel import Instruction, PacketReader
from rollflap_ros.hardware.serial_link import LinkState, SerialLink

__all__ = ["DynamixelBackend", "bus_watchdog_for"]


def bus_watchdog_for(*, stream_rate: float) -> float:
    """The Bus Watchdog [s] for a host streaming at ``stream_rate`` [Hz]: 0.5 s, or 4 stream periods if longer (the
    driver sends a packet every period, or every 50 ms keep-alive when idle), at most 2.54 s (127 x 20 ms)."""
    return min(dynamixel.BUS_WATCHDOG_MAX * dynamixel.BUS_WATCHDOG_UNIT, max(0.5, 4.0 / stream_rate))


class DynamixelBackend(ServoBackend):
    """Backend for two Dynamixel X-series servos (IDs from the calibration's ``channel``).

    Parameters
    ----------
    reply_timeout
        Longest wait for outstanding Sync Read replies before the next transmission, s.
    bus_watchdog
        Bus Watchdog the handshake sets, s: rounded up to 20 ms steps, at most 2.54 s; 0 leaves it off. It must be
        longer than the longest pause between the host's packets in normal streaming (a stream period, the
        keep-alive period).
    **kwargs
        :class:`~rollflap_ros.hardware.backend.ServoBackend` parameters.

    Attributes
    ----------
    model_numbers
        ``{id: model number}`` from the handshake's Ping replies.
    bus_watchdog_units
        What the handshake wrote to Bus Watchdog (x 20 ms), 0 if off; also 0 after a servo refused it (firmware
        before v38 has no Bus Watchdog).
    pause_rehandshakes
        Re-handshakes after a pause of the host's packets long enough to have tripped the Bus Watchdog.
    """

    name = "dynamixel"
    provides_feedback = True

    def __init__(self, *, reply_timeout: float = 0.005, bus_watchdog: float = 0.5, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not reply_timeout > 0:
            checks.fail("DynamixelBackend: reply_timeout", "> 0 s", reply_timeout)
        longest = dynamixel.BUS_WATCHDOG_MAX * dynamixel.BUS_WATCHDOG_UNIT
        if not (math.isfinite(bus_watchdog) and 0.0 <= bus_watchdog <= longest + 1e-9):
            checks.fail("DynamixelBackend: bus_watchdog", f"within [0, {longest:g}] s", bus_watchdog)
        self._reply_timeout = reply_timeout
        self._watchdog_wanted = min(dynamixel.BUS_WATCHDOG_MAX,
                                    math.ceil(bus_watchdog / dynamixel.BUS_WATCHDOG_UNIT - 1e-9))
        self.bus_watchdog_units = 0
        self.pause_rehandshakes = 0
        self._last_tx = -math.inf
        self._ids = tuple(joint.channel for joint in self.calibration.joints)
        self._reader = PacketReader()
        self._replies: dict[int, dynamixel.Packet] = {}
        self._positions: dict[int, int] = {}
        self._awaiting: set[int] = set()
        self._asked_at = 0.0
        self.model_numbers: dict[int, int] = {}

    def _exchange(self, link: SerialLink, packet: bytes, ids: tuple[int, ...], what: str, *, params: int,
                  allowed_error: int | None = None) -> bool:
        """Send ``packet`` and wait for every ID's status with ``params`` parameter bytes; False if one answered
        ``allowed_error``, DeviceError if one answered another error.

        A status of another length is a late answer to an earlier request (a keep-alive Sync Read in flight when the
        handshake began): it is not taken for this one's, which follows it.
        """
        self._replies.clear()
        self._send(packet)

        def answered(dxl_id: int) -> bool:
            reply = self._replies.get(dxl_id)
            return reply is not None and (len(reply.params) == params or bool(reply.error))

        self._wait_for(link, lambda: all(answered(i) for i in ids), what)
        accepted = True
        for dxl_id in ids:
            error = self._replies[dxl_id].error
            if error and allowed_error is not None and error & 0x7F == allowed_error:
                accepted = False
            elif error:
                raise DeviceError(f"dynamixel: ID {dxl_id} answered {what} with error 0x{error:02x}")
        return accepted

    def _handshake(self, link: SerialLink) -> tuple[float, float]:
        self._awaiting.clear()
        for dxl_id in self._ids:
            self._exchange(link, dynamixel.ping(dxl_id=dxl_id), (dxl_id,), f"Ping reply (ID {dxl_id})", params=3)
            params = self._replies[dxl_id].params
            if len(params) != 3:
                raise DeviceError(f"dynamixel: ID {dxl_id} Ping reply has {len(params)} parameters, expected 3")
            self.model_numbers[dxl_id] = params[0] | (params[1] << 8)
        # Bus Watchdog 0 first: it clears a watchdog that fired while the host was away (goals are read-only until
        # then). A servo without one (firmware < v38) refuses the address: it is left off, and said so.
        watchdog = self._watchdog_wanted
        for dxl_id in self._ids:
            if watchdog and not self._exchange(link, dynamixel.write_bus_watchdog(dxl_id=dxl_id, units=0), (dxl_id,),
                                               f"Bus Watchdog reply (ID {dxl_id})", params=0,
                                               allowed_error=dynamixel.ERROR_DATA_RANGE):
                watchdog = 0
        # With the e-stop latched (a reconnect) the torque stays off: turning it on would drive the servo back to a
        # goal it was given before the e-stop, at its own speed.
        for dxl_id in self._ids:
            self._exchange(link, dynamixel.write_torque_enable(dxl_id=dxl_id, enable=not self.estopped), (dxl_id,),
                           f"Torque Enable reply (ID {dxl_id})", params=0)
        for dxl_id in self._ids:
            if watchdog and not self._exchange(link, dynamixel.write_bus_watchdog(dxl_id=dxl_id, units=watchdog),
                                               (dxl_id,), f"Bus Watchdog reply (ID {dxl_id})", params=0,
                                               allowed_error=dynamixel.ERROR_DATA_RANGE):
                watchdog = 0
        self.bus_watchdog_units = watchdog
        self._positions.clear()
        self._exchange(link, dynamixel.sync_read_present_position(ids=self._ids), self._ids,
                       "Present Position replies", params=4)
        right, left = (joint.from_device(self._replies[joint.channel].position())
                       for joint in self.calibration.joints)
        return right, left

    def _settle_bus(self) -> None:
        link = self._require_link()
        while self._awaiting and link.state is LinkState.CONNECTED:
            if self._clock() - self._asked_at > self._reply_timeout:
                self.timeouts += 1
                self._awaiting.clear()
                return
            self._receive(link)
            if self._awaiting:
                time.sleep(0.0002)

    def _write_limited(self, limited: LimitedSetpoint, *, sample_time: float) -> None:
        self._settle_bus()
        super()._write_limited(limited, sample_time=sample_time)

    def _send(self, data: bytes) -> bool:
        sent = super()._send(data)
        if sent:
            self._last_tx = self._clock()
        return sent

    def _revive_after_pause(self) -> bool:
        """Re-handshake if the host's packets paused long enough to have tripped the Bus Watchdog; False if the
        re-handshake failed (the link is then marked down and reconnects)."""
        link = self._require_link()
        if not self.bus_watchdog_units or link.state is not LinkState.CONNECTED:
            return True
        pause = self._clock() - self._last_tx
        if pause <= 0.5 * self.bus_watchdog_units * dynamixel.BUS_WATCHDOG_UNIT:
            return True
        self.pause_rehandshakes += 1
        try:
            self.handshake()
        except DeviceError as exc:
            link.mark_down(f"handshake after a {pause:.3f} s pause (Bus Watchdog) failed: {exc}")
            return False
        return True

    def poll(self) -> None:
        """As :meth:`ServoBackend.poll`, re-handshaking first after a pause that may have tripped the Bus Watchdog."""
        if self._revive_after_pause():
            super().poll()

    def send_setpoints(self, *, right: float, left: float, dt: float,
                       sample_time: float | None = None) -> LimitedSetpoint:
        """As :meth:`ServoBackend.send_setpoints`, re-handshaking first after a pause that may have tripped the Bus
        Watchdog (the limiter then restarts from the measured positions)."""
        self._revive_after_pause()
        return super().send_setpoints(right=right, left=left, dt=dt, sample_time=sample_time)

    def _sync_read(self) -> bytes:
        self._awaiting = set(self._ids)
        self._asked_at = self._last_query = self._clock()
        return dynamixel.sync_read_present_position(ids=self._ids)

    def _setpoint_bytes(self, right: int, left: int, *, sample_time: float) -> bytes:
        del sample_time  # Protocol 2.0 has no time field: a goal position applies when it arrives
        goal = dynamixel.sync_write_goal_position(positions=dict(zip(self._ids, (right, left))))
        return goal + self._sync_read()

    def _keepalive_bytes(self) -> bytes:
        self._settle_bus()
        return self._sync_read()

    def _estop_bytes(self) -> bytes:
        # Broadcast: one packet reaches every servo and none answers, so it cannot collide.
        self._awaiting.clear()
        return dynamixel.write_torque_enable(dxl_id=dynamixel.BROADCAST_ID, enable=False)

    def _handle_rx(self, data: bytes) -> None:
        status_bits = 0
        for packet in self._reader.feed(data):
            if packet.instruction != Instruction.STATUS or packet.dxl_id not in self._ids:
                continue
            self.frames_received += 1
            self._replies[packet.dxl_id] = packet
            if packet.error:
                self.device_errors += 1
                status_bits |= packet.error
            if packet.dxl_id in self._awaiting and len(packet.params) == 4:
                self._awaiting.discard(packet.dxl_id)
                self._positions[packet.dxl_id] = packet.position()
        if all(i in self._positions for i in self._ids) and not self._awaiting:
            right, left = (joint.from_device(self._positions[joint.channel]) for joint in self.calibration.joints)
            self._receive_telemetry(Telemetry(stamp=self._clock(), right=right, left=left, measured=True,
                                              status=status_bits))
            self._positions.clear()

    def _reset_parsers(self) -> None:
        self._reader.clear()
        self._replies.clear()
        self._positions.clear()
        self._awaiting.clear()

    def _parser_counters(self) -> tuple[int, int, int]:
        r = self._reader
        return (r.crc_errors, r.framing_errors, r.bytes_dropped)
