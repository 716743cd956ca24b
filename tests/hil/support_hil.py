"""Helpers for the driver and hardware-in-the-loop tests: an emulated rig in a process of its own, and a client
that drives the ``driver`` lifecycle node over real DDS.

The rig emulator runs in a child process: its physics advances in 1 ms device steps against wall time, so a setpoint
delayed by the test process's GIL is a wing that stands still and then jumps (docs/measurements.md). In a process of
its own the emulator sees the driver's stream as the real rig's microcontroller would.

The emulated rig's servos are the firmware's setpoint playout
(:class:`~rollflap_ros.emulators.rig.StreamServo`, protocol v2): each setpoint is due 8 ms after the
driver's timestamp mapped to the rig's clock (offset: the fastest frame of the last second) and the wing moves in a
straight line between due setpoints, as the rig's firmware does (docs/rig-protocol.md). The tolerance the roll
tests use comes from measurements: see docs/measurements.md.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass

from device_process import ChildDevice
from rollflap_ros.emulators.rig import RigEmulator
from rollflap_ros.model.params import ModelParams


def _serve(conn, port: str, c_star: float, stroke_duration: float, i_star: float = 0.0,
           roll_noise: float = 0.0, noise_seed: int = 0) -> None:
    rig = RigEmulator(port=port, params=ModelParams(c_star=c_star, i_star=i_star), stroke_duration=stroke_duration)
    if roll_noise > 0.0:
        _add_encoder_noise(rig, stddev=roll_noise, seed=noise_seed)
    rig.start()
    conn.send(("ready", rig.pty_path))
    try:
        while True:
            command, args = conn.recv()
            if command == "recentre":
                rig.recentre()
                conn.send(True)
            elif command == "setpoints":  # from index args on: the lock is held briefly, the rig keeps real time
                with rig._lock:
                    log = rig.setpoint_log[args or 0:]
                conn.send([(t, sp.right, sp.left) for t, _, sp in log])
            elif command == "played":  # what the rig played itself (protocol v3), and where the stream took over
                with rig._lock:
                    conn.send((dict(rig.resumes), [frame for _, _, frame, _ in rig.stroke_log]))
            elif command == "playout":
                with rig._lock:
                    log, late = rig.playout_log[args or 0:], [servo.late for servo in rig.servos]
                conn.send(dict(log=log, late=late))
            elif command == "state":
                with rig._lock:
                    s = rig.sim.state
                    conn.send(dict(roll=s.roll, roll_rate=s.roll_rate, wings=tuple(rig.wings), steps=rig.steps,
                                   overruns=rig.overruns, status=int(rig.status), setpoints=len(rig.setpoint_log),
                                   late=sum(servo.late for servo in rig.servos)))
            elif command == "replug":  # args: None, or (wing angle [rad], timeout [s]) to wait for first
                if args is not None and not _wait_for_wings(rig, beyond=args[0], timeout=args[1]):
                    conn.send(None)
                    continue
                rig.replug()  # a device restart: the pty goes away and comes back, the rig powers up again
                with rig._lock:  # where the rig marked its power-up: the setpoints from there on came after it
                    conn.send(rig.session_starts[-1])
            elif command == "stop":
                conn.send(True)
                return
    finally:
        rig.stop()


def _wait_for_wings(rig: RigEmulator, *, beyond: float, timeout: float) -> bool:
    """Whether the rig's right or left wing got past ``beyond`` [rad] within ``timeout`` [s] (looked at every
    millisecond, the device's own step)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with rig._lock:
            if max(rig.wings) > beyond:
                return True
        time.sleep(0.001)
    return False


def _add_encoder_noise(rig: RigEmulator, *, stddev: float, seed: int) -> None:
    """White Gaussian noise [rad] on the roll angle of every TELEMETRY the emulated rig sends (its roll encoder);
    the physics, the roll rate and the wing angles are untouched."""
    import dataclasses
    import random

    from rollflap_ros.hardware import riglink

    rng, send = random.Random(seed), rig._send

    def noisy(message) -> None:
        if isinstance(message, riglink.Telemetry):
            message = dataclasses.replace(message, roll=message.roll + rng.gauss(0.0, stddev))
        send(message)

    rig._send = noisy


class RigProcess(ChildDevice):
    """:class:`RigEmulator` served from a child process at ``port`` (a symlink path), controlled over a pipe.

    ``c_star``, ``i_star``: the emulated prototype's model; ``roll_noise``: white noise [rad] on its roll encoder's
    reading (``noise_seed`` its seed)."""

    def __init__(self, port: str, *, c_star: float = 1.0, stroke_duration: float = 0.1, i_star: float = 0.0,
                 roll_noise: float = 0.0, noise_seed: int = 0) -> None:
        super().__init__(_serve, port, c_star, stroke_duration, i_star, roll_noise, noise_seed, name="rig")
        self.port = port
        self.wait_ready(20.0)
        assert os.path.exists(port)

    def _call(self, command: str, args=None):
        return self.call(command, args, timeout=10.0)

    def recentre(self) -> None:
        self._call("recentre")

    def setpoints(self, since: int = 0) -> list[tuple[float, float, float]]:
        """(arrival time [s], right [rad], left [rad]) of every SETPOINT the emulated rig applied, from number
        ``since`` on."""
        return self._call("setpoints", since)

    def played(self) -> tuple[dict, list]:
        """``resumes``: index into :meth:`setpoints` -> the wings [rad] when that SETPOINT came, the first after each
        stroke the rig played itself (protocol v3); and every STROKE it accepted (riglink.StrokeFrame), oldest
        first."""
        return self._call("played")

    def playout(self, since: int = 0) -> dict:
        """``log``: (device arrival, device due time) [s] of every SETPOINT from number ``since`` on; ``late``: per
        servo, how many came after their due time (protocol v2 playout, :class:`~rollflap_ros.emulators.rig.StreamServo`)."""
        return self._call("playout", since)

    def state(self) -> dict:
        return self._call("state")

    def replug(self, *, when_beyond: float | None = None, timeout: float = 20.0) -> int | None:
        """Restart the device: unplug, power up, plug in again (the port's link stays where it was); return the
        index into :meth:`setpoints` from which on every setpoint came after the restart (the emulator marks it at
        its power-up).

        With ``when_beyond`` [rad], the device restarts as soon as its right or left wing is past that angle (it
        watches its own wings: a test that polled them from here could be seconds late on a busy machine); None if
        that did not happen within ``timeout`` [s]."""
        if when_beyond is None:
            return self._call("replug")
        return self.call("replug", (when_beyond, timeout), timeout=timeout + 10.0)



@dataclass
class Wait:
    """Spin helper: ``Wait(node, executor)(predicate, timeout)``."""

    node: object
    executor: object

    def __call__(self, predicate, timeout: float) -> bool:
        from support import spin_until
        return spin_until(self.node, predicate, timeout=timeout, executor=self.executor)


def sleep_spinning(wait: Wait, seconds: float) -> None:
    """Spin for ``seconds`` (collectors keep collecting)."""
    wait(lambda: False, seconds)


def monotonic() -> float:
    return time.monotonic()
