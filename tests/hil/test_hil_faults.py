"""Hardware in the loop, faults: planner -> driver -> pty -> emulated rig (in a process of its own), and what the
driver reports and sends when a stroke is cut by the e-stop or a device restart, or the driver is stopped by SIGINT.

Every command is answered: a cut stroke gets a StrokeResult "interrupted" with the reason (never a "flown" one made of
two device sessions), and what the rig received across the faults stayed inside the calibration's angle limits and
never moved faster than its speed limit allows in one step (max_speed x 20 ms, the limiter's largest step).
Emulated rig only: a real device cannot report every setpoint it got, and these tests cut it on purpose.
"""
from __future__ import annotations

import math
import time

import pytest

from hil.driver_client import DriverClient, driver_args
from hil.support_hil import RigProcess
from rollflap_ros.domain.stroke import motion_bounds
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.msg import RollCommand
from support import REPO, installed_executable, wait_for_match

pytestmark = [pytest.mark.hil, pytest.mark.ros]
CALIBRATION = str(REPO / "launch_scripts" / "calibration" / "rig.yaml")
CAL = load_calibration(CALIBRATION)


@pytest.fixture
def rig_driver(ros_context, start_process, tmp_path):
    rig = RigProcess(str(tmp_path / "rig-tty"))
    start_process([installed_executable("planner_node"), "--ros-args", "-p", "c_star:=1.0",
                   "-p", "stroke_duration:=0.1"], name="planner")
    proc = start_process(driver_args(port=rig.port, backend="rig", baud=1000000, calibration_file=CALIBRATION,
                                     settle_time=0.05, watchdog_timeout=0.15), name="driver")
    driver = DriverClient(ros_context, proc)
    assert driver.transition("configure"), proc.output()
    assert driver.transition("activate"), proc.output()
    assert wait_for_match(driver, driver.commands, subscriber="/planner", timeout=15.0), proc.output()
    assert driver.wait(lambda: len(driver.states) > 0, 15.0), proc.output()
    # The planner's profiles reach the driver only once its publisher matched the driver's subscription: the driver
    # counts the matched publishers (the planner and this client) in /diagnostics.
    assert driver.wait(lambda: int(driver.diag_value("profile_publishers", "0")) >= 2, 15.0), driver.diag()
    yield rig, driver
    driver.close()
    rig.stop()


def command(driver, command_id: int, roll_deg: float, duration: float) -> None:
    driver.commands.publish(RollCommand(id=command_id, roll_angle=math.radians(roll_deg), stroke_duration=duration))


def wait_for_wings(driver, rig, beyond: float, timeout: float) -> bool:
    """Spin until the emulated rig's right or left wing is past ``beyond`` [rad]."""
    return driver.wait(lambda: max(rig.state()["wings"]) > beyond, timeout)


def why(driver, rig) -> tuple:
    """What to print when a wait fails: the rig, the profiles and results seen, the driver's log and diagnostics."""
    level, message, values = driver.diag()
    keys = ("profile_publishers", "phase", "active", "link_state", "device_session", "profiles_refused",
            "profiles_without_stroke", "strokes_flown", "strokes_interrupted", "profile_latency_max_s")
    return (str({k: values.get(k) for k in keys[:3]}), rig.state(),
            [(p.command_id, p.feasible, p.reason) for p in driver.profiles_seen.messages],
            [(r.command_id, r.status, r.reason) for r in driver.results.messages], message,
            str({k: values.get(k) for k in keys}), driver.node.count_publishers("/downstroke_profile"),
            len(rig.setpoints()), rig.setpoints()[-3:],
            driver.process.output()[-3000:])


def assert_limited(setpoints, rig=None, *, first: int = 0) -> None:
    """(time, right, left) [s, rad] setpoints: inside the limits, and each step at most max_speed x 20 ms; ``first``:
    the index in the rig's log of ``setpoints[0]``.

    With ``rig``, also what it played itself (protocol v3): every stroke it accepted inside the limits at speeds
    within the speed limit, and the first setpoint after each such stroke one step from where the rig's wings were
    then (not from the setpoint before the stroke)."""
    resumes, strokes = rig.played() if rig is not None else ({}, [])
    for _, right, left in setpoints:
        for joint, angle in zip(CAL.joints, (right, left)):
            assert joint.min_angle - 1e-6 <= angle <= joint.max_angle + 1e-6, (joint.name, angle)
    for k, ((_, r0, l0), (_, r1, l1)) in enumerate(zip(setpoints, setpoints[1:])):
        r0, l0 = resumes.get(first + k + 1, (r0, l0))
        for joint, a, b in zip(CAL.joints, (r0, l0), (r1, l1)):
            assert abs(b - a) <= joint.max_speed * 0.02 + 2e-6, (joint.name, a, b, k, setpoints[max(0, k - 3):k + 4])
    for frame in strokes:
        stroke, back = frame.strokes()
        problem = CAL.limiter().outside(**vars(motion_bounds(stroke=stroke, return_stroke=back)))
        assert not problem, (frame, problem)


def test_an_estop_mid_stroke_is_reported_interrupted_and_the_rig_flies_again_after_reactivation(rig_driver):
    rig, driver = rig_driver
    # A 2 s stroke (the planner's 30 deg profile stretched in time): slow enough to be cut in mid-flight.
    command(driver, 1, 30.0, 2.0)
    command(driver, 2, 10.0, 0.1)  # queued behind it
    assert wait_for_wings(driver, rig, 0.3, 20.0), why(driver, rig)
    assert driver.estop().success
    cut, queued = driver.result_for(1, 5.0), driver.result_for(2, 5.0)
    assert cut is not None and (cut.status, cut.reason) == ("interrupted", "e-stop"), cut
    assert math.isfinite(cut.flown_roll)  # the roll up to the cut, measured by the rig's encoder in one session
    assert queued is not None and queued.status == "refused" and "e-stop" in queued.reason, queued
    assert driver.wait(lambda: rig.state()["status"] & 0b10, 2.0)  # the rig reports ESTOPPED: its servos are cut
    held = rig.state()["wings"]
    time.sleep(0.3)
    assert rig.state()["wings"] == held  # nothing moves while latched, not even the rig's own watchdog
    assert driver.state() == "inactive"  # the e-stop took the driver out of active
    command(driver, 4, 10.0, 0.1)  # while latched: answered at once, refused with the reason
    refused = driver.result_for(4, 5.0)
    assert refused is not None and refused.status == "refused" and refused.reason.startswith("e-stop latched"), \
        refused
    assert rig.state()["wings"] == held
    assert driver.transition("activate")
    command(driver, 3, 10.0, 0.1)
    flown = driver.result_for(3, 15.0)
    assert flown is not None and flown.status == "flown" and math.isfinite(flown.flown_roll), flown
    assert math.isfinite(flown.max_wing_tracking_error)  # the rig measures its wings
    assert_limited(rig.setpoints(), rig)


def test_a_device_restart_mid_stroke_is_reported_interrupted_and_the_next_stroke_flies(rig_driver):
    """Issue 13.9: a device restart mid-stroke was reported "flown" 0.0 from two device sessions."""
    rig, driver = rig_driver
    command(driver, 1, 30.0, 2.0)
    # The rig restarts itself once its wings are past 0.3 rad, mid-stroke: when this process polled them and then
    # asked for the restart, a loaded run's restart came after the 2 s stroke had ended (reported "flown").
    # The log goes on across the restart (the emulator object stays). The index of its first setpoint after the
    # restart is the one the rig marked at its power-up: asked for afterwards (len(rig.setpoints())), it counted the
    # first setpoints the driver streamed to the re-armed rig as before the restart (a loaded run's audit found
    # left_wing_flap 1.909802 -> 0.0 in one step there).
    restart = rig.replug(when_beyond=0.3, timeout=20.0)
    assert restart is not None, why(driver, rig)
    cut = driver.result_for(1, 5.0)
    assert cut is not None and cut.status == "interrupted" and cut.reason.startswith("link lost during"), cut
    # After the reconnect (the restarted rig's wings are at 0 again) the next stroke flies, from the start pose.
    command(driver, 2, 10.0, 0.1)
    flown = driver.result_for(2, 20.0)
    assert flown is not None and flown.status == "flown" and math.isfinite(flown.flown_roll), (flown, driver.diag())
    assert int(driver.diag_value("reconnects", "0")) >= 1 or driver.wait(
        lambda: int(driver.diag_value("reconnects", "0")) >= 1, 3.0)
    # Before and after the restart, inside the limits and the speed limit; the first setpoint after it is one
    # limited step from where the restarted rig reported its wings (the emulator powers up with them at 0).
    log = rig.setpoints()
    assert_limited(log[:restart], rig)
    assert_limited([(0.0, 0.0, 0.0)] + log[restart:], rig, first=restart - 1)


def test_sigint_parks_the_wings_and_the_driver_exits_cleanly(rig_driver):
    rig, driver = rig_driver
    command(driver, 1, 30.0, 2.0)
    assert wait_for_wings(driver, rig, 0.5, 20.0), why(driver, rig)
    n = len(rig.setpoints())
    status = driver.process.stop()  # SIGINT, as Ctrl-C
    assert status == 0, driver.process.output()
    cut = driver.result_for(1, 5.0)
    assert cut is not None and (cut.status, cut.reason) == ("interrupted", "driver shutting down"), cut
    parking = rig.setpoints()[n - 1:]
    assert parking[-1][1:] == pytest.approx((0.0, 0.0), abs=1e-6) and len(parking) > 20, parking[-3:]
    assert_limited(parking, rig, first=n - 1)
    assert max(abs(w) for w in rig.state()["wings"]) < 1e-3
