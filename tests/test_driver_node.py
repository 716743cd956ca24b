"""driver_node over real DDS against the Maestro and Dynamixel emulators (in this process, on ptys):
configure failures with reasons, streaming within the calibration limits, watchdog, e-stop, unplug/replug, deactivate;
port and calibration-file rules; lifecycle topics; what becomes of every stroke; SIGINT/SIGTERM and a host crash.
"""
from __future__ import annotations

import math
import signal
import socket
import time

import pytest
from sensor_msgs.msg import JointState

from faults.support_faults import DeviceProcess
from hil.driver_client import DriverClient, driver_args
from rollflap_ros.driver_node import DRIVER_PARAMS
from rollflap_ros.emulators.dynamixel import DynamixelEmulator
from rollflap_ros.emulators.maestro import MaestroEmulator
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.hardware.maestro import MaestroError
from rollflap_ros.msg import DownstrokeProfile
from support import REPO

# The driver's shipped stream rate [Hz]: every driver here runs with it.
STREAM_RATE = next(spec.default for spec in DRIVER_PARAMS if spec.name == "stream_rate")

pytestmark = pytest.mark.ros
CAL_DIR = REPO / "launch_scripts" / "calibration"
CAL = {name: load_calibration(CAL_DIR / f"{name}.yaml") for name in ("maestro", "dynamixel")}
PREPOSITION_SPEED = 1.0  # rad/s: the driver's default, the speed of every move to the safe pose
BAUD = {"maestro": 115200, "dynamixel": 1_000_000}


def maestro_angles(emu) -> tuple[float, float]:
    cal = CAL["maestro"]
    return cal.right.from_device(emu.targets[0]), cal.left.from_device(emu.targets[1])


def dynamixel_angles(emu) -> tuple[float, float]:
    cal = CAL["dynamixel"]
    return cal.right.from_device(emu.goal(1)), cal.left.from_device(emu.goal(2))


def received_maestro(emu) -> list[int]:
    targets = []
    for _, command in list(emu.log):
        if command.op.name in ("SET_TARGET", "SET_MULTIPLE_TARGETS"):
            targets += list(command.values)
    return targets


@pytest.fixture
def start_driver(ros_context, start_process):
    clients = []

    def start(**params) -> DriverClient:
        params.setdefault("watchdog_timeout", 0.1)
        client = DriverClient(ros_context, start_process(driver_args(**params), name="driver"))
        clients.append(client)
        return client

    yield start
    for client in clients:
        client.close()


def test_configure_fails_with_a_reason_for_each_bad_setting(start_driver, tmp_path):
    with MaestroEmulator() as emu:
        bad_cal = tmp_path / "bad.yaml"
        bad_cal.write_text("backend: maestro\njoints: {}\n")
        cases = [
            (dict(port=""), "port is empty"),
            (dict(port=emu.port, backend="can"), "backend must be one of"),
            (dict(port=emu.port, backend="maestro"), "calibration_file is empty"),
            (dict(port=emu.port, backend="maestro", calibration_file=str(tmp_path / "none.yaml")), "cannot read"),
            (dict(port=emu.port, backend="maestro", calibration_file=str(bad_cal)), "missing key"),
            (dict(port=emu.port, backend="dynamixel", calibration_file=str(CAL_DIR / "maestro.yaml")),
             "calibration is for backend 'maestro'"),
            (dict(port=str(tmp_path / "no-such-tty"), backend="maestro",
                  calibration_file=str(CAL_DIR / "maestro.yaml")), "cannot open serial port"),
            (dict(port=emu.port, backend="dynamixel", baud=12345,
                  calibration_file=str(CAL_DIR / "dynamixel.yaml")), "not a Dynamixel X-series rate"),
            (dict(port=emu.port, backend="maestro", baud=0, calibration_file=str(CAL_DIR / "maestro.yaml")),
             "parameter baud"),
        ]
        # One driver process per case would cost ~1 s each; one process, re-parametrised, checks the same code.
        # Start-up-only problems (a bad override) need their own process: the last case.
        driver = start_driver(port="")
        from rclpy.parameter import Parameter
        from rcl_interfaces.srv import SetParameters
        setter = driver.node.create_client(SetParameters, "/driver/set_parameters")
        assert setter.wait_for_service(timeout_sec=10.0)
        for params, reason in cases[:-1]:
            values = dict(port="", backend="rig", baud=115200, calibration_file="")
            values.update(params)
            request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                        for k, v in values.items()])
            result = driver._call(setter, request)
            assert all(r.successful for r in result.results), (params, result)
            assert not driver.transition("configure"), params
            assert driver.state() == "unconfigured"
            assert driver.wait(lambda: reason in driver.process.output(), 5.0), (reason, driver.process.output())
        with MaestroEmulator() as silent:
            silent.silent = True
            request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in dict(
                port=silent.port, backend="maestro", calibration_file=str(CAL_DIR / "maestro.yaml"),
                handshake_timeout=0.2).items()])
            driver._call(setter, request)
            assert not driver.transition("configure")
            assert driver.wait(lambda: "device silent, wrong port or wrong baud" in driver.process.output(), 5.0)
        driver.process.stop()  # two nodes named /driver would share the lifecycle services
        params, reason = cases[-1]
        late = start_driver(**params)
        assert not late.transition("configure")
        assert late.wait(lambda: reason in late.process.output(), 5.0), late.process.output()
        assert late.process.proc.poll() is None  # a bad value never kills the node


def stream_until(driver, right, left, predicate, *, timeout: float) -> bool:
    """Stream (right, left) [rad] every 10 ms until ``predicate()`` or ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        driver.stream(right, left)
        if driver.wait(predicate, 0.01):
            return True
    return predicate()


def fly_stream(driver, seconds, right_of_t, left_of_t):
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        t = time.monotonic() - t0
        driver.stream(right_of_t(t), left_of_t(t))
        driver.wait(lambda: False, 0.01)


@pytest.mark.parametrize("backend", ["maestro", "dynamixel"])
def test_lifecycle_stream_watchdog_unplug_estop_deactivate(start_driver, backend):
    emulator = MaestroEmulator() if backend == "maestro" else DynamixelEmulator(ids=(1, 2))
    angles = maestro_angles if backend == "maestro" else dynamixel_angles
    cal = CAL[backend]
    with emulator as emu:
        driver = start_driver(port=emu.port, backend=backend, baud=BAUD[backend],
                              calibration_file=str(CAL_DIR / f"{backend}.yaml"))
        assert driver.state() == "unconfigured"
        assert driver.transition("configure"), driver.process.output()
        assert driver.transition("activate"), driver.process.output()
        assert driver.state() == "active"
        # Streamed setpoints reach the device (through the rate limit), including absurd ones.
        fly_stream(driver, 0.6, lambda t: 0.8, lambda t: 0.5)
        assert driver.wait(lambda: max(abs(a - b) for a, b in zip(angles(emu), (0.8, 0.5))) < 0.01, 3.0), \
            (angles(emu), driver.process.output())
        fly_stream(driver, 0.2, lambda t: 50.0, lambda t: math.nan)
        # Joint states: measured for Dynamixel, the commanded ones for the Maestro (said in /diagnostics); neither
        # has a roll encoder, so body_roll is left out instead of NaN.
        assert driver.wait(lambda: len(driver.joints) > 10, 3.0)
        assert list(driver.joints.messages[-1].name) == ["right_wing_flap", "left_wing_flap"]
        assert all(math.isfinite(v) for v in driver.joints.messages[-1].position)
        assert driver.states.messages[-1].source == "hardware"
        # Watchdog: the stream stops -> safe pose within watchdog_timeout (+ the ramp at preposition_speed, never
        # at the speed limit).
        stopped = time.monotonic()
        assert driver.wait(lambda: max(abs(a) for a in angles(emu)) < 1e-3, 3.0), angles(emu)
        ramp = max(abs(cal.right.max_angle), 0.8) / min(PREPOSITION_SPEED, cal.right.max_speed, cal.left.max_speed)
        assert time.monotonic() - stopped < 0.1 + ramp + 0.3
        # Unplug: reported as ERROR / link down; replug: streaming resumes without a restart.
        emu.unplug()
        assert driver.wait(lambda: driver.diag()[0] == 2 and driver.diag()[2].get("link_down") == "True", 5.0), \
            driver.diag()
        emu.replug()
        # The race this test had (1 run in 4 with Dynamixel): it streamed for a fixed 0.6 s after the replug, but
        # the driver's next reconnect attempt comes up to one backoff (0.8-1.6 s by then) later, and the
        # re-handshake restarts the limiter from the power-up position (1.6 rad from the target at 5 rad/s). Once the
        # stream had stopped, the watchdog sent the safe pose and the target was never reached. The stream now goes on
        # until the device has it (what an operator's teleop does), however long the reconnect takes.
        assert stream_until(driver, 0.3, 0.2, lambda: max(abs(a - b) for a, b in zip(angles(emu), (0.3, 0.2))) < 0.01,
                            timeout=10.0), (angles(emu), driver.diag())
        # Back to OK, or WARN when the stream ran late in the window (the timing, not the link): never ERROR.
        assert driver.wait(lambda: driver.diag()[0] in (0, 1) and int(driver.diag()[2]["reconnects"]) >= 1, 3.0)
        level, message, values = driver.diag()
        # Behaviour, not a wall-clock rate (rates: bench/bench_driver.py): setpoints went out and a rate is reported.
        assert int(values["frames_sent"]) > 50 and float(values["achieved_rate_hz"]) > 0.0, values
        # Deactivate: safe pose.
        assert driver.transition("deactivate")
        assert driver.wait(lambda: max(abs(a) for a in angles(emu)) < 1e-3, 3.0), angles(emu)
        # E-stop: the servos are cut (Maestro: target 0 = no pulses; Dynamixel: torque off) and stay cut.
        assert driver.transition("activate")
        response = driver.estop()
        assert response.success, response.message
        if backend == "maestro":
            assert driver.wait(lambda: emu.targets[:2] == [0, 0], 2.0)
        else:
            assert driver.wait(lambda: not emu.torque(1) and not emu.torque(2), 2.0)
        fly_stream(driver, 0.2, lambda t: 0.5, lambda t: 0.5)
        if backend == "maestro":
            assert emu.targets[:2] == [0, 0]
        # The latch is not "active": the lifecycle says inactive, /diagnostics ERROR, and a command is answered at
        # once, refused with the reason (it used to wait unanswered until a deactivate).
        assert driver.state() == "inactive"
        assert driver.wait(lambda: driver.diag()[:2] == (2, "e-stop latched: servos cut, activate the driver to "
                                                            "resume"), 3.0), driver.diag()
        sent = time.monotonic()
        driver.profile(7, duration=0.3, sweep_right=0.3, sweep_left=0.2)
        refused = driver.result_for(7, 5.0)
        assert refused is not None and refused.status == "refused", refused
        assert refused.reason == "e-stop latched: the servos are cut; activate the driver to resume", refused
        assert time.monotonic() - sent < 5.0
        if backend == "maestro":
            assert emu.targets[:2] == [0, 0]  # still cut: no parking, no stroke
        assert driver.transition("cleanup")
        assert driver.state() == "unconfigured"
        # Every setpoint that reached the device was inside the calibration's limits.
        if backend == "maestro":
            received = [t for t in received_maestro(emu) if t != 0]  # 0 = the e-stop's "no pulses"
            lows = sorted(j.to_device(j.min_angle) for j in cal.joints)
            highs = sorted(j.to_device(j.max_angle) for j in cal.joints)
            assert received and min(received) >= min(lows + highs) and max(received) <= max(lows + highs)
        else:
            for _, goals in emu.goal_log:
                for joint in cal.joints:
                    if joint.channel in goals:
                        angle = joint.from_device(goals[joint.channel])
                        assert joint.min_angle - 1e-3 <= angle <= joint.max_angle + 1e-3


# ---- the port and the calibration file (issue 13.3) -----------------------------------------------------------------

def test_configure_opens_nothing_but_a_device_and_never_quotes_a_calibration_file(start_driver, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    not_a_tty = tmp_path / "not-a-tty"
    not_a_tty.write_text("data")
    secret = "hunter2-private-line"
    private = tmp_path / "private.yaml"
    private.write_text(f"backend: maestro\nsecret: {secret}: x\n")
    with MaestroEmulator() as emu, socket.socket(socket.AF_INET, socket.SOCK_STREAM) as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        listener.settimeout(0.2)
        host, port = listener.getsockname()
        driver = start_driver(port="")
        maestro = str(CAL_DIR / "maestro.yaml")
        cases = [
            (dict(port=f"spy://{emu.port}?file={victim}", calibration_file=maestro), "is a URL (spy://)"),
            (dict(port=f"socket://{host}:{port}", calibration_file=maestro), "is a URL (socket://)"),
            (dict(port=str(not_a_tty), calibration_file=maestro), "is not a serial device"),
            # "secret: " + 20 characters: the second colon is at line 2, column 29.
            (dict(port=emu.port, calibration_file=str(private)), f"{private}: not valid YAML (ScannerError at line 2, "
                                                                 "column 29"),
        ]
        for params, reason in cases:
            assert all(r.successful for r in driver.set_parameters(backend="maestro", **params))
            assert not driver.transition("configure"), params
            assert driver.wait(lambda: reason in driver.process.output(), 5.0), (reason, driver.process.output())
        assert driver.wait(lambda: any("not valid YAML" in m.msg for m in driver.rosout.messages), 5.0)
        with pytest.raises(socket.timeout):
            listener.accept()  # no connection was opened
        assert emu.bytes_received == 0  # the spy:// URL did not open the emulator's pty either
    assert victim.read_text() == "keep me" and not_a_tty.read_text() == "data"
    assert secret not in driver.process.output()
    assert not any(secret in m.msg for m in driver.rosout.messages)


# ---- lifecycle publishers, refusals and what is counted (issues 12.9, 13.9) --------------------------------------

def test_topics_follow_the_lifecycle_and_every_refusal_is_answered_and_counted(start_driver, ros_context):
    with MaestroEmulator() as emu:
        driver = start_driver(port=emu.port, backend="maestro", calibration_file=str(CAL_DIR / "maestro.yaml"))
        assert driver.node.count_publishers("/roll_state") == 0  # unconfigured: no topics at all
        assert driver.transition("configure"), driver.process.output()
        # Inactive: /diagnostics reports, roll_state and joint_states are silent.
        assert driver.wait(lambda: driver.diag()[1] == "connected, inactive", 5.0), driver.diag()
        assert driver.wait(lambda: driver.node.count_publishers("/roll_state") == 1, 5.0)
        driver.wait(lambda: False, 0.5)
        assert len(driver.states) == 0 and len(driver.joints) == 0
        # A profile while inactive is refused, with a StrokeResult saying why.
        driver.profile(1, duration=0.2, sweep_right=0.3, sweep_left=0.2)
        refused = driver.result_for(1, 5.0)
        assert refused is not None and (refused.status, refused.reason) == ("refused", "driver not active")
        assert math.isnan(refused.flown_roll)
        # Parameters are read at configure: while configured a change is refused with the reason.
        (result,) = driver.set_parameters(watchdog_timeout=0.3)
        assert not result.successful and "read at configure" in result.reason
        assert driver.transition("activate")
        assert driver.wait(lambda: len(driver.states) > 5 and len(driver.joints) > 5, 5.0)
        # A profile the planner could not have produced: refused, with the model's reason.
        driver.profile(2, duration=1e9, sweep_right=0.3, sweep_left=0.2)
        refused = driver.result_for(2, 5.0)
        assert refused is not None and refused.status == "refused" and "stroke duration" in refused.reason
        # Infeasible without a stroke: nothing to fly and no result (as the sim), but counted.
        driver.profiles.publish(DownstrokeProfile(command_id=3, feasible=False, reason="requested roll must be finite",
                                                  sweep_right=math.nan, sweep_left=math.nan,
                                                  peak_time_right=math.nan, peak_time_left=math.nan,
                                                  stroke_duration=0.1))
        # Malformed wing commands: a missing joint, names and positions of different lengths, NaN.
        driver.wing_commands.publish(JointState(name=["right_wing_flap"], position=[0.1]))
        driver.wing_commands.publish(JointState(name=["right_wing_flap", "left_wing_flap"], position=[0.1]))
        driver.stream(math.nan, 0.1)
        assert driver.wait(lambda: driver.diag_value("setpoints_rejected") == "3"
                           and driver.diag_value("profiles_without_stroke") == "1"
                           and driver.diag_value("profiles_refused") == "2", 5.0), driver.diag()
        assert driver.result_for(3, 0.5) is None
        # One out-of-range pair (clamped to 2.9 rad, then slowed to 8 rad/s), held until the watchdog (0.1 s, about
        # 50 re-sends at 500 Hz): counted once when it arrived, as the sim counts it; then the slow way to the safe pose
        # at preposition_speed is never shortened by the limiter.
        assert driver.diag_value("setpoints_clamped") == driver.diag_value("setpoints_rate_limited") == "0"
        driver.stream(5.0, 0.1)
        assert driver.wait(lambda: driver.diag_value("setpoints_clamped") != "0"
                           and driver.diag_value("phase") == "idle", 5.0), driver.diag()
        assert driver.diag_value("setpoints_clamped") == driver.diag_value("setpoints_rate_limited") == "1", \
            driver.diag()
        # Deactivate: silent again; cleanup: the publishers are gone.
        assert driver.transition("deactivate")
        driver.wait(lambda: False, 0.3)
        seen = len(driver.states)
        driver.wait(lambda: False, 0.5)
        assert len(driver.states) == seen
        assert driver.transition("cleanup")
        assert driver.wait(lambda: driver.node.count_publishers("/roll_state") == 0
                           and driver.node.count_publishers("/stroke_result") == 0, 5.0)
        assert driver.process.proc.poll() is None


# ---- what becomes of each stroke, and the first motion after a loss (issues 13.7, 13.9, 12.6) ---------------------

def maestro_pairs(emu, since: int = 0) -> list[tuple[float, float]]:
    """(right, left) [rad] of every target pair the Maestro emulator received after log entry ``since``, without the
    e-stop's "no pulses" (0)."""
    cal = CAL["maestro"]
    pairs = []
    for _, command in list(emu.log)[since:]:
        if command.op.name == "SET_MULTIPLE_TARGETS" and 0 not in command.values:
            values = dict(zip(range(command.channel, command.channel + len(command.values)), command.values))
            pairs.append(tuple(j.from_device(values[j.channel]) for j in cal.joints))
    return pairs


def assert_limited(pairs, cal) -> None:
    """Inside the angle limits, and at most the limiter's largest step (max_speed x 20 ms) + one unit apart."""
    for pair in pairs:
        for joint, angle in zip(cal.joints, pair):
            assert joint.min_angle <= angle <= joint.max_angle, (joint.name, angle)
    for before, after in zip(pairs, pairs[1:]):
        for joint, a, b in zip(cal.joints, before, after):
            assert abs(b - a) <= joint.max_speed * 0.02 + 1.0 / joint.scale + 1e-9, (joint.name, a, b)


def test_estop_and_device_restart_mid_stroke_are_reported_and_the_next_motion_is_limited(start_driver):
    cal = CAL["maestro"]
    with MaestroEmulator() as emu:
        driver = start_driver(port=emu.port, backend="maestro", calibration_file=str(CAL_DIR / "maestro.yaml"),
                              settle_time=0.05)
        assert driver.transition("configure") and driver.transition("activate"), driver.process.output()
        # A slow 2 s stroke (peak speed 2 x 1.6 / 2 = 1.6 rad/s), a second queued behind it.
        driver.profile(10, duration=2.0, sweep_right=1.6, sweep_left=1.2)
        driver.profile(11, duration=0.3, sweep_right=0.3, sweep_left=0.3)
        assert driver.wait(lambda: maestro_angles(emu)[0] > 0.6, 5.0), maestro_angles(emu)
        assert driver.estop().success
        cut = driver.result_for(10, 5.0)
        assert cut is not None and (cut.status, cut.reason) == ("interrupted", "e-stop"), cut
        queued = driver.result_for(11, 5.0)
        assert queued is not None and (queued.status, queued.reason) == ("refused", "e-stop before the stroke started")
        assert driver.wait(lambda: emu.targets[:2] == [0, 0], 2.0)
        where = maestro_pairs(emu)[-1]
        # Re-activation after the e-stop (the channels read 0): the first target is a limited step from there.
        since = len(emu.log)
        assert driver.state() == "inactive"  # the e-stop took the driver out of active
        assert driver.transition("activate")
        driver.profile(12, duration=0.3, sweep_right=0.3, sweep_left=0.2)
        flown = driver.result_for(12, 10.0)
        assert flown is not None and flown.status == "flown" and flown.reason == "", flown
        assert math.isnan(flown.max_wing_tracking_error)  # a Maestro measures no position
        after = maestro_pairs(emu, since)
        assert max(abs(a - b) for a, b in zip(after[0], where)) <= 8.0 * 0.02 + 1e-3, (where, after[0])
        # A device restart mid-stroke: reported interrupted at the loss, never "flown 0.0" from two sessions.
        driver.profile(13, duration=2.0, sweep_right=1.6, sweep_left=1.2)
        assert driver.wait(lambda: maestro_angles(emu)[0] > 0.6, 8.0), maestro_angles(emu)
        emu.replug()
        cut = driver.result_for(13, 5.0)
        assert cut is not None and cut.status == "interrupted" and cut.reason.startswith("link lost during"), cut
        driver.profile(14, duration=0.3, sweep_right=0.3, sweep_left=0.2)
        flown = driver.result_for(14, 15.0)
        assert flown is not None and flown.status == "flown", (flown, driver.diag())
        assert driver.transition("deactivate") and driver.transition("cleanup")
        # Across the e-stop, the re-activation and the restart: every target within the angle and speed limits.
        assert_limited(maestro_pairs(emu), cal)


def test_dynamixel_strokes_report_the_measured_tracking_error(start_driver, tmp_path):
    cal = CAL["dynamixel"]
    # Servos that slew at 4000 units/s = 6.1 rad/s (above the 5 rad/s limit) chase a stroke that peaks at
    # 2 x 0.5 / 0.4 = 2.5 rad/s, a stream period or two behind. The servos run in a process of their own: in this
    # one, a busy test thread holds them back (0.18 rad of "lag" in one loaded run).
    emu = DeviceProcess("dynamixel", tmp_path / "dxl", max_speed_units=4000.0).wait_ready()
    try:
        driver = start_driver(port=emu.port, backend="dynamixel", baud=BAUD["dynamixel"],
                              calibration_file=str(CAL_DIR / "dynamixel.yaml"), settle_time=0.05)
        assert driver.transition("configure") and driver.transition("activate"), driver.process.output()
        assert driver.wait(lambda: driver.diag_value("bus_watchdog_s") == "0.50", 5.0), driver.diag()
        assert emu.state()["bus_watchdog"] == {1: 25, 2: 25}  # set at the handshake: 25 x 20 ms
        driver.profile(20, duration=0.4, sweep_right=0.5, sweep_left=0.3)
        result = driver.result_for(20, 10.0)
        assert result is not None and result.status == "flown", result
        # The servos lag by a few ms at up to 2.5 rad/s: a measured error of some thousandths of a rad.
        assert 0.0005 < result.max_wing_tracking_error < 0.1, (result, driver.diag())
        # Its timing, whatever the machine's load: the largest gap between two of its setpoints (at least one stream
        # period, 0.4 s at most), and timing_ok exactly when that is within the budget /diagnostics states (a Dynamixel
        # bus moves as each setpoint arrives: three stream periods).
        budget = float(driver.diag_value("gap_budget_s"))
        assert budget == pytest.approx(3 / STREAM_RATE, rel=1e-5), driver.diag()
        assert 0.9 / STREAM_RATE <= result.max_setpoint_gap <= 0.4, result
        assert result.timing_ok == (result.max_setpoint_gap <= budget), result
        assert driver.transition("deactivate") and driver.transition("cleanup")
        for _, goals in emu.received():
            for joint in cal.joints:
                if joint.channel in goals:
                    assert joint.min_angle <= joint.from_device(goals[joint.channel]) <= joint.max_angle
    finally:
        emu.stop()


# ---- when the host goes: SIGINT/SIGTERM park through the lifecycle; a crash leaves each device's watchdog -----------

def dynamixel_pairs(emu, since: int = 0) -> list[tuple[float, float]]:
    cal = CAL["dynamixel"]
    return [tuple(j.from_device(goals[j.channel]) for j in cal.joints)
            for _, goals in list(emu.goal_log)[since:] if len(goals) == 2]


def test_sigint_parks_the_wings_through_the_lifecycle_and_the_bus_watchdog_holds_them(start_driver):
    """Issue 13.8: Ctrl-C sent no safe pose; the Dynamixel servos held mid-stroke with torque on."""
    cal = CAL["dynamixel"]
    with DynamixelEmulator(ids=(1, 2)) as emu:
        driver = start_driver(port=emu.port, backend="dynamixel", baud=BAUD["dynamixel"],
                              calibration_file=str(CAL_DIR / "dynamixel.yaml"))
        assert driver.transition("configure") and driver.transition("activate"), driver.process.output()
        assert stream_until(driver, 0.8, 0.5, lambda: max(abs(a - b) for a, b in
                                                           zip(dynamixel_angles(emu), (0.8, 0.5))) < 0.01,
                            timeout=10.0), dynamixel_angles(emu)
        since = len(emu.goal_log)
        driver.process.proc.send_signal(signal.SIGINT)
        # Streaming goes on while it exits: the driver is deactivated and ignores it.
        assert stream_until(driver, 0.8, 0.5, lambda: driver.process.proc.poll() is not None, timeout=15.0)
        assert driver.process.proc.returncode == 0, driver.process.output()
        parked = dynamixel_pairs(emu, since)
        # Parked at the safe pose, a limited step at a time (0.8 rad at preposition_speed 1 rad/s: many steps).
        assert parked and parked[-1] == pytest.approx((0.0, 0.0), abs=2e-3) and len(parked) > 100, parked[-3:]
        assert_limited([(0.8, 0.5)] + parked, cal)
        assert emu.torque(1) and emu.torque(2)
        # The host is gone: the Bus Watchdog (0.5 s) fires; the servos hold the safe pose and refuse goals.
        assert wait_for(lambda: emu.bus_watchdog(1) == -1 and emu.bus_watchdog(2) == -1, 3.0)
        assert dynamixel_angles(emu) == pytest.approx((0.0, 0.0), abs=2e-3)


def wait_for(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_sigterm_mid_stroke_reports_it_interrupted_and_parks(start_driver):
    cal = CAL["maestro"]
    with MaestroEmulator() as emu:
        driver = start_driver(port=emu.port, backend="maestro", calibration_file=str(CAL_DIR / "maestro.yaml"),
                              settle_time=0.05)
        assert driver.transition("configure") and driver.transition("activate"), driver.process.output()
        driver.profile(30, duration=2.0, sweep_right=1.6, sweep_left=1.2)
        assert driver.wait(lambda: maestro_angles(emu)[0] > 0.6, 5.0), maestro_angles(emu)
        driver.process.proc.send_signal(signal.SIGTERM)
        cut = driver.result_for(30, 10.0)
        assert cut is not None and (cut.status, cut.reason) == ("interrupted", "driver shutting down"), cut
        assert driver.wait(lambda: driver.process.proc.poll() is not None, 15.0)
        assert driver.process.proc.returncode == 0, driver.process.output()
        assert maestro_angles(emu) == pytest.approx((0.0, 0.0), abs=1e-3)
        assert_limited(maestro_pairs(emu), cal)


@pytest.mark.parametrize("backend", ["maestro", "dynamixel"])
def test_a_host_crash_leaves_the_wings_to_the_devices_own_watchdog(start_driver, backend):
    """kill -9: nothing on the host can act. Maestro: its serial timeout (set in the Maestro Control Center; here
    0.2 s, home "off") stops the pulses. Dynamixel: the Bus Watchdog the driver set stops the servos, torque on."""
    emulator = (MaestroEmulator(serial_timeout=0.2) if backend == "maestro" else DynamixelEmulator(ids=(1, 2)))
    angles = maestro_angles if backend == "maestro" else dynamixel_angles
    with emulator as emu:
        driver = start_driver(port=emu.port, backend=backend, baud=BAUD[backend],
                              calibration_file=str(CAL_DIR / f"{backend}.yaml"))
        assert driver.transition("configure") and driver.transition("activate"), driver.process.output()
        assert stream_until(driver, 0.4, 0.3, lambda: max(abs(a - b) for a, b in zip(angles(emu), (0.4, 0.3))) < 0.01,
                            timeout=10.0), angles(emu)
        driver.process.proc.kill()
        driver.process.proc.wait(10.0)
        if backend == "maestro":
            assert wait_for(lambda: emu.targets[:2] == [0, 0] and emu.errors & MaestroError.SERIAL_TIMEOUT, 3.0)
        else:
            assert wait_for(lambda: emu.bus_watchdog(1) == emu.bus_watchdog(2) == -1, 3.0)
            assert emu.torque(1) and emu.torque(2)
            assert dynamixel_angles(emu) == pytest.approx((0.4, 0.3), abs=0.01)  # stopped where they were


def test_the_stream_runs_apart_from_the_executor_a_stroke_flies_while_the_executor_is_blocked(ros_context):
    """Issue 21 item 2: the driver (in this process, its shipped defaults) streams from a thread of its own. After the
    profile is taken in, the executor is not spun at all (a callback that never returns, a flood of messages): the
    stroke still goes out to the Dynamixel bus, to its end pose, and its StrokeResult is published meanwhile. With the
    stream on an executor timer nothing would move until the executor ran again."""
    import rclpy
    from lifecycle_msgs.msg import State as LifecycleState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from rollflap_ros.driver_node import DriverNode
    from rollflap_ros.messages import RELIABLE_QOS
    from rollflap_ros.msg import StrokeResult

    with DynamixelEmulator() as emu:
        node = DriverNode(context=ros_context, parameter_overrides=[
            Parameter("port", value=emu.port), Parameter("backend", value="dynamixel"),
            Parameter("baud", value=BAUD["dynamixel"]),
            Parameter("calibration_file", value=str(CAL_DIR / "dynamixel.yaml"))])
        test = rclpy.create_node("stream_thread_test", context=ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        for n in (node, test):
            executor.add_node(n)
        results = []
        test.create_subscription(StrokeResult, "/stroke_result", results.append, RELIABLE_QOS)
        profiles = test.create_publisher(DownstrokeProfile, "/downstroke_profile", RELIABLE_QOS)
        try:
            assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
            assert node._state_machine.current_state[0] == LifecycleState.PRIMARY_STATE_ACTIVE
            deadline = time.monotonic() + 10.0
            while profiles.get_subscription_count() == 0 or not test.count_publishers("/stroke_result"):
                assert time.monotonic() < deadline, "no match"
                executor.spin_once(timeout_sec=0.05)
            # A slow stroke (the Dynamixel calibration's 5 rad/s limit): peak 2 x 0.5 / 0.4 = 2.5 rad/s.
            profiles.publish(DownstrokeProfile(command_id=77, feasible=True, profile="triangular",
                                               stroke_duration=0.4, sweep_right=0.5, sweep_left=0.4,
                                               peak_time_right=0.5, peak_time_left=0.5))
            taken = node._counts.copy()
            while node._streamer.phase.value not in ("preposition", "flying"):  # the profile is in the player
                assert time.monotonic() < deadline + 10.0, ("profile not taken in", taken)
                executor.spin_once(timeout_sec=0.01)
            # From here the executor is blocked: this thread only watches the bus, in the emulator.
            blocked_at, seen = time.monotonic(), len(emu.goal_log)
            cal = CAL["dynamixel"]

            def at_end_pose(goals) -> bool:
                return 1 in goals and 2 in goals and abs(cal.right.from_device(goals[1]) - 0.5) < 2e-3 \
                    and abs(cal.left.from_device(goals[2]) - 0.4) < 2e-3

            while not any(at_end_pose(goals) for _, goals in list(emu.goal_log)[seen:]):
                assert time.monotonic() - blocked_at < 20.0, ("the stroke did not fly while the executor was "
                                                               "blocked", dynamixel_angles(emu))
                time.sleep(0.01)
            end = time.monotonic() + 10.0
            while node._counts["strokes_flown"] == 0:  # its result is published by the stream thread too
                assert time.monotonic() < end, node._counts
                time.sleep(0.01)
            blocked_for = time.monotonic() - blocked_at
            # The executor runs again: the result published meanwhile arrives.
            end = time.monotonic() + 10.0
            while not results:
                assert time.monotonic() < end, "no StrokeResult"
                executor.spin_once(timeout_sec=0.05)
            [result] = results
            assert result.command_id == 77 and result.status == "flown", result
            budget = node._streamer.gap_budget
            assert result.timing_ok == (result.max_setpoint_gap <= budget)
            print(f"\nstroke flown with the executor blocked for {blocked_for:.2f} s: largest setpoint gap "
                  f"{result.max_setpoint_gap * 1e3:.1f} ms (budget {budget * 1e3:.0f} ms), timing_ok "
                  f"{result.timing_ok}; stream thread {node._stream.realtime}, {node._stream.skipped} deadlines "
                  "skipped")
        finally:
            node.trigger_deactivate()
            node.trigger_cleanup()
            executor.shutdown()
            test.destroy_node()
            node.destroy_node()
