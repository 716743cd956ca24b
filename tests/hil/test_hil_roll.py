"""Hardware in the loop: planner -> driver -> pty -> rig (emulated, or real with ROLLFLAP_HIL_PORT) -> telemetry ->
/roll_state and /stroke_result, with two CPU-bound processes beside it the whole time (a busy lab PC).

The rig link v3 hands each stroke to the rig, which plays it on its own clock (docs/rig-protocol.md, "Strokes"), so
the host's timing cannot bend it: every stroke is flown once, under load, and must come out as planned, reported
``timing_ok`` with no setpoint streamed (gap 0). Nothing is flown again and nothing is skipped for load.
Tolerance: |flown - predicted| <= 0.25 deg + 2 % of |predicted| (10, -20, 30 deg: 0.45, 0.65, 0.85 deg).
The emulated rig's physics is the sim's RigSimulator; the prediction is the planner's (its own maps).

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
from rollflap_ros.domain.stroke import motion_bounds
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros.harness.load import cpu_load
from rollflap_ros.messages import cycle_profile, stroke_from_msg
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.return_stroke import plan_return, predict
from rollflap_ros.msg import DownstrokeProfile, RollCommand
from support import REPO, installed_executable, wait_for_match

pytestmark = [pytest.mark.hil, pytest.mark.ros]
ABSOLUTE, RELATIVE = math.radians(0.25), 0.02  # see the module docstring
# CPU-bound processes beside every test here, and the longest each may live [s].
LOAD, LOAD_SECONDS = 2, 300.0
# The largest tracking error of a stroke the rig plays itself [rad]: the telemetry's wing angles against the planned
# ones at each frame's own instant on the rig's clock; only the wire's micro-radian rounding separates them.
PLAYED_TRACKING = 1e-5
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
    with cpu_load(processes=LOAD, seconds=LOAD_SECONDS):
        yield from _hil(request, ros_context, start_process, tmp_path)


def _hil(request, ros_context, start_process, tmp_path):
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
    """One trial: re-centre, command, wait for the result."""
    rig.recentre(driver)
    n = len(driver.results)
    driver.commands.publish(RollCommand(id=command_id, roll_angle=math.radians(roll_deg), stroke_duration=0.1))
    assert driver.wait(lambda: len(driver.results) > n, 10.0), driver.process.output()
    return driver.results.messages[-1]


def test_flown_roll_matches_the_profiles_prediction(hil):
    rig, driver = hil
    errors, tracking = [], []
    for command_id, roll_deg in enumerate((10.0, -20.0, 30.0), start=1):
        result = fly(rig, driver, command_id, roll_deg)
        assert result.command_id == command_id and result.servo_model == "hardware"
        assert result.status == "flown", result
        assert result.setpoints_clamped == 0 and result.setpoints_rejected == 0
        errors.append(math.degrees(result.flown_roll - result.predicted_roll))
        assert abs(result.flown_roll - result.predicted_roll) <= ABSOLUTE + RELATIVE * abs(result.predicted_roll), \
            (errors, result)
        assert abs(result.final_roll_rate) < 0.2
        tracking.append(result.max_wing_tracking_error)
        if rig.emulator is not None:  # the rig played the stroke itself, on time, as planned
            assert result.timing_ok and result.max_setpoint_gap == 0.0, result
            assert 0.0 <= result.max_wing_tracking_error <= PLAYED_TRACKING, tracking
        assert driver.states.messages[-1].source == "hardware"
    print(f"\nHIL {rig.variant} beside {LOAD} CPU-bound processes: flown - predicted roll [deg] for 10, -20, 30 deg: "
          + ", ".join(f"{e:+.3f}" for e in errors) + "; max wing tracking error [rad]: "
          + ", ".join(f"{e:.2e}" for e in tracking))


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6),
                          st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308]))


def test_a_cycles_rolls_are_read_at_the_down_strokes_and_the_returns_ends(hil):
    """A profile with a planned return (what the controller flies): the driver reads ``flown_roll`` and
    ``final_roll_rate`` at the down-stroke's end, while the return already flies, and the return's at its own end,
    as the sim does. Truth: the model's prediction at the emulated rig's own C* (1), from rest (``predict`` for the
    down-stroke, ``plan_return`` from the rate it leaves); the roll tolerances are this module's, the rates' 0.05
    rad/s + 5 %. Read 30 ms later, the down-stroke's roll would include 30 ms of the return (about 0.03 rad here)."""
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
    rig.recentre(driver)
    driver.profiles.publish(cycle_profile(down, return_plan=back, command_id=500))
    flown = driver.result_for(500, 10.0)
    assert flown is not None, driver.process.output()
    assert flown.status == "flown" and flown.setpoints_clamped == 0, flown
    assert flown.timing_ok and flown.max_setpoint_gap == 0.0, flown  # the rig played the stroke and its return
    rows = [("down roll", flown.flown_roll, roll_d, ABSOLUTE + RELATIVE * abs(roll_d)),
            ("down end rate", flown.final_roll_rate, rate_d, 0.05 + 0.05 * abs(rate_d)),
            ("return roll", flown.return_roll, back.predicted_roll, ABSOLUTE + RELATIVE * abs(back.predicted_roll)),
            ("return end rate", flown.return_roll_rate, back.predicted_roll_rate, 0.05)]
    print("\nHIL cycle (flown, predicted): " + ", ".join(f"{name} {a:+.4f}, {b:+.4f}" for name, a, b, _ in rows))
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
    # The strokes the rig played itself (the valid profiles among them): inside the limits, within the speed limit.
    _, strokes = rig.emulator.played()
    for frame in strokes:
        stroke, back = frame.strokes()
        assert not cal.limiter().outside(**vars(motion_bounds(stroke=stroke, return_stroke=back))), frame
    assert driver.process.proc.poll() is None
