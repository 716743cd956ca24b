"""Helpers for the driver and hardware-in-the-loop tests: an emulated rig in a process of its own, and a client
that drives the ``driver`` lifecycle node over real DDS.

Why the rig emulator runs in a child process: the emulator's physics advances in 1 ms device steps against wall
time, and a setpoint that arrives late is a wing that stands still and then jumps. Sharing the test process's GIL
with rclpy's executor and the collectors, setpoint arrival at the emulator jittered by p99 5 ms, max 24 ms (measured:
``RigEmulator.setpoint_log``), which by itself put the flown roll 10-30 % off the prediction. In a process of its
own the emulator sees the driver's stream as the real rig's microcontroller would.

The emulated rig's servos are the firmware's setpoint playout
(:class:`~rollflap_ros.hardware.rig_emulator.StreamServo`, protocol v2): each setpoint is due 8 ms after the
driver's timestamp mapped to the rig's clock (offset: the fastest frame of the last second) and the wing moves in a
straight line between due setpoints, as the rig's firmware does (docs/rig-protocol.md). The tolerance the roll
tests use comes from measurements: see tests/hil/test_hil_roll.py.
"""
from __future__ import annotations

import multiprocessing
import os
import time
from dataclasses import dataclass

from rollflap_ros.hardware.rig_emulator import RigEmulator
from rollflap_ros.model.params import ModelParams


def _serve(conn, port: str, c_star: float, stroke_duration: float) -> None:
    rig = RigEmulator(port=port, params=ModelParams(c_star=c_star), stroke_duration=stroke_duration)
    rig.start()
    conn.send(("ready", rig.pty_path))
    try:
        while True:
            command = conn.recv()
            if command == "recentre":
                rig.recentre()
                conn.send(True)
            elif command == "setpoints":
                with rig._lock:
                    log = [(t, sp.right, sp.left) for t, _, sp in rig.setpoint_log]
                conn.send(log)
            elif command == "playout":
                with rig._lock:
                    conn.send(dict(log=list(rig.playout_log), late=[servo.late for servo in rig.servos]))
            elif command == "state":
                with rig._lock:
                    s = rig.sim.state
                    conn.send(dict(roll=s.roll, roll_rate=s.roll_rate, wings=tuple(rig.wings), steps=rig.steps,
                                   overruns=rig.overruns, status=int(rig.status)))
            elif command == "replug":
                rig.replug()  # a device restart: the pty goes away and comes back, the rig powers up again
                conn.send(True)
            elif command == "stop":
                conn.send(True)
                return
    finally:
        rig.stop()


class RigProcess:
    """:class:`RigEmulator` served from a child process at ``port`` (a symlink path), controlled over a pipe."""

    def __init__(self, port: str, *, c_star: float = 1.0, stroke_duration: float = 0.1) -> None:
        self.port = port
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._proc = context.Process(target=_serve, args=(child, port, c_star, stroke_duration),
                                     daemon=True)
        self._proc.start()
        if not self._conn.poll(20.0):
            raise RuntimeError("rig emulator process did not start")
        kind, self.pty_path = self._conn.recv()
        assert kind == "ready" and os.path.exists(port)

    def _call(self, command: str):
        self._conn.send(command)
        if not self._conn.poll(10.0):
            raise RuntimeError(f"rig emulator process did not answer {command!r}")
        return self._conn.recv()

    def recentre(self) -> None:
        self._call("recentre")

    def setpoints(self) -> list[tuple[float, float, float]]:
        """(arrival time [s], right [rad], left [rad]) of every SETPOINT the emulated rig applied."""
        return self._call("setpoints")

    def playout(self) -> dict:
        """``log``: (device arrival, device due time) [s] of every SETPOINT; ``late``: per servo, how many came
        after their due time (protocol v2 playout, :class:`~rollflap_ros.hardware.rig_emulator.StreamServo`)."""
        return self._call("playout")

    def state(self) -> dict:
        return self._call("state")

    def replug(self) -> None:
        """Restart the device: unplug, power up, plug in again (the port's link stays where it was)."""
        self._call("replug")

    def stop(self) -> None:
        if self._proc.is_alive():
            try:
                self._call("stop")
            except (RuntimeError, OSError, EOFError):
                pass
            self._proc.join(5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(5.0)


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
