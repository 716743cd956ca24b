"""Each backend against its emulator over a real pty: setpoints arrive, telemetry returns, faults."""

import os
import struct
import time
from pathlib import Path

import pytest
import serial

from rollflap_ros.emulators.dynamixel import DynamixelEmulator
from rollflap_ros.emulators.maestro import MaestroEmulator
from rollflap_ros.hardware import dynamixel
from rollflap_ros.hardware.backend import DeviceTimeout
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.hardware.dynamixel_backend import DynamixelBackend
from rollflap_ros.hardware.maestro import MaestroError, Op
from rollflap_ros.hardware.maestro_backend import MaestroBackend
from rollflap_ros.hardware.serial_link import LinkState
from tests.hardware.reference import wait_until

# Real time against an emulated device on a pty: runs with the DDS tests, at full priority (Makefile `test`).
pytestmark = pytest.mark.device

# The backends are tested with the fixture calibrations, whose numbers the expected device units are derived from
# (tests/hardware/fixtures/*.yaml headers); the example files are checked for validity in test_calibration.py, and
# must drive their backends too (test_example_calibrations_drive_their_backends).
EXAMPLES = Path(__file__).resolve().parents[2] / "launch_scripts" / "calibration"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


def cal(name):
    return load_calibration(FIXTURES / f"{name}.yaml")


def stream(backend, *, right, left, seconds, dt=0.005):
    """Send ``seconds / dt`` setpoints, ``dt`` apart: a count, not a wall-clock span, so that a loaded machine still
    sends every step the speed limit needs to reach the target (each step is limited with the ``dt`` given)."""
    for _ in range(round(seconds / dt)):
        backend.poll()
        backend.send_setpoints(right=right, left=left, dt=dt)
        time.sleep(dt)
    backend.poll()


@pytest.fixture
def maestro_pair():
    with MaestroEmulator() as emu:
        backend = MaestroBackend(calibration=cal("maestro"))
        backend.open(port=emu.port, baud=115200)
        yield backend, emu
        backend.close()


@pytest.fixture
def dynamixel_pair():
    with DynamixelEmulator(ids=(1, 2)) as emu:
        backend = DynamixelBackend(calibration=cal("dynamixel"))
        backend.open(port=emu.port, baud=1_000_000)
        yield backend, emu
        backend.close()


def test_maestro_setpoints_arrive_with_speed_set(maestro_pair):
    backend, emu = maestro_pair
    # Handshake set the hardware speed: floor(8 rad/s * 1909.86 * 0.01) = 152 (0.25 us)/(10 ms).
    assert emu.speeds[0] == emu.speeds[1] == 152
    stream(backend, right=0.5, left=0.5, seconds=0.4)
    assert wait_until(lambda: emu.targets[:2] == [6955, 5045])
    telemetry = backend.read_telemetry()
    assert telemetry.measured is False and telemetry.roll is None
    assert telemetry.right == pytest.approx(0.5, abs=1e-3)
    ops = {command.op for _, command in emu.log}
    assert Op.SET_MULTIPLE_TARGETS in ops and Op.GET_ERRORS in ops
    assert not backend.silent()


def test_maestro_reports_serial_timeout_bit():
    with MaestroEmulator(serial_timeout=0.05, home=[6000] * 24) as emu:
        backend = MaestroBackend(calibration=cal("maestro"), keepalive_period=10.0, silence_timeout=5.0)
        backend.open(port=emu.port, baud=115200)
        backend.send_setpoints(right=0.05, left=0.05, dt=0.01)
        assert wait_until(lambda: emu.targets[0] == 6000 + round(0.05 * 1909.86) or emu.errors)
        assert wait_until(lambda: bool(emu.errors & MaestroError.SERIAL_TIMEOUT))  # hardware watchdog fired
        assert emu.targets[0] == 6000  # ... and sent the servo home
        backend._send(backend._keepalive_bytes())
        assert wait_until(lambda: bool(backend.errors & MaestroError.SERIAL_TIMEOUT), step=backend.poll)
        backend.close()


def test_estop_latches(maestro_pair):
    backend, emu = maestro_pair
    stream(backend, right=0.2, left=0.2, seconds=0.1)
    backend.estop()
    assert wait_until(lambda: emu.targets[:2] == [0, 0])  # pulses stopped
    backend.send_setpoints(right=0.3, left=0.3, dt=0.01)
    time.sleep(0.05)
    assert emu.targets[:2] == [0, 0] and backend.estopped


def test_an_estop_survives_unplug_and_replug_until_it_is_cleared(maestro_pair):
    backend, emu = maestro_pair
    stream(backend, right=0.2, left=0.2, seconds=0.1)
    backend.estop()
    assert wait_until(lambda: emu.targets[:2] == [0, 0])
    emu.unplug()
    assert wait_until(lambda: backend.link_state is LinkState.DOWN,
                      step=lambda: (backend.poll(), backend.send_setpoints(right=0.3, left=0.3, dt=0.005)))
    emu.replug()  # the device comes back (a reboot, a cable): it must not start moving
    assert wait_until(lambda: backend.link_state is LinkState.CONNECTED, step=backend.poll, timeout=5.0)
    stream(backend, right=0.3, left=0.3, seconds=0.1)
    assert backend.estopped and emu.targets[:2] in ([0, 0], [])
    backend.clear_estop()
    stream(backend, right=0.3, left=0.3, seconds=0.2)
    assert not backend.estopped and emu.targets[0] > 0


def test_dynamixel_handshake_stream_and_feedback(dynamixel_pair):
    backend, emu = dynamixel_pair
    assert backend.model_numbers == {1: 1060, 2: 1060}
    assert emu.torque(1) and emu.torque(2)
    stream(backend, right=0.4, left=0.4, seconds=0.4)
    assert emu.goal(1) == 2048 + round(0.4 * 651.8986) and emu.goal(2) == 2048 - round(0.4 * 651.8986)
    assert wait_until(lambda: backend.read_telemetry() is not None and abs(backend.read_telemetry().right - 0.4) < 2e-3,
                      step=backend.poll)
    telemetry = backend.read_telemetry()
    assert telemetry.measured and telemetry.left == pytest.approx(0.4, abs=2e-3)
    stats = backend.stats()
    # A reply timeout is a wall-clock event (a loaded machine can make the emulator answer late, seen once in a CI
    # run): the link must stay clean (no CRC errors) and lose at most 1 in 20 replies, not none.
    assert stats.crc_errors == 0 and stats.frames_received > 10 and stats.timeouts <= stats.frames_sent / 20
    backend.estop()
    assert wait_until(lambda: not emu.torque(1) and not emu.torque(2))


def test_dynamixel_limiter_starts_from_the_measured_position():
    with DynamixelEmulator(ids=(1, 2), initial_position=2048 + 400) as emu:  # right at +0.614 rad
        backend = DynamixelBackend(calibration=cal("dynamixel"))
        backend.open(port=emu.port, baud=1_000_000)
        out = backend.send_setpoints(right=0.0, left=0.0, dt=0.01)  # 5 rad/s -> 0.05 rad step
        assert out.right == pytest.approx(400 / 651.8986 - 0.05, abs=1e-6) and out.rate_limited
        backend.close()


@pytest.mark.parametrize("pair", ["maestro_pair", "dynamixel_pair"])
def test_unplug_is_reported_and_replug_resumes(pair, request):
    backend, emu = request.getfixturevalue(pair)
    stream(backend, right=0.1, left=0.1, seconds=0.05)
    emu.unplug()
    assert wait_until(lambda: backend.link_state is LinkState.DOWN,
                      step=lambda: (backend.poll(), backend.send_setpoints(right=0.1, left=0.1, dt=0.005)))
    time.sleep(0.2)
    backend.poll()  # reconnect attempts fail while unplugged: backoff grows
    assert backend.link_state is LinkState.DOWN and backend._link.reconnect_attempts >= 1
    emu.replug()
    assert wait_until(lambda: backend.link_state is LinkState.CONNECTED, step=backend.poll, timeout=5.0)
    before = emu.bytes_received
    stream(backend, right=0.2, left=0.2, seconds=0.2)
    assert emu.bytes_received > before
    stats = backend.stats()
    assert stats.disconnects == 1 and stats.reconnects == 1


@pytest.mark.parametrize("emulator, backend_cls, name", [(MaestroEmulator, MaestroBackend, "maestro"),
                                                          (DynamixelEmulator, DynamixelBackend, "dynamixel")])
def test_silent_device(emulator, backend_cls, name):
    with emulator() as emu:
        emu.silent = True
        backend = backend_cls(calibration=cal(name), handshake_timeout=0.1)
        started = time.monotonic()
        with pytest.raises(DeviceTimeout, match="no .* within 0.1 s"):
            backend.open(port=emu.port, baud=115200)
        assert time.monotonic() - started < 1.0
        emu.silent = False
        backend.open(port=emu.port, baud=115200)
        assert not backend.silent()
        emu.silent = True  # goes quiet mid-stream
        assert wait_until(backend.silent, step=lambda: (backend.poll(),
                                                         backend.send_setpoints(right=0.0, left=0.0, dt=0.01)))
        emu.silent = False
        assert wait_until(lambda: not backend.silent(), step=lambda: (backend.poll(),
                                                                      backend.send_setpoints(right=0.0, left=0.0, dt=0.01)))
        backend.close()


def test_open_missing_port_names_it(tmp_path):
    backend = MaestroBackend(calibration=cal("maestro"))
    with pytest.raises(serial.SerialException, match="nowhere"):
        backend.open(port=str(tmp_path / "nowhere"), baud=115200)


@pytest.mark.parametrize("emulator, backend_cls, name, baud", [
    (MaestroEmulator, MaestroBackend, "maestro", 115200),
    (DynamixelEmulator, DynamixelBackend, "dynamixel", 1_000_000)])
def test_example_calibrations_drive_their_backends(emulator, backend_cls, name, baud):
    """The installed example files work end to end; expected units come from the file itself, not hard-coded."""
    example = load_calibration(EXAMPLES / f"{name}.yaml")
    kwargs = {"ids": (example.right.channel, example.left.channel)} if name == "dynamixel" else {}
    with emulator(**kwargs) as emu:
        backend = backend_cls(calibration=example)
        backend.open(port=emu.port, baud=baud)
        target = 0.3  # rad, a down-stroke on both wings, inside any example's limits
        stream(backend, right=target, left=target, seconds=0.6 if name == "dynamixel" else 0.3)
        expected = [example.right.to_device(target), example.left.to_device(target)]
        if name == "maestro":
            assert wait_until(lambda: [emu.targets[j.channel] for j in example.joints] == expected)
        else:
            assert wait_until(lambda: [emu.goal(j.channel) for j in example.joints] == expected)
        backend.close()


def test_calibration_must_match_backend():
    with pytest.raises(ValueError, match="dynamixel"):
        MaestroBackend(calibration=cal("dynamixel"))


# ---- the port is a device path, nothing else (issue 13.3) ----------------------------------------------------------

def test_a_url_is_never_opened_and_says_why(tmp_path):
    """Issue 13.3: ``spy://<tty>?file=<path>`` overwrote a file and ``socket://host:port`` opened TCP."""
    import socket

    from rollflap_ros.hardware.serial_link import SerialLink

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    with MaestroEmulator() as emu, socket.socket(socket.AF_INET, socket.SOCK_STREAM) as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        listener.settimeout(0.3)
        host, port = listener.getsockname()
        for url in (f"spy://{emu.port}?file={victim}", f"socket://{host}:{port}", "loop://",
                    f"rfc2217://{host}:{port}", "hwgrep://ttyACM"):
            backend = MaestroBackend(calibration=cal("maestro"))
            with pytest.raises(ValueError, match=r"is a URL .*only device paths are ports"):
                backend.open(port=url, baud=115200)
            with pytest.raises(ValueError, match="is a URL"):
                SerialLink(port=url, baud=115200)
        with pytest.raises(socket.timeout):
            listener.accept()  # nobody connected
        assert emu.bytes_received == 0
    assert victim.read_text() == "keep me"


def test_only_a_character_device_is_opened(tmp_path):
    regular = tmp_path / "not-a-tty"
    regular.write_text("data")
    link = tmp_path / "link-to-file"
    link.symlink_to(regular)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    # /dev/null and /dev/zero are character devices, but not ttys (nor is /dev/watchdog, which opening would arm).
    for path in (regular, link, fifo, tmp_path, "/dev/null", "/dev/zero"):
        backend = MaestroBackend(calibration=cal("maestro"))
        with pytest.raises(serial.SerialException, match="not a serial device"):
            backend.open(port=str(path), baud=115200)
    assert regular.read_text() == "data"
    with pytest.raises(ValueError, match="non-empty"):
        MaestroBackend(calibration=cal("maestro")).open(port="", baud=115200)


# ---- after any loss of the servos' true position the first motion is a limited one (issue 13.7) --------------------

def maestro_angles_received(emu, joint_channels, since: int = 0) -> list[tuple[float, float]]:
    """Every (right, left) target pair the Maestro emulator received after log entry ``since``, in rad; the e-stop's
    "no pulses" (0) left out."""
    calibration = cal("maestro")
    pairs = []
    for _, command in emu.log[since:]:
        if command.op is Op.SET_MULTIPLE_TARGETS and 0 not in command.values:
            values = dict(zip(range(command.channel, command.channel + len(command.values)), command.values))
            pairs.append(tuple(j.from_device(values[j.channel]) for j in calibration.joints))
    return pairs


def assert_within_limits_and_speed(pairs, calibration, *, step_time=0.02):
    """Every pair inside the angle limits; consecutive pairs at most max_speed x step_time (+ one device unit) apart:
    the limiter's largest step, whatever the time between them."""
    for pair in pairs:
        for joint, angle in zip(calibration.joints, pair):
            assert joint.min_angle <= angle <= joint.max_angle, (joint.name, angle)
    for before, after in zip(pairs, pairs[1:]):
        for joint, a, b in zip(calibration.joints, before, after):
            assert abs(b - a) <= joint.max_speed * step_time + 1.0 / joint.scale + 1e-9, (joint.name, a, b)


@pytest.mark.parametrize("loss", ["estop", "restart", "serial_timeout"])
def test_maestro_first_motion_after_losing_the_servo_position_is_limited(loss):
    """Issue 13.7: channels read back 0 after an e-stop, a serial timeout (home "off") or a restart; the limiter
    restarted from the safe pose and re-activation sent a 0.83 rad step in one 2 ms tick."""
    calibration = cal("maestro")
    with MaestroEmulator(serial_timeout=0.05 if loss == "serial_timeout" else 0.0) as emu:
        backend = MaestroBackend(calibration=calibration, silence_timeout=5.0)
        backend.open(port=emu.port, baud=115200)
        stream(backend, right=0.83, left=0.6, seconds=0.4, dt=0.002)
        assert backend.limiter.last == pytest.approx((0.83, 0.6))
        if loss == "estop":
            backend.estop()
            assert wait_until(lambda: emu.targets[:2] == [0, 0])
            backend.clear_estop()
        elif loss == "restart":
            emu.replug()  # power-up: every channel off
            assert wait_until(lambda: backend.link_state is LinkState.CONNECTED and backend.stats().reconnects == 1,
                              step=lambda: (backend.poll(), backend.send_setpoints(right=0.83, left=0.6, dt=0.002)),
                              timeout=5.0)  # the stream holds while the device is away
        else:
            time.sleep(0.2)  # nothing sent: the Maestro's own serial timeout sends the channels "home" (off)
            assert wait_until(lambda: emu.targets[:2] == [0, 0] and bool(emu.errors & MaestroError.SERIAL_TIMEOUT))
            backend.handshake()  # what re-activation does: the positions read 0 again
        assert backend.limiter.last == pytest.approx((0.83, 0.6))  # kept across the loss, not the safe pose
        start = len(emu.log)
        stream(backend, right=0.0, left=0.0, seconds=0.3, dt=0.002)  # now head for the safe pose
        after = maestro_angles_received(emu, calibration, since=start)
        assert after and after[-1] == pytest.approx((0.0, 0.0), abs=1e-3)
        # The first target after the loss is one limited step from where the servos were last sent.
        assert abs(after[0][0] - 0.83) <= 8.0 * 0.02 + 1e-3 and abs(after[0][1] - 0.6) <= 8.0 * 0.02 + 1e-3
        assert_within_limits_and_speed(maestro_angles_received(emu, calibration), calibration)
        backend.close()


def test_maestro_first_open_starts_from_the_safe_pose_or_the_maestros_own_targets():
    calibration = cal("maestro")
    with MaestroEmulator(home=[calibration.right.to_device(0.4), calibration.left.to_device(-0.2)] + [0] * 22) as emu:
        backend = MaestroBackend(calibration=calibration)
        backend.open(port=emu.port, baud=115200)  # the Maestro drives its home targets: that is where they are
        assert backend.limiter.last == pytest.approx((0.4, -0.2), abs=1e-3)
        backend.close()
    with MaestroEmulator() as emu:  # channels off, nothing known: the safe pose is the best guess
        backend = MaestroBackend(calibration=calibration)
        backend.open(port=emu.port, baud=115200)
        assert backend.limiter.last == calibration.safe_pose
        backend.close()


def dynamixel_goal_angles(emu, calibration, since: int = 0) -> list[tuple[float, float]]:
    return [tuple(j.from_device(goals[j.channel]) for j in calibration.joints)
            for _, goals in emu.goal_log[since:] if len(goals) == 2]


def test_dynamixel_after_estop_reconnect_and_restart_every_goal_is_a_limited_step_from_the_measured_position():
    calibration = cal("dynamixel")  # 5 rad/s: 0.1 rad per 20 ms
    with DynamixelEmulator(ids=(1, 2)) as emu:
        backend = DynamixelBackend(calibration=calibration)
        backend.open(port=emu.port, baud=1_000_000)
        stream(backend, right=0.6, left=0.5, seconds=0.5, dt=0.002)
        # E-stop: torque off; the wings sag while cut (a gravity drop the servos report).
        backend.estop()
        assert wait_until(lambda: not emu.torque(1) and not emu.torque(2))
        with emu._lock:
            for dxl_id, angle in ((1, 0.2), (2, 0.1)):
                joint = calibration.right if dxl_id == 1 else calibration.left
                struct.pack_into("<i", emu.tables[dxl_id], 132, joint.to_device(angle))
                emu._exact[dxl_id] = float(joint.to_device(angle))
        # A reconnect while latched: the torque stays off (turning it on would drive to the old goal at full speed).
        emu.unplug()
        assert wait_until(lambda: backend.link_state is LinkState.DOWN, step=backend.poll)
        emu.replug()
        assert wait_until(lambda: backend.link_state is LinkState.CONNECTED, step=backend.poll, timeout=5.0)
        stream(backend, right=0.6, left=0.5, seconds=0.1, dt=0.002)
        assert not emu.torque(1) and not emu.torque(2) and backend.estopped
        start = len(emu.goal_log)
        backend.clear_estop()  # re-handshake: from the measured position
        measured = (calibration.right.from_device(emu.present(1)), calibration.left.from_device(emu.present(2)))
        assert backend.limiter.last == pytest.approx(measured, abs=1e-9)
        stream(backend, right=0.6, left=0.5, seconds=0.3, dt=0.002)
        goals = dynamixel_goal_angles(emu, calibration, since=start)
        assert goals[-1] == pytest.approx((0.6, 0.5), abs=2e-3)
        assert_within_limits_and_speed([measured] + goals, calibration)
        backend.close()


# ---- the device watchdogs: Dynamixel Bus Watchdog set at the handshake (issue 13.8) ---------------------------------

def test_dynamixel_handshake_sets_the_bus_watchdog_and_a_silent_host_trips_it():
    calibration = cal("dynamixel")
    with DynamixelEmulator(ids=(1, 2)) as emu:
        backend = DynamixelBackend(calibration=calibration, bus_watchdog=0.1)
        backend.open(port=emu.port, baud=1_000_000)
        assert emu.bus_watchdog(1) == emu.bus_watchdog(2) == 5 and backend.bus_watchdog_units == 5  # 5 x 20 ms
        stream(backend, right=0.4, left=0.3, seconds=0.3, dt=0.002)
        # The host goes quiet (a crash): 0.1 s later the servos stop, torque on, and refuse goal positions.
        time.sleep(0.3)
        assert emu.bus_watchdog(1) == emu.bus_watchdog(2) == -1 and emu.watchdog_trips == 2
        assert emu.torque(1) and emu.torque(2)
        held = (emu.goal(1), emu.goal(2))
        # Back after the pause: the backend knows the watchdog may have fired and re-handshakes before it streams.
        stream(backend, right=0.1, left=0.1, seconds=0.3, dt=0.002)
        assert backend.pause_rehandshakes == 1 and backend.session == 2
        assert emu.bus_watchdog(1) == 5 and (emu.goal(1), emu.goal(2)) != held
        assert emu.goal(1) == calibration.right.to_device(0.1)
        backend.close()


def test_a_bus_watchdog_the_servo_refuses_is_left_off():
    calibration = cal("dynamixel")
    with DynamixelEmulator(ids=(1, 2)) as emu:
        original = emu._write

        def old_firmware(dxl_id, address, data):
            return 0x04 if address == 98 else original(dxl_id, address, data)

        emu._write = old_firmware
        backend = DynamixelBackend(calibration=calibration, bus_watchdog=0.1)
        backend.open(port=emu.port, baud=1_000_000)
        assert backend.bus_watchdog_units == 0 and emu.torque(1)
        backend.close()
    with pytest.raises(ValueError, match="bus_watchdog"):
        DynamixelBackend(calibration=calibration, bus_watchdog=3.0)


def test_rig_estop_survives_a_reconnect_on_the_device_too():
    from rollflap_ros.emulators.rig import RigEmulator
    from rollflap_ros.hardware.rig_backend import RigBackend
    from rollflap_ros.hardware.riglink import Status

    calibration = load_calibration(EXAMPLES / "rig.yaml")
    with RigEmulator() as emu:
        backend = RigBackend(calibration=calibration)
        backend.open(port=emu.port, baud=1_000_000)
        stream(backend, right=0.3, left=0.3, seconds=0.2, dt=0.002)
        backend.estop()
        assert wait_until(lambda: emu.status & Status.ESTOPPED)
        emu.unplug()
        assert wait_until(lambda: backend.link_state is LinkState.DOWN, step=backend.poll)
        emu.replug()  # a new session: its HELLO arms the device, which must be cut again at once
        assert wait_until(lambda: backend.link_state is LinkState.CONNECTED, step=backend.poll, timeout=5.0)
        assert wait_until(lambda: bool(emu.status & Status.ESTOPPED), step=backend.poll)
        time.sleep(0.4)  # past the device watchdog: an armed, un-stopped rig would drive its wings now
        assert emu.status & Status.ESTOPPED and not emu.status & Status.WATCHDOG
        backend.close()


def test_a_late_reply_in_flight_when_a_dynamixel_handshake_begins_is_not_taken_for_its_answer():
    """A keep-alive Sync Read answered just after the handshake flushed its input: its 4-byte status must not be
    taken for the Ping's (3 bytes): 'Ping reply has 4 parameters' failed a re-activation one run in a few."""
    calibration = cal("dynamixel")
    with DynamixelEmulator(ids=(1, 2)) as emu:
        backend = DynamixelBackend(calibration=calibration)
        backend.open(port=emu.port, baud=1_000_000)
        original = backend._reset_parsers

        def reset_then_a_late_reply():
            original()
            emu.send(dynamixel.status(dxl_id=1, params=struct.pack("<i", 2048)))  # arrives after the flush
            time.sleep(0.005)

        backend._reset_parsers = reset_then_a_late_reply
        for _ in range(5):
            backend.handshake()
        assert backend.model_numbers == {1: 1060, 2: 1060}
        backend.close()


def test_rig_telemetry_is_timed_by_the_devices_clock_not_by_when_the_host_read_it():
    """Frames every 2 ms of device time, read by a host that is late by 0.3-8 ms at random (and up to 30 ms in a
    stall, in bursts): each frame's sample time is its device stamp on the host clock (offset of the fastest frame,
    0.3 ms here), every frame is kept, in order."""
    import random

    from rollflap_ros.hardware import riglink
    from rollflap_ros.hardware.rig_backend import RigBackend

    now = [0.0]
    backend = RigBackend(calibration=load_calibration(EXAMPLES / "rig.yaml"), clock=lambda: now[0])
    rng = random.Random(5)
    offset = 7.0  # host clock - device clock [s]
    stamps, arrivals = [], []
    for k in range(400):
        device = 0.002 * k
        delay = 0.0003 if k % 50 == 0 else rng.uniform(0.0003, 0.008) + (0.03 if 200 <= k < 205 else 0.0)
        stamps.append(device)
        arrivals.append(max(device + offset + delay, arrivals[-1] if arrivals else 0.0))  # a serial link is FIFO
    for k, (device, arrival) in enumerate(zip(stamps, arrivals)):
        now[0] = arrival
        backend._handle_rx(riglink.encode_frame(message=riglink.Telemetry(
            timestamp_us=round(device * 1e6), roll=0.001 * k, roll_rate=0.0, right=0.0, left=0.0,
            status=riglink.Status.ARMED, setpoint_seq=0), seq=k))
    frames = backend.take_telemetry()
    assert [f.roll for f in frames] == pytest.approx([0.001 * k for k in range(400)])
    assert backend.take_telemetry() == ()
    for device, frame in list(zip(stamps, frames))[50:]:  # from the first fastest frame on
        assert frame.sampled == pytest.approx(device + offset + 0.0003, abs=1e-6)
        assert frame.stamp >= frame.sampled


def test_rig_telemetry_with_hostile_timestamps_keeps_every_frame_and_finite_times():
    """A device whose clock jumps (restarts, wraps, garbage) must not lose frames or give non-finite times."""
    import math
    import random

    from rollflap_ros.hardware import riglink
    from rollflap_ros.hardware.rig_backend import RigBackend

    now = [100.0]
    backend = RigBackend(calibration=load_calibration(EXAMPLES / "rig.yaml"), clock=lambda: now[0])
    rng = random.Random(9)
    stamps = [0, 2**64 - 1, 2**32 - 1, 2**32, 5, 2**63, 1, 0, 0] + [rng.randrange(2**64) for _ in range(200)]
    for k, stamp in enumerate(stamps):
        now[0] += 0.002
        backend._handle_rx(riglink.encode_frame(message=riglink.Telemetry(
            timestamp_us=stamp, roll=0.0, roll_rate=0.0, right=0.0, left=0.0, status=riglink.Status.ARMED,
            setpoint_seq=0), seq=k))
    frames = backend.take_telemetry()
    assert len(frames) == len(stamps)
    assert all(math.isfinite(f.sampled) for f in frames)


def test_a_termios_error_of_a_vanished_device_marks_the_link_down_and_raises_nothing():
    """A loaded Jazzy run: tcflush of a Dynamixel pty unplugged under it raised termios.error (an Exception, not an
    OSError) out of ``poll`` during the re-handshake; every I/O call of the link takes it as a lost link."""
    import termios

    from rollflap_ros.hardware.serial_link import LinkState, SerialLink

    class Vanished:
        in_waiting = 0

        def __getattr__(self, name):
            def fail(*args, **kwargs):
                raise termios.error(5, "Input/output error")
            return fail

    for call in (lambda link: link.reset_input(), lambda link: link.read(), lambda link: link.write(b"x")):
        link = SerialLink(port="loop://", baud=115200, allow_loopback=True)
        link.open()
        link._serial.close()
        link._serial = Vanished()
        call(link)  # raises nothing
        assert link.state is LinkState.DOWN and "Input/output error" in link.last_error
        link.close()  # closing the vanished port raises nothing either
