"""Helpers of the fault-injection suite: emulated devices in a process of their own that the test can unplug,
restart and make talk garbage, a test-side DDS peer, good and malformed inputs, and the checks every setpoint a
device received must pass.

Why the emulators run in a child process: their device loop (1 ms ticks, the rig's physics) must not share the test
process's GIL with rclpy, or a busy test makes the emulated device late, and a late device trips its own watchdog:
a fault the test did not inject. The child is controlled over a pipe (``DeviceProcess.call``).
"""
from __future__ import annotations

import math
import os
import struct
import time
from dataclasses import dataclass

from rollflap_ros.domain.stroke import motion_bounds
from rollflap_ros.hardware.calibration import Calibration, load_calibration
from device_process import ChildDevice
from support import REPO, Collector, spin_until

CAL_DIR = REPO / "launch_scripts" / "calibration"
CAL: dict[str, Calibration] = {name: load_calibration(CAL_DIR / f"{name}.yaml")
                               for name in ("rig", "maestro", "dynamixel")}
BAUD = {"rig": 1_000_000, "maestro": 115200, "dynamixel": 1_000_000}
WING_JOINTS = ("right_wing_flap", "left_wing_flap")
STATUSES = ("flown", "interrupted", "refused", "superseded")

# The session's controller_node runs here (conftest.controller): its node is CONTROLLER_NAMESPACE/roll_controller.
CONTROLLER_NAMESPACE = "/fault_controller"

# Floats that a message field may carry and a node must survive.
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0, -0.0, -1.0, 5e-324, 1.7976931348623157e308)


# ---- emulated devices in a child process ---------------------------------------------------------------------------

def _build(kind: str, port: str, options: dict):
    if kind == "rig":
        from rollflap_ros.emulators.rig import RigEmulator
        from rollflap_ros.model.params import ModelParams
        return RigEmulator(port=port, params=ModelParams(c_star=1.0), **options)
    if kind == "maestro":
        from rollflap_ros.emulators.maestro import MaestroEmulator
        return MaestroEmulator(port=port, **options)
    if kind == "dynamixel":
        from rollflap_ros.emulators.dynamixel import DynamixelEmulator
        return DynamixelEmulator(port=port, ids=(1, 2), **options)
    raise ValueError(kind)


def received_angles(kind: str, entry) -> tuple[float, float]:
    """(right, left) [rad] of one :meth:`DeviceProcess.received` entry (NaN for a channel the entry does not set)."""
    if kind == "rig":
        return entry[2], entry[3]
    targets = entry[1]
    return tuple(joint.from_device(targets[joint.channel]) if targets.get(joint.channel) else float("nan")
                 for joint in CAL[kind].joints)


def _wait_beyond(kind: str, emu, *, since: int, beyond: float, timeout: float) -> bool:
    """Whether a setpoint from index ``since`` of the device's log on put the right wing past ``beyond`` [rad] within
    ``timeout`` [s], looked at every millisecond in the device's own process."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with emu._lock:
            if kind == "rig" and emu.playing is not None and emu.wings[0] > beyond:  # a v3 rig plays it itself
                return True
            if any(received_angles(kind, e)[0] > beyond for e in _received(kind, emu)[since:]):
                return True
        time.sleep(0.001)
    return False


def _received(kind: str, emu) -> list:
    """Every setpoint the device took, in a picklable form (see :meth:`DeviceProcess.received`)."""
    if kind == "rig":
        return [(t, sp.host_time_us, sp.right, sp.left) for t, _, sp in emu.setpoint_log]
    if kind == "maestro":
        out = []
        for t, command in emu.log:
            if command.op.name == "SET_TARGET":
                out.append((t, {command.channel: command.values[0]}))
            elif command.op.name == "SET_MULTIPLE_TARGETS":
                out.append((t, {command.channel + k: v for k, v in enumerate(command.values)}))
        return out
    return [(t, dict(goals)) for t, goals in emu.goal_log]


def _state(kind: str, emu) -> dict:
    state = dict(plugged=emu.plugged, bytes_received=emu.bytes_received, bytes_sent=emu.bytes_sent,
                 bytes_not_sent=emu.bytes_not_sent)
    if kind == "rig":
        state.update(status=int(emu.status), wings=tuple(emu.wings), steps=emu.steps, seq_gaps=emu.seq_gaps,
                     setpoints=len(emu.setpoint_log))
    elif kind == "maestro":
        state.update(targets=list(emu.targets[:2]), errors=int(emu.errors), commands=len(emu.log))
    else:
        state.update(goals={i: emu.goal(i) for i in emu.ids}, torque={i: emu.torque(i) for i in emu.ids},
                     tables={i: bytes(emu.tables[i]) for i in emu.ids}, sync_writes=len(emu.goal_log),
                     bus_watchdog={i: struct.unpack_from("<b", emu.tables[i], 98)[0] for i in emu.ids})
    return state


def _serve(conn, kind: str, port: str, options: dict) -> None:
    emu = _build(kind, port, options)
    emu.start()
    conn.send(("ready", emu.pty_path))
    try:
        while True:
            command, args = conn.recv()
            if command == "stop":
                conn.send(True)
                return
            if command == "received":
                with emu._lock:
                    conn.send(_received(kind, emu))
            elif command == "state":
                with emu._lock:
                    conn.send(_state(kind, emu))
            elif command == "wait_beyond":  # args (since, beyond [rad], timeout [s]): mid-stroke yet?
                conn.send(_wait_beyond(kind, emu, since=args[0], beyond=args[1], timeout=args[2]))
            elif command == "played":  # rig: what it played itself (protocol v3), and where the stream took over
                with emu._lock:
                    conn.send((dict(emu.resumes), [frame for _, _, frame, _ in emu.stroke_log]))
            # A fault answers with the length of the device's log at the fault, taken under the device's lock: the
            # setpoints logged from that index on came after it (a driver that re-arms within a millisecond may
            # already stream by the time another command could ask).
            # With args (since, beyond [rad], timeout [s]) a fault waits, in this process, until the device took a
            # setpoint past ``beyond`` (an answer of None: it never did): mid-stroke, however loaded the test is.
            elif command in ("unplug", "restart") and args is not None \
                    and not _wait_beyond(kind, emu, since=args[0], beyond=args[1], timeout=args[2]):
                conn.send(None)
            elif command == "unplug":
                emu.unplug()
                with emu._lock:  # nothing can arrive on a pulled cable
                    conn.send(len(_received(kind, emu)))
            elif command == "replug":  # a USB device comes back: a new pty, the device powered up
                emu.replug()
                conn.send(True)
            elif command == "restart":  # the device resets in place, the port stays (a UART controller's reset)
                with emu._lock:
                    emu.on_power_up()
                    conn.send(len(_received(kind, emu)))
            elif command == "inject":  # bytes from the device to the host, as fast as the pty takes them
                sent = 0
                for chunk in args:
                    with emu._lock:
                        before = emu.bytes_sent
                        emu.send(chunk)
                        sent += emu.bytes_sent - before
                    time.sleep(0.0005)
                conn.send(sent)
            else:
                conn.send(ValueError(f"unknown command {command!r}"))
    finally:
        emu.stop()


class DeviceProcess(ChildDevice):
    """An emulated ``rig``, ``maestro`` or ``dynamixel`` device served on a pty (``port``, a stable symlink) from a
    child process."""

    def __init__(self, kind: str, port: str, **options) -> None:
        super().__init__(_serve, kind, str(port), options, name=kind)
        self.kind, self.port = kind, str(port)

    def wait_ready(self, timeout: float = 60.0) -> "DeviceProcess":
        first = self._pty_path is None
        super().wait_ready(timeout)
        assert not first or os.path.lexists(self.port), self.port  # later the test may have unplugged it
        return self

    def received(self) -> list:
        """rig: (arrival [s, CLOCK_MONOTONIC], host sample time [us], right [rad], left [rad]) per SETPOINT applied;
        maestro: (arrival, {channel: target [qus]}) per Set Target / Set Multiple Targets;
        dynamixel: (arrival, {id: goal}) per Sync Write."""
        return self.call("received")

    def state(self) -> dict:
        return self.call("state")

    def played(self) -> tuple[dict, list]:
        """rig: ``resumes`` (index into :meth:`received` -> the wings [rad] when that SETPOINT came, the first after
        each stroke the rig played itself) and every STROKE it accepted (riglink.StrokeFrame), oldest first."""
        return self.call("played")



# ---- what a device received must satisfy ---------------------------------------------------------------------------

@dataclass
class SetpointAudit:
    """What the check of a device's received setpoints found."""

    setpoints: int = 0
    angle_violations: int = 0
    speed_violations: int = 0
    worst_angle: str = ""
    worst_speed: str = ""

    def ok(self) -> bool:
        return self.angle_violations == 0 and self.speed_violations == 0


def audit_rig(received: list, *, cal: Calibration, resets: dict[int, tuple[float, float]] | None = None,
              max_step_time: float = 0.02, strokes: list = ()) -> SetpointAudit:
    """Angle and speed limits of every SETPOINT the emulated rig received, and of every stroke it played itself.

    ``strokes``: the STROKE frames (protocol v3) the rig accepted; each stroke and its return must stay inside the
    angle limits at speeds within the speed limit (sampled with the kinks, ``domain.stroke.motion_bounds``), and the
    first SETPOINT after each must be one limited step from where the rig's wings were (pass those in ``resets``).

    The speed check is exact: each frame carries the host time it was sampled at, and the driver's limiter allows
    at most ``max_speed * min(dt, max_step_time)`` between two ticks ``dt`` apart. ``resets`` maps indices into
    ``received`` to where the wings stood when that setpoint came (the device powered up, its watchdog parked the
    wings, a new driver took over): that setpoint must be one limited step from there. Index 0 defaults to the
    power-up pose (0, 0). µrad rounding on the wire is allowed for.
    """
    audit = SetpointAudit(setpoints=len(received))
    joints = cal.joints
    slack = 2.5e-6
    starts = {0: (0.0, 0.0), **(resets or {})}
    previous = None
    for index, (_, host_us, right, left) in enumerate(received):
        values = (right, left)
        for joint, value in zip(joints, values):
            if not (math.isfinite(value) and joint.min_angle - slack <= value <= joint.max_angle + slack):
                audit.angle_violations += 1
                audit.worst_angle = audit.worst_angle or f"#{index} {joint.name}={value!r}"
        if index in starts:
            reference, dt = starts[index], max_step_time
        else:
            reference = previous[1]
            dt = (((host_us - previous[0]) + 2**31) % 2**32 - 2**31) * 1e-6
            dt = min(max(dt, 0.0), max_step_time)
        for joint, value, before in zip(joints, values, reference):
            # The stamps are whole microseconds: the limiter's own dt may be up to 1 us longer than theirs.
            if abs(value - before) > joint.max_speed * (dt + 2e-6) + slack:
                audit.speed_violations += 1
                audit.worst_speed = audit.worst_speed or (
                    f"#{index} {joint.name}: {before:.6f} -> {value:.6f} rad in {dt * 1e3:.3f} ms "
                    f"(limit {joint.max_speed} rad/s)")
        previous = (host_us, values)
    for frame in strokes:
        audit.setpoints += 1
        stroke, back = frame.strokes()
        bounds = motion_bounds(stroke=stroke, return_stroke=back)
        for joint, low, high, speed in zip(joints, bounds.low, bounds.high, bounds.speed):
            if low < joint.min_angle - slack or high > joint.max_angle + slack:
                audit.angle_violations += 1
                audit.worst_angle = audit.worst_angle or f"stroke {frame.stroke_id} {joint.name} {low}..{high}"
            if speed > joint.max_speed * (1 + 1e-9):
                audit.speed_violations += 1
                audit.worst_speed = audit.worst_speed or f"stroke {frame.stroke_id} {joint.name} at {speed} rad/s"
    return audit


def audit_targets(received: list, *, cal: Calibration, reconnects: tuple[int, ...] = (),
                  slack_time: float = 0.03, max_step_time: float = 0.02) -> SetpointAudit:
    """Angle and speed limits of every target a Maestro (or goal a Dynamixel) received, in device units.

    These protocols carry no sample time, so consecutive targets are checked against their arrival times with
    ``slack_time`` for the link's jitter: |step| <= max_speed * (min(gap, max_step_time) + slack_time). Target 0 on a
    Maestro is "no pulses" (the e-stop) and is not an angle. At a reconnect (indices in ``reconnects``) the servo is
    where the last target before the loss left it: the first target after it must be one limited step from there,
    however long the link was down (issue 13, item 7).
    """
    audit = SetpointAudit()
    by_channel = {joint.channel: joint for joint in cal.joints}
    last: dict[int, tuple[float, int]] = {}
    after_reconnect: set[int] = set()  # channels whose next target is the first since a reconnect
    marks = sorted(reconnects)
    for index, (arrival, targets) in enumerate(received):
        while marks and marks[0] <= index:
            marks.pop(0)
            after_reconnect = set(by_channel)
        for channel, target in targets.items():
            joint = by_channel.get(channel)
            if joint is None or (cal.backend == "maestro" and target == 0):
                continue
            audit.setpoints += 1
            angle = joint.from_device(target)
            unit = 1.0 / joint.scale  # one device unit [rad]: rounding to device units
            if not joint.min_angle - unit <= angle <= joint.max_angle + unit:
                audit.angle_violations += 1
                audit.worst_angle = audit.worst_angle or f"#{index} {joint.name}={angle:.6f} rad ({target})"
            first = channel in after_reconnect
            after_reconnect.discard(channel)
            if channel in last:
                before_time, before = last[channel]
                if first:
                    allowed = joint.max_speed * max_step_time
                else:
                    allowed = joint.max_speed * (min(arrival - before_time, max_step_time) + slack_time)
                step = abs(angle - joint.from_device(before))
                if step > allowed + 2 * unit:
                    audit.speed_violations += 1
                    gap = "first target after a reconnect" if first else f"{(arrival - before_time) * 1e3:.1f} ms"
                    audit.worst_speed = audit.worst_speed or (
                        f"#{index} {joint.name}: {joint.from_device(before):.4f} -> {angle:.4f} rad ({gap}; "
                        f"allowed {allowed:.4f} rad at {joint.max_speed} rad/s)")
            last[channel] = (arrival, target)
    return audit


# ---- the test's own DDS peer ---------------------------------------------------------------------------------------

class Peer:
    """A node in the test process with its own executor: publishers, collectors, service calls."""

    def __init__(self, context, name: str) -> None:
        import rclpy

        self.node = rclpy.create_node(name, context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._clients = {}

    def collect(self, msg_type, topic: str, qos) -> Collector:
        collector = Collector()
        self.node.create_subscription(msg_type, topic, collector, qos)
        return collector

    def wait(self, predicate, timeout: float) -> bool:
        return spin_until(self.node, predicate, timeout=timeout, executor=self.executor)

    def sleep(self, seconds: float) -> None:
        self.wait(lambda: False, seconds)

    def client(self, srv_type, name: str):
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def call(self, srv_type, name: str, request, timeout: float = 20.0):
        """Call a service; None if no answer came within ``timeout``."""
        client = self.client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def endpoints(self, topic: str, *, publishers: bool) -> set[bytes]:
        infos = (self.node.get_publishers_info_by_topic(topic) if publishers
                 else self.node.get_subscriptions_info_by_topic(topic))
        return {bytes(info.endpoint_gid) for info in infos}

    def wait_new_endpoint(self, topic: str, *, publishers: bool, known: set[bytes], timeout: float = 20.0) -> bool:
        """Wait until an endpoint on ``topic`` shows up that is not in ``known`` (a restarted process's), then give
        discovery a moment to match it with this peer's own endpoints."""
        ok = self.wait(lambda: bool(self.endpoints(topic, publishers=publishers) - known), timeout)
        if ok:
            self.sleep(1.0)
        return ok

    def close(self) -> None:
        """Shut the executor down, then destroy the node (the order rclpy supports: see
        :meth:`hil.driver_client.DriverClient.close`)."""
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()


def reliable(depth: int = 100, *, keep_all: bool = False):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST)


# ---- inputs --------------------------------------------------------------------------------------------------------

def good_profile(command_id: int, *, duration: float = 0.1, sweeps=(1.2, 1.7), peaks=(0.5, 0.5)):
    """A DownstrokeProfile that describes a flyable stroke (fields only: rigs fly the sweeps and peak times)."""
    from rollflap_ros.msg import DownstrokeProfile

    return DownstrokeProfile(command_id=command_id, feasible=True, profile="triangular", c_star=1.0,
                             stroke_duration=duration, sweep_right=sweeps[0], sweep_left=sweeps[1],
                             peak_time_right=peaks[0], peak_time_left=peaks[1], requested_roll=0.1,
                             predicted_roll=0.1)


def joint_state(names, positions, **fields):
    from sensor_msgs.msg import JointState

    return JointState(name=list(names), position=list(positions), **fields)


def status_of(result) -> str:
    return result.status if hasattr(result, "status") else "flown"


def by_id(messages, attribute: str) -> dict[int, list]:
    out: dict[int, list] = {}
    for msg in messages:
        out.setdefault(getattr(msg, attribute), []).append(msg)
    return out


def diag_values(collector: Collector, name_part: str) -> dict[str, str]:
    """Key/values of the latest /diagnostics status whose name contains ``name_part`` ({} if none yet)."""
    for msg in reversed(collector.messages):
        for status in msg.status:
            if name_part in status.name:
                return {kv.key: kv.value for kv in status.values}
    return {}


def diag_level(collector: Collector, name_part: str) -> int:
    for msg in reversed(collector.messages):
        for status in msg.status:
            if name_part in status.name:
                level = status.level
                return level if isinstance(level, int) else int.from_bytes(level, "little")
    return -1


def wait_settled(wait, done, progress, *, quiet: float = 10.0, timeout: float = 90.0) -> bool:
    """Spin (``wait(predicate, seconds)``) until ``done()``, or until ``progress()`` (a count) has not moved for
    ``quiet`` s, or ``timeout``; return ``done()``. A node that will never answer costs ``quiet``, not ``timeout``."""
    deadline = time.monotonic() + timeout
    last, since = progress(), time.monotonic()
    while time.monotonic() < deadline and not done():
        wait(lambda: False, 0.1)
        now = progress()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since > quiet:
            break
    return done()


def wait_started(wait, process, predicate, timeout: float = 30.0) -> bool:
    """Spin until ``predicate()`` or the process exits; True if it is up (the predicate held)."""
    wait(lambda: predicate() or process.proc.poll() is not None, timeout)
    return process.proc.poll() is None and predicate()


def driver_answers(client, timeout: float = 20.0) -> bool:
    """Probe ``/driver/get_state`` until this driver process answers (after a restart the dead one's service may
    still be in the graph, and a request sent before the new server is matched would be lost)."""
    from lifecycle_msgs.srv import GetState

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if client.process.proc.poll() is not None:
            return False
        future = client._get.call_async(GetState.Request())
        client.executor.spin_until_future_complete(future, timeout_sec=2.0)
        if future.done():
            return True
        client._get.remove_pending_request(future)
    return False


def stream_while(client, right: float, left: float, predicate, timeout: float, period: float = 0.01) -> bool:
    """Stream the wing setpoint pair on /wing_commands every ``period`` s until ``predicate()`` or ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        client.stream(right, left)
        client.wait(lambda: False, period)
    return predicate()


def rig_wings_at(rig, pose, tolerance: float = 1e-3) -> bool:
    wings = rig.state()["wings"]
    return max(abs(a - b) for a, b in zip(wings, pose)) < tolerance


def device_wings(dev) -> tuple[float, float]:
    """Where the emulated device's wings are [rad]: the rig's servos, the Dynamixels' goals, the Maestro's targets."""
    state = dev.state()
    if dev.kind == "rig":
        return tuple(state["wings"])
    cal = CAL[dev.kind]
    if dev.kind == "dynamixel":
        return tuple(joint.from_device(state["goals"][joint.channel]) for joint in cal.joints)
    return tuple(joint.from_device(t) for joint, t in zip(cal.joints, state["targets"]))


def wings_at(dev, pose, tolerance: float = 2e-3) -> bool:
    return max(abs(a - b) for a, b in zip(device_wings(dev), pose)) < tolerance


def results_for(collector, command_id: int) -> list:
    return [r for r in collector.messages if r.command_id == command_id]
