"""Hardware in the loop: planner -> driver -> pty -> rig (emulated, or real with ROLLFLAP_HIL_PORT) -> telemetry ->
/roll_state and /stroke_result.

Tolerance: |flown - predicted| <= 0.25 deg + 2 % of |predicted| (10, -20, 30 deg: 0.45, 0.65, 0.85 deg), from
measurements with rig protocol v2 (SETPOINT carries the driver's timestamp and the rig plays the stream on the
driver's time base, docs/rig-protocol.md), 2026-12-12, this 2-core machine, flown - predicted over DDS for 10, -20,
30 deg, each run flying every command 4 times with no stall retry:
* 84 strokes, one or two busy-loop processes beside the test (load 2-3): |err| max 0.069 deg, 0.3 % of the
  prediction, p99 0.06; 24 more under heavier load (4, other engineers' tests too) without a stall: max 0.30 deg
  (30 deg), 0.26 deg (10 deg, a frame later than the playout buffer), except one at 2.0 deg that the emulator
  played 14 ms late after falling behind wall time (since fixed: RigEmulator shifts its HostClock with it);
* stamped when encoded instead of at the tick's poll (see RigBackend._sample_time): 120 strokes unloaded max 0.38,
  60 with one busy loop max 1.56 deg, which is why the stamp is the tick's.
So the bound is 1.5-2.8x the worst stroke measured under heavy load and 6x the worst under moderate load.
Before v2 (the rig timed each setpoint by its arrival, 8 ms playout): the delay from the driver's sample to the
arrival, which the rig could not see, spread within a stroke by 1-5 ms (max 11 ms), and the same strokes flew
|err| p50 0.1-0.2, p90 0.67, p99 1.42, max 1.55 deg (57 strokes), up to 2.9 deg (30 deg, 21 strokes on the day v2
was made, one of 7 runs failing the former 0.3 deg + 10 % bound). With v2 the link's jitter only uses up the
playout buffer: a setpoint may come up to 8 ms later than the fastest frame of the last second and still be on time.
What is left is the driver's own timing (a timer tick a few ms late samples the stroke on a chord) and frames
held longer than the buffer. The emulated rig's physics is the sim's RigSimulator, so the prediction and the rig
share one model.
A stroke whose stream stalled is flown again, at most twice, and reported: an arrival gap longer than the rig's
longest hold (20 ms), or a setpoint that came after its due time (more than the 8 ms buffer late; the emulated
rig counts them). v2 does not help there: the wings stood still, so it is not the planned stroke. Seen in 1 of 24
strokes unloaded; under heavy load (a busy loop and other engineers' tests, load 2.5) 3 of 36 strokes had a gap
and 12 a late setpoint; of those without a gap, the late ones flew up to 2.6 deg off, the rest at most 0.11 deg.

Real device: set ROLLFLAP_HIL_PORT (and ROLLFLAP_HIL_BACKEND, default rig; ROLLFLAP_HIL_CALIBRATION, default the
example file). The real rig must come to rest at the stroke-start pose between trials.
"""
from __future__ import annotations

import math
import os
import time

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hil.driver_client import DriverClient, driver_args
from hil.support_hil import RigProcess
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.msg import DownstrokeProfile, RollCommand
from support import REPO, installed_executable

pytestmark = [pytest.mark.hil, pytest.mark.ros]
ABSOLUTE, RELATIVE = math.radians(0.25), 0.02  # see the module docstring
STALL = 0.02  # s: an arrival gap longer than the rig's longest hold (RigEmulator servo_max_interval)
REAL_PORT = os.environ.get("ROLLFLAP_HIL_PORT", "")
VARIANTS = ["emulated", pytest.param("real", marks=pytest.mark.skipif(
    not REAL_PORT, reason="real-device HIL skipped: set ROLLFLAP_HIL_PORT (and ROLLFLAP_HIL_BACKEND, "
                          "ROLLFLAP_HIL_CALIBRATION) to run these tests against a device"))]


class Rig:
    def __init__(self, variant, tmp_path):
        self.variant = variant
        if variant == "emulated":
            self.emulator = RigProcess(str(tmp_path / "rig-tty"))
            self.port, self.backend = self.emulator.port, "rig"
            self.calibration = str(REPO / "launch_scripts" / "calibration" / "rig.yaml")
        else:
            self.emulator = None
            self.port = REAL_PORT
            self.backend = os.environ.get("ROLLFLAP_HIL_BACKEND", "rig")
            self.calibration = os.environ.get("ROLLFLAP_HIL_CALIBRATION",
                                              str(REPO / "launch_scripts" / "calibration" / f"{self.backend}.yaml"))

    def recentre(self, driver: DriverClient) -> None:
        """Between trials: body at rest (emulated: the operator's re-centring; real: wait for it)."""
        assert driver.wait(lambda: driver.states.messages and max(
            abs(driver.states.messages[-1].wing_right), abs(driver.states.messages[-1].wing_left)) < 1e-3, 5.0)
        if self.emulator is not None:
            self.emulator.recentre()
            time.sleep(0.02)
        else:
            assert driver.wait(lambda: abs(driver.states.messages[-1].roll_rate) < 0.01, 30.0), \
                "the real rig did not come to rest"


@pytest.fixture(scope="module")
def module_tmp(tmp_path_factory):
    return tmp_path_factory.mktemp("hil")


@pytest.fixture(params=VARIANTS)
def hil(request, ros_context, start_process, tmp_path):
    rig = Rig(request.param, tmp_path)
    planner = start_process([installed_executable("planner_node"), "--ros-args", "-p", "c_star:=1.0",
                             "-p", "stroke_duration:=0.1"], name="planner")
    driver_proc = start_process(driver_args(port=rig.port, backend=rig.backend, baud=1000000,
                                            calibration_file=rig.calibration, settle_time=0.05,
                                            watchdog_timeout=0.15), name="driver")
    driver = DriverClient(ros_context, driver_proc)
    assert driver.transition("configure"), driver_proc.output()
    assert driver.transition("activate"), driver_proc.output()
    assert driver.wait(lambda: driver.commands.get_subscription_count() > 0 and len(driver.states) > 0, 15.0), \
        planner.output()
    # The planner's profiles reach the driver only once its publisher matched the driver's subscription: the driver
    # counts the matched publishers (the planner and this client) in /diagnostics.
    assert driver.wait(lambda: int(driver.diag_value("profile_publishers", "0")) >= 2, 15.0), driver.diag()
    yield rig, driver
    driver.transition("deactivate")
    driver.close()
    if rig.emulator is not None:
        rig.emulator.stop()


def fly(rig, driver, command_id: int, roll_deg: float):
    """One trial: re-centre, command, wait for the result; also the longest setpoint gap the emulated rig saw and how
    many setpoints came after their due time there (the wings held: the rig's StreamServo counts them)."""
    rig.recentre(driver)
    n = len(driver.results)
    before = len(rig.emulator.setpoints()) if rig.emulator is not None else 0
    late_before = sum(rig.emulator.playout()["late"]) if rig.emulator is not None else 0
    driver.commands.publish(RollCommand(id=command_id, roll_angle=math.radians(roll_deg), stroke_duration=0.1))
    assert driver.wait(lambda: len(driver.results) > n, 10.0), driver.process.output()
    result = driver.results.messages[-1]
    gap, late = 0.0, 0
    if rig.emulator is not None:
        arrivals = [t for t, _, _ in rig.emulator.setpoints()[before:]]
        gap = max((b - a for a, b in zip(arrivals, arrivals[1:])), default=0.0)
        late = sum(rig.emulator.playout()["late"]) - late_before
    return result, gap, late


def test_flown_roll_matches_the_profiles_prediction(hil):
    rig, driver = hil
    errors, refown = [], 0
    for command_id, roll_deg in enumerate((10.0, -20.0, 30.0), start=1):
        for attempt in range(3):
            result, gap, late = fly(rig, driver, command_id * 10 + attempt, roll_deg)
            if gap <= STALL and not late:
                break
            refown += 1
            print(f"\nHIL: the {roll_deg:+.0f} deg stroke's setpoint stream stalled ({gap * 1e3:.0f} ms gap, "
                  f"{late} setpoint(s) later than the playout buffer): flown again")
        assert result.command_id == command_id * 10 + attempt and result.servo_model == "hardware"
        assert result.setpoints_clamped == 0 and result.setpoints_rejected == 0
        errors.append(math.degrees(result.flown_roll - result.predicted_roll))
        assert abs(result.flown_roll - result.predicted_roll) <= ABSOLUTE + RELATIVE * abs(result.predicted_roll), \
            (errors, gap, late)
        assert abs(result.final_roll_rate) < 0.2
        assert driver.states.messages[-1].source == "hardware"
    print(f"\nHIL {rig.variant}: flown - predicted roll [deg] for 10, -20, 30 deg: "
          + ", ".join(f"{e:+.3f}" for e in errors) + (f" ({refown} stroke(s) flown again)" if refown else ""))


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6),
                          st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308]))


def test_no_command_of_any_kind_makes_a_setpoint_leave_the_limits(hil):
    rig, driver = hil
    if rig.emulator is None:
        pytest.skip("checked at the emulator's input; a real device cannot report every setpoint it got")
    cal = load_calibration(rig.calibration)

    @settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.lists(st.tuples(finite_or_not, finite_or_not), min_size=1, max_size=6),
           st.tuples(finite_or_not, finite_or_not, finite_or_not, finite_or_not,
                     st.one_of(finite_or_not, st.floats(1e-3, 0.3))))
    def check(stream, profile):
        for right, left in stream:
            driver.stream(right, left)
        sweep_r, sweep_l, p_r, p_l, duration = profile
        driver.profiles.publish(DownstrokeProfile(command_id=999, feasible=True, profile="triangular",
                                                  stroke_duration=duration, sweep_right=sweep_r, sweep_left=sweep_l,
                                                  peak_time_right=p_r, peak_time_left=p_l))
        driver.wait(lambda: False, 0.05)

    check()
    driver.wait(lambda: False, 0.3)
    log = rig.emulator.setpoints()
    assert len(log) > 100
    for joint, index in zip(cal.joints, (1, 2)):
        values = [entry[index] for entry in log]
        assert all(math.isfinite(v) for v in values)
        assert min(values) >= joint.min_angle - 1e-6 and max(values) <= joint.max_angle + 1e-6
    assert driver.process.proc.poll() is None
