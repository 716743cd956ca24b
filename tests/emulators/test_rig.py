"""RigBackend against the rig emulator (which runs the sim's RigSimulator) over a real pty."""

import math
import random
import struct
import time
from pathlib import Path

import pytest

from rollflap_ros.emulators.rig import RigEmulator  # noqa: E402
from rollflap_ros.hardware.backend import DeviceError, DeviceTimeout  # noqa: E402
from rollflap_ros.hardware.calibration import load_calibration  # noqa: E402
from rollflap_ros.hardware.rig_backend import RigBackend  # noqa: E402
from rollflap_ros.hardware.riglink import ErrorCode, Status  # noqa: E402
from rollflap_ros.hardware.serial_link import LinkState  # noqa: E402
from tests.hardware.reference import crc16_bitwise, wait_until  # noqa: E402

# Real time against an emulated device on a pty: runs with the DDS tests, at full priority (Makefile `test`).
pytestmark = pytest.mark.device

CAL = load_calibration(Path(__file__).resolve().parents[2] / "launch_scripts" / "calibration" / "rig.yaml")


@pytest.fixture
def rig():
    with RigEmulator(telemetry_rate_hz=500) as emu:
        backend = RigBackend(calibration=CAL, telemetry_rate_hz=250)
        backend.open(port=emu.port, baud=1_000_000)
        yield backend, emu
        backend.close()


def fly(backend, trajectory, dt=0.002):
    """Stream ``trajectory(t) -> (right, left)`` for its duration; returns the telemetry seen."""
    seen = []
    start = time.monotonic()
    while (t := time.monotonic() - start) < trajectory.duration:
        backend.poll()
        right, left = trajectory(t)
        backend.send_setpoints(right=right, left=left, dt=dt)
        if (tel := backend.read_telemetry()) is not None and (not seen or tel is not seen[-1]):
            seen.append(tel)
        time.sleep(dt)
    return seen


class Ramp:
    def __init__(self, right, left, duration):
        self.right, self.left, self.duration = right, left, duration

    def __call__(self, t):
        s = min(1.0, t / (0.5 * self.duration))
        return self.right * s, self.left * s


def test_handshake_and_telemetry(rig):
    backend, emu = rig
    assert backend.device_hello.telemetry_rate_hz == 250
    seen = fly(backend, Ramp(0.3, 0.3, 0.3))
    times = [t.device_time for t in seen]
    assert len(seen) > 10 and all(b > a for a, b in zip(times, times[1:]))
    last = seen[-1]
    assert last.measured and last.status & Status.ARMED
    assert last.right == pytest.approx(0.3, abs=1e-5) and last.left == pytest.approx(0.3, abs=1e-5)
    # Symmetric down-strokes cancel: no roll (docs/model.md).
    assert abs(last.roll) < 1e-6
    assert emu.seq_gaps == 0 and emu.reader.crc_errors == 0
    t, seq, setpoint = emu.setpoint_log[-1]
    assert setpoint.right == pytest.approx(0.3, abs=1e-6)


def test_a_left_only_downstroke_banks_right(rig):
    backend, _ = rig
    seen = fly(backend, Ramp(0.0, 1.2, 0.4))
    # docs/model.md: a larger left sweep rolls the body to psi > 0 (REP 103 right bank).
    assert seen[-1].roll > 0.01


def test_device_watchdog_and_estop(rig):
    backend, emu = rig
    fly(backend, Ramp(0.5, 0.5, 0.2))
    time.sleep(0.4)  # no setpoints, no heartbeats (poll not called)
    assert wait_until(lambda: backend.read_telemetry().status & Status.WATCHDOG, step=backend.poll)
    assert wait_until(lambda: abs(backend.read_telemetry().right) < 1e-6, step=backend.poll)
    backend.estop()
    assert wait_until(lambda: backend.read_telemetry().status & Status.ESTOPPED, step=backend.poll)
    emu_log_len = len(emu.setpoint_log)
    backend._send(backend._setpoint_bytes(100000, 100000, sample_time=time.monotonic()))  # bypass the host latch
    assert wait_until(lambda: backend.last_error is not None, step=backend.poll)
    assert backend.last_error.code == ErrorCode.ESTOPPED and len(emu.setpoint_log) == emu_log_len
    backend.clear_estop()  # a new HELLO clears the device's latch, and only this call the host's
    assert not backend.estopped
    # The telemetry read last may be a frame from before the HELLO (a loaded CI run read ESTOPPED | WATCHDOG there):
    # the next frames say ARMED.
    assert wait_until(lambda: backend.read_telemetry().status & Status.ARMED, step=backend.poll)


class ManualClock:
    """time.monotonic() until ``t`` is set, then ``t`` (s)."""

    def __init__(self):
        self.t = None

    def __call__(self):
        return time.monotonic() if self.t is None else self.t


def test_a_setpoint_is_stamped_with_its_sample_time_wrapping_at_2_to_the_32_us():
    clock = ManualClock()
    with RigEmulator() as emu:
        backend = RigBackend(calibration=CAL, clock=clock)
        backend.open(port=emu.port, baud=1_000_000)
        try:
            def sent_stamp(**kwargs):
                n = len(emu.setpoint_log)
                backend.send_setpoints(right=0.0, left=0.0, dt=0.002, **kwargs)
                assert wait_until(lambda: len(emu.setpoint_log) > n)
                return emu.setpoint_log[-1][2].host_time_us

            clock.t = 4294.9703  # the caller sampled at 4 294 967 300 us (past 2**32 = 4 294 967 296 by 4) ...
            assert sent_stamp(sample_time=4294.9673) == 4  # ... 3 ms earlier: the stamp is the sample time
            clock.t = 4295.0  # no sample time given: stamped with the backend's clock, now
            assert sent_stamp() == 4_295_000_000 - 2**32
        finally:
            backend.close()


@pytest.mark.parametrize("device_version", [1, 4])
def test_version_mismatch_refused(device_version):
    # A v1 firmware (setpoints timed by arrival) or one claiming a newer version than it was asked for: refused, the
    # message names both.
    with RigEmulator(version=device_version) as emu:
        if device_version == 4:
            emu._served = lambda: (4,)  # a broken firmware that answers with its own version, not the host's
        with pytest.raises(DeviceError, match=f"device speaks protocol v{device_version}, this host speaks v2..v3"):
            RigBackend(calibration=CAL).open(port=emu.port, baud=115200)


def test_a_v1_host_is_answered_and_refused_by_a_v3_device():
    emu = RigEmulator()
    sent = []
    emu.send = sent.append
    # A v1 host's HELLO by hand: A5 5A | v1 | 01 | seq 7 | len 8 | version 1, role 0, rate 500, id 0 | CRC.
    head_payload = bytes.fromhex("A5 5A 01 01 07 00 08 01 00 F4 01 00 00 00 00")
    emu.on_bytes(head_payload + struct.pack("<H", crc16_bitwise(head_payload)), 0.0)
    replies = [f.message() for f in riglink.FrameReader().feed(b"".join(sent))]
    assert replies[0].version == riglink.PROTOCOL_VERSION == 3 and replies[0].role == riglink.Role.DEVICE
    assert replies[1] == riglink.ErrorReply(code=ErrorCode.BAD_VERSION, ref_seq=7)
    assert not emu.status & Status.ARMED


def test_garbage_on_the_line_is_counted_and_survived(rig):
    backend, emu = rig
    for _ in range(20):
        emu.send(b"\xa5\x5a\x01\x03\x00\x00\x40garbage\xa5")
        backend.poll()
        time.sleep(0.005)
    before = backend.read_telemetry().device_time
    assert wait_until(lambda: backend.read_telemetry().device_time > before + 0.05, step=backend.poll)
    stats = backend.stats()
    assert stats.crc_errors + stats.framing_errors > 0 and stats.bytes_dropped > 0


def test_unplug_replug_and_silence(rig):
    backend, emu = rig
    fly(backend, Ramp(0.2, 0.2, 0.1))
    emu.unplug()
    assert wait_until(lambda: backend.link_state is LinkState.DOWN, step=backend.poll)
    emu.replug()
    assert wait_until(lambda: backend.link_state is LinkState.CONNECTED and backend.read_telemetry() is not None,
                      step=backend.poll, timeout=5.0)
    fly(backend, Ramp(0.2, 0.2, 0.1))
    assert emu.setpoint_log and backend.stats().reconnects == 1
    emu.silent = True
    assert wait_until(backend.silent, step=backend.poll)
    with pytest.raises(DeviceTimeout):
        backend.handshake()


# ---- the firmware's setpoint playout (StreamServo) and what it does to the flown roll, offline (no pty) ----------

from rollflap_ros.emulators.rig import StreamServo  # noqa: E402
from rollflap_ros.hardware import riglink  # noqa: E402


def servo(**kwargs):
    return StreamServo(**{"max_interval": 0.02, **kwargs})


def speeds(s, t0, t1, dt=0.0005):
    """Wing speeds over [t0, t1] (StreamServo.angle must be asked in time order)."""
    times = [t0 + k * dt for k in range(round((t1 - t0) / dt) + 1)]
    angles = [s.angle(t) for t in times]
    return [(b - a) / dt for a, b in zip(angles, angles[1:])]


def test_a_timestamped_stream_is_rebuilt_on_the_host_time_base_whatever_the_arrival_jitter():
    s = servo()
    rng = random.Random(1)
    arrival, frames = 0.0, []
    for k in range(30):  # a 10 rad/s ramp sampled every 2 ms, each frame 0-6 ms late (a FIFO link)
        arrival = max(arrival, 0.002 * k + rng.uniform(0.0, 0.006))
        frames.append((arrival, 0.002 * k + 0.008, 0.02 * k))
    angles = []
    for i in range(200):  # the firmware's loop: take up what has arrived, then read the wing (time order)
        t = 0.0005 * i
        while frames and frames[0][0] <= t:
            a, due, q = frames.pop(0)
            s.command(q, arrival=a, due=due)
        angles.append((t, s.angle(t)))
    for t, q in angles:  # exactly the ramp, 8 ms late on the host's time base: never jumps, never waits
        assert q == pytest.approx(min(max(10.0 * (t - 0.008), 0.0), 0.58), abs=1e-9), t
    assert s.late == 0


def test_a_late_setpoint_delays_the_rest_of_the_stroke_instead_of_rushing_it():
    s = servo()
    for k in range(5):
        s.command(0.02 * k, arrival=0.002 * k, due=0.002 * k + 0.008)
    # The 6th (due 0.018) arrives at 0.021 with the 7th and 8th: it is played over its own 2 ms from there.
    for k in range(5, 8):
        s.command(0.02 * k, arrival=0.021, due=0.002 * k + 0.008)
    assert s.late == 1 and s.lag == pytest.approx(0.005)
    assert s.angle(0.021) == pytest.approx(0.08)  # held at the 5th since its due time 0.016
    assert all(v == pytest.approx(10.0) for v in speeds(s, 0.021, 0.027))  # then the same 10 rad/s, 5 ms late
    assert s.angle(0.027) == pytest.approx(0.14)
    s.command(0.14, arrival=0.022, due=0.024)  # a hold gives the lag back
    assert s.lag == 0.0


def test_a_repeated_stamp_re_aims_and_the_top_speed_holds():
    s = servo(max_speed=50.0)
    s.command(0.0, arrival=0.0, due=0.008)
    s.command(0.02, arrival=0.002, due=0.010)
    s.command(0.04, arrival=0.0025, due=0.010)  # the same stamp again: re-aims it
    assert s.angle(0.010) == pytest.approx(0.04)
    s.command(1.0, arrival=0.004, due=0.012)  # a 0.96 rad jump: 19.2 ms at 50 rad/s, not 2 ms
    assert max(abs(v) for v in speeds(s, 0.010, 0.040)) <= 50.0 + 1e-6
    assert s.angle(0.010 + 0.96 / 50.0) == pytest.approx(1.0)
    s.move(0.0, t_start=0.05)  # the watchdog's safe pose, at the top speed
    assert s.angle(0.05 + 1.0 / 50.0) == pytest.approx(0.0)


def test_bad_stream_servo_settings():
    for kwargs in ({"max_interval": 0.0}, {"max_interval": math.inf}, {"max_speed": 0.0}):
        with pytest.raises(ValueError, match="StreamServo"):
            servo(**kwargs)


def fly_offline(stroke, *, jitter, period=0.002, seed=0):
    """Arm an emulator without a pty and stream ``stroke`` sampled every ``period`` (host time, stamped), each frame
    ``jitter(rng)`` s late on top of a 0.3 ms floor and kept in order (a serial link is FIFO); the roll it flew."""
    emu = RigEmulator()
    emu.send = lambda data: None
    frames = iter(range(10**6))
    rng = random.Random(seed)
    host0 = 4294.9  # the host's uint32 us stamp wraps during the stroke
    last = [0.0]

    def deliver(setpoint, host):
        arrival = last[0] = max(last[0], host + 0.0003 + jitter(rng))
        emu.on_tick(arrival)
        message = riglink.Setpoint(right=setpoint[0], left=setpoint[1],
                                   host_time_us=riglink.host_time_us(seconds=host0 + host))
        emu.on_bytes(riglink.encode_frame(message=message, seq=next(frames) & 0xFFFF), arrival)
        emu.on_tick(arrival)

    emu.on_tick(0.0)
    emu.on_bytes(riglink.encode_frame(message=riglink.Hello(role=riglink.Role.HOST, telemetry_rate_hz=500),
                                      seq=next(frames)), 0.0)
    for k in range(150):  # at rest at the start pose first (the host streams it continuously)
        deliver((0.0, 0.0), 0.002 * k)
    start, t0 = emu.sim.state.roll, 0.3
    for k in range(round(stroke.duration / period) + 40):  # the stroke, then its final pose held
        q_r, q_l, _, _ = stroke.wings(t=min(k * period, stroke.duration))
        deliver((float(q_r), float(q_l)), t0 + k * period)
    return emu.sim.state.roll - start, emu.sim.state.roll_rate


JITTERS = {"perfect timing": lambda rng: 0.0,
           "0-6 ms uniform": lambda rng: rng.uniform(0.0, 0.006),
           "2 % of frames 15 ms late": lambda rng: 0.015 if rng.random() < 0.02 else rng.uniform(0.0, 0.003)}


@pytest.mark.parametrize("jitter", list(JITTERS))
@pytest.mark.parametrize("roll_deg", [10.0, -20.0, 30.0])
def test_the_emulated_rig_flies_a_planned_stroke_streamed_at_500_hz_as_predicted(roll_deg, jitter):
    # The former servo (jump to each setpoint, hold) flew these 25-30 % too far (13.1, -25.7, 37.8 deg); the v1
    # playout (due 8 ms after ARRIVAL) turned 0-6 ms of arrival jitter into 0.4 / 0.7 / 1.1 deg. Timestamped (v2),
    # arrival jitter within the playout delay does not move the wings at all, and a late frame only delays the rest.
    from rollflap_ros.domain.stroke import Stroke
    from rollflap_ros.model.inverse import PlannerLimits, PlannerPolicy, RollPlanner
    from rollflap_ros.model.params import ModelParams

    planner = RollPlanner(params=ModelParams(c_star=1.0), profile="triangular",
                          limits=PlannerLimits(max_sweep=math.radians(160.0)), policy=PlannerPolicy(),
                          reference_duration=0.1)
    plan = planner.plan(roll=math.radians(roll_deg), stroke_duration=0.1)
    stroke = Stroke(profile=plan.profile, sweep_right=plan.sweep_right, sweep_left=plan.sweep_left,
                    peak_right=plan.peak_right, peak_left=plan.peak_left, duration=plan.stroke_duration)
    flown, rate = fly_offline(stroke, jitter=JITTERS[jitter])
    assert math.degrees(abs(flown - plan.predicted_roll)) < 0.05
    assert abs(rate) < 0.05


def test_a_rig_restarting_in_place_is_handshaken_again_from_its_measured_wings(rig):
    """The controller resets with the port up (no link loss): it answers SETPOINT with ERROR NOT_ARMED until a new
    HELLO. The backend handshakes again (a new device session) and the limiter restarts from the wings it reports."""
    backend, emu = rig
    fly(backend, Ramp(0.6, 0.6, 0.3))
    session = backend.session
    emu.restart()  # power-up in place: unarmed, the emulated wings back at 0
    assert wait_until(lambda: backend.session == session + 1, step=lambda: (
        backend.send_setpoints(right=0.6, left=0.6, dt=0.002), backend.poll()), timeout=5.0)
    assert backend.restarts_detected == 1 and backend.link_state is LinkState.CONNECTED
    assert backend.limiter.last == pytest.approx((0.0, 0.0), abs=1e-5)  # restarted from where the wings are
    out = backend.send_setpoints(right=0.6, left=0.6, dt=0.002)
    assert out.rate_limited and out.right == pytest.approx(60.0 * 0.002, abs=1e-5)  # one limited step from there
    seen = fly(backend, Ramp(0.3, 0.3, 0.2))
    assert seen and seen[-1].status & Status.ARMED
