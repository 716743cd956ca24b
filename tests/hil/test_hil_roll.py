"""Hardware in the loop: planner -> driver -> pty -> rig (emulated, or real with ROLLFLAP_HIL_PORT) -> telemetry ->
/roll_state and /stroke_result.

Tolerance: |flown - predicted| <= 0.25 deg + 2 % of |predicted| (10, -20, 30 deg: 0.45, 0.65, 0.85 deg), 1.5-2.8x
the worst stroke measured under heavy load with rig protocol v2 (docs/measurements.md, "The HIL roll tolerance").
The emulated rig's physics is the sim's RigSimulator, so the prediction and the rig share one model.
A stroke whose stream stalled (a gap of more than three stream periods, 6 ms, between the stroke's setpoints, or a
setpoint later than its due time) did not fly the planned stroke: it is flown again, at most nine times, and
reported.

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
from rollflap_ros.domain.limits import WING_MAX_SPEED
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.messages import cycle_profile, stroke_from_msg
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.return_stroke import plan_return, predict
from rollflap_ros.msg import DownstrokeProfile, RollCommand
from support import REPO, installed_executable, wait_for_match

pytestmark = [pytest.mark.hil, pytest.mark.ros]
ABSOLUTE, RELATIVE = math.radians(0.25), 0.02  # see the module docstring
# s: a gap in a stroke's setpoint stream of three stream periods: the rig then flies a chord of the planned motion
# (docs/measurements.md, "Stalled strokes").
STALL = 0.006
# The largest tracking error a device that plays every setpoint on time can show [rad]: its servos move in a line
# from one due setpoint to the next, so a frame is at most the motion (at the rig's speed limit) between two due
# setpoints from the one due at its instant, plus one frame period. Between two setpoints lies one stream period, or
# the stroke's largest gap when its stream stalled (up to STALL here: a loaded run measured 0.286 rad against the
# 0.24 rad a 2-period bound gives). Comparing with the setpoint sent last, as the driver once did, added the 20 ms
# playout delay's motion: 0.68-1.17 rad.
PERIOD = 1.0 / 500.0  # the driver's default stream_rate, 500 Hz


def tracking_bound(gap: float) -> float:
    return WING_MAX_SPEED * (max(gap, PERIOD) + PERIOD)
ATTEMPTS = 10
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
    assert wait_for_match(driver, driver.commands, subscriber="/planner", timeout=15.0), planner.output()
    assert driver.wait(lambda: len(driver.states) > 0, 15.0), planner.output()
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
    counts = rig.emulator.state() if rig.emulator is not None else dict(setpoints=0, late=0)
    before, late_before = counts["setpoints"], counts["late"]
    driver.commands.publish(RollCommand(id=command_id, roll_angle=math.radians(roll_deg), stroke_duration=0.1))
    assert driver.wait(lambda: len(driver.results) > n, 10.0), driver.process.output()
    result = driver.results.messages[-1]
    gap, late = stream_stall(rig, before=before, late_before=late_before) if rig.emulator is not None else (0.0, 0)
    return result, gap, late


def stream_stall(rig, *, before: int, late_before: int) -> tuple[float, int]:
    """(longest arrival gap [s], setpoints later than their due time) of the stroke the emulated rig flew since it
    had applied ``before`` setpoints and counted ``late_before`` late ones. The stroke's own setpoints are the first
    run of moving ones (a down-stroke and its return are one run), and the one before the first: a gap while the
    wings rest at the start pose changes nothing, a gap in mid-stroke makes the rig fly a chord of the planned
    motion."""
    log = rig.emulator.setpoints(before)
    moving = [k for k in range(1, len(log)) if log[k][1:] != log[k - 1][1:]]
    stroke = moving[:1]
    while stroke and stroke[-1] + 1 in moving:  # the first run of moving setpoints: the stroke (then the wings hold)
        stroke.append(stroke[-1] + 1)
    arrivals = [log[k][0] for k in ([stroke[0] - 1] + stroke if stroke else [])]
    gap = max((b - a for a, b in zip(arrivals, arrivals[1:])), default=0.0)
    return gap, rig.emulator.state()["late"] - late_before


def test_flown_roll_matches_the_profiles_prediction(hil):
    rig, driver = hil
    errors, tracking, refown = [], [], 0
    for command_id, roll_deg in enumerate((10.0, -20.0, 30.0), start=1):
        for attempt in range(ATTEMPTS):
            result, gap, late = fly(rig, driver, command_id * 10 + attempt, roll_deg)
            if gap <= STALL and not late:
                break
            refown += 1
            print(f"\nHIL: the {roll_deg:+.0f} deg stroke's setpoint stream stalled ({gap * 1e3:.0f} ms gap, "
                  f"{late} setpoint(s) later than the playout buffer): flown again")
        assert result.command_id == command_id * 10 + attempt and result.servo_model == "hardware"
        assert result.setpoints_clamped == 0 and result.setpoints_rejected == 0
        # The result tells its timing: the budget is three 2 ms stream periods (not the rig link's 20 ms playout
        # delay: that absorbs late arrival, not missing samples), and timing_ok is exactly "every gap between the
        # stroke's setpoints within it".
        assert float(driver.diag_value("gap_budget_s")) == pytest.approx(0.006), driver.diag()
        assert result.max_setpoint_gap > 0.0 and result.timing_ok == (result.max_setpoint_gap <= 0.006)
        errors.append(math.degrees(result.flown_roll - result.predicted_roll))
        assert abs(result.flown_roll - result.predicted_roll) <= ABSOLUTE + RELATIVE * abs(result.predicted_roll), \
            (errors, gap, late)
        assert abs(result.final_roll_rate) < 0.2
        tracking.append(result.max_wing_tracking_error)
        if rig.emulator is not None:  # a real device's servos lag as they do
            assert 0.0 < result.max_wing_tracking_error <= tracking_bound(gap), (tracking, gap, tracking_bound(gap))
        assert driver.states.messages[-1].source == "hardware"
    print(f"\nHIL {rig.variant}: flown - predicted roll [deg] for 10, -20, 30 deg: "
          + ", ".join(f"{e:+.3f}" for e in errors) + (f" ({refown} stroke(s) flown again)" if refown else "")
          + "; max wing tracking error [rad]: " + ", ".join(f"{e:.3f}" for e in tracking))


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6),
                          st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308]))


def test_a_cycles_rolls_are_read_at_the_down_strokes_and_the_returns_ends(hil):
    """A profile with a planned return (what the controller flies): the driver reads ``flown_roll`` and
    ``final_roll_rate`` at the down-stroke's end, while the return already flies, and the return's at its own end,
    as the sim does. Truth: the model's prediction at the emulated rig's own C* (1), from rest (``predict`` for the
    down-stroke, ``plan_return`` from the rate it leaves); the roll tolerances are this module's, the rates' 0.05
    rad/s + 5 %. Read 30 ms later, the down-stroke's roll would include 30 ms of the return (about 0.03 rad here).
    A stalled stream is flown again, as in the test above."""
    rig, driver = hil
    if rig.emulator is None:
        pytest.skip("the emulated rig's model is known; a real rig's is not")
    down = DownstrokeProfile(feasible=True, profile="triangular", stroke_duration=0.1, sweep_right=1.5,
                             sweep_left=1.2, peak_time_right=0.5, peak_time_left=0.5)
    params = ModelParams(c_star=1.0)
    roll_d, rate_d = predict(params=params, stroke_duration=0.1, stroke=stroke_from_msg(down))
    back = plan_return(params=params, stroke_duration=0.1, profile="triangular", sweep_right=1.5, sweep_left=1.2,
                       duration=0.3, initial_roll_rate=rate_d)
    assert back.feasible and abs(rate_d) > 0.3, (back, rate_d)  # the down-stroke leaves a rate the return arrests
    down.predicted_roll = down.requested_roll = roll_d
    down.predicted_roll_rate = rate_d
    flown, refown = None, 0
    for attempt in range(ATTEMPTS):
        rig.recentre(driver)
        counts = rig.emulator.state()
        before, late_before = counts["setpoints"], counts["late"]
        command_id = 500 + attempt
        driver.profiles.publish(cycle_profile(down, return_plan=back, command_id=command_id))
        flown = driver.result_for(command_id, 10.0)
        assert flown is not None, driver.process.output()
        gap, late = stream_stall(rig, before=before, late_before=late_before)
        if gap <= STALL and not late:
            break
        refown += 1
    assert flown.status == "flown" and flown.setpoints_clamped == 0, flown
    rows = [("down roll", flown.flown_roll, roll_d, ABSOLUTE + RELATIVE * abs(roll_d)),
            ("down end rate", flown.final_roll_rate, rate_d, 0.05 + 0.05 * abs(rate_d)),
            ("return roll", flown.return_roll, back.predicted_roll, ABSOLUTE + RELATIVE * abs(back.predicted_roll)),
            ("return end rate", flown.return_roll_rate, back.predicted_roll_rate, 0.05)]
    print("\nHIL cycle (flown, predicted): " + ", ".join(f"{name} {a:+.4f}, {b:+.4f}" for name, a, b, _ in rows)
          + (f" ({refown} flown again after a stall)" if refown else ""))
    for name, measured, predicted, tolerance in rows:
        assert abs(measured - predicted) <= tolerance, (name, measured, predicted, rows)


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
