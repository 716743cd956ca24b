"""Hardware in the loop, issue 11's closed loop: FlyRoll goals through the driver and the emulated rig.

planner_node and controller_node (both start from C* = 1, I* = 0) -> driver_node (lifecycle: configured and
activated through its services; rig backend) -> pty -> the emulated rig
(:class:`~rollflap_ros.emulators.rig.RigEmulator` in a process of its own, :class:`hil.support_hil.RigProcess`,
hidden C* = 1.5, I* = 0.1, white noise of NOISE rad on its roll encoder) -> /roll_state. The goals and tolerances
are those of the sim's DDS test (tests/test_controller_node.py, whose FlyRoll client ``Rig`` and goal check
``_reached`` this test reuses), and what a goal achieved is judged from /roll_state as this test reads it after the
result, never from the controller's own result alone.

What the test asserts:

- 30 deg (absolute, from the rig's power-up roll): reached, |30 deg - roll| <= 0.5 deg and |roll rate| <= 0.01 rad/s
  on /roll_state after the result, in at most MOST_30 strokes. The rate /roll_state shows after each stroke falls:
  the last is at most HIL_RATE (the controller's default rate_tolerance, 0.005 rad/s) and below the largest before it.
- then 120 deg beyond the roll there (sent as an absolute target): reached within 0.5 deg in at most MOST_120
  strokes, at most HIL_RATE after the last stroke.
- the controller's estimates after each goal: C* within 2 % of the rig's hidden 1.5, I* within 0.01 of its 0.1.

Why more strokes than on the sim (4 and 6, tests/test_controller_node.py): this rig runs in real time, and the body
coasts while each cycle is fitted and planned, 3-7 s (a fit of about 1 s, a planner reload after the first, and a
plan of 10-20 planner calls, published a lead of 1.5 planning times after its measurement). The first, wrong model
leaves about -0.31 rad/s, on which the body coasts some 0.5 rad (ln(1 + k w t)/k, k = 2C*/(1 + 2I*)) before the
second cycle, more than one cycle nets (0.54 rad at most); and while the first one or two fits are still off (C*
1.64 after one cycle, 1.50 after four), a cycle leaves 0.01-0.06 rad/s, which carries the body a degree or more
during the next one's planning. The cycle plans for that coast, and the goal is reached once a cycle leaves less
than ``rate_tolerance``. Measured on this project's 2-core machine (3 runs): 30 deg in 3-4 strokes, 120 deg in
4-5, the estimates C* 1.496-1.502, I* 0.099-0.101 after the first cycle.
- every stroke the controller sent carried its planned return, and the driver flew it (status "flown", a finite
  return roll, no setpoint clamped or rejected), with the wings back at the stroke-start pose after each goal.
- every stroke was played by the rig itself (rig link v3: ``timing_ok``, no setpoint streamed during it), with two
  CPU-bound processes beside the whole test (a busy lab PC): nothing is skipped or flown again for load.

The rig is continuous (nothing re-centres the body between cycles); the driver flies each profile's planned return
itself and then holds the stroke-start pose until the next profile, with its default ``watchdog_timeout`` (0.2 s),
while the controller plans the next cycle for seconds (a fit and a planner reload): the watchdog guards streams and
a down-stroke's end pose, not the pose a planned return ended at.

Load: the driver streams 500 setpoints a second from Python, and a stroke and its return last 0.4 s; every reader of
its 500 Hz /roll_state and /joint_states costs the driver a send, so the driver client's own readers of those
(unused here) are dropped once it is active.
"""
from __future__ import annotations

import math
import time

import pytest

from hil.driver_client import DriverClient, driver_args
from hil.support_hil import RigProcess
from rollflap_ros.hardware.calibration import load_calibration
from rollflap_ros import controller_node
from rollflap_ros.harness.load import cpu_load
from support import REPO, NodeProcess, installed_executable
from test_controller_node import JUDGED_STATES, Rig, _reached

pytestmark = [pytest.mark.hil, pytest.mark.ros]
TRUE_C, TRUE_I, NOISE = 1.5, 0.1, 0.0005  # the hidden model; encoder noise [rad] as tests/hil/test_hil_campaign.py
CALIBRATION = str(REPO / "launch_scripts" / "calibration" / "rig.yaml")
# The planner's speed limit, given as hil.launch.py gives it: the calibration's max_speed, by the driver's loader.
MAX_WING_SPEED = min(joint.max_speed for joint in load_calibration(CALIBRATION).joints)
DRIVER = dict(backend="rig", baud=1000000, calibration_file=CALIBRATION)  # every other parameter at its default
# s of rig time after a stroke's result at which its residual rate is read: the controller's own CYCLE_MARGIN.
AFTER_RESULT = 0.05
MOST_30, MOST_120 = 6, 10  # strokes (see the module docstring)
GOAL_TIMEOUT = 120.0  # s
# CPU-bound processes beside the whole test, and the longest each may live [s].
LOAD, LOAD_SECONDS = 2, 600.0
# The controller's rate_tolerance [rad/s]: its shipped default (the node runs with every default but its debug log).
HIL_RATE = next(spec.default for spec in controller_node.CONTROLLER_PARAMS if spec.name == "rate_tolerance")


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class FlyRig(Rig):
    """The sim test's view of the running nodes, and for each of the controller's StrokeResults the first
    /roll_state stamped AFTER_RESULT after it (``residual``, by command id), kept as it comes: the view keeps only the
    last 40 s of states, less than a goal takes."""

    def __init__(self, context) -> None:
        self.residual: dict = {}
        self._judged = 0  # results given their residual state so far
        super().__init__(context)

    def _keep(self, into: list, *, ours: bool = False):
        keep = super()._keep(into, ours=ours)
        if into is not self.states:
            return keep

        def keep_state(msg) -> None:
            keep(msg)
            while self._judged < len(self.results):
                result = self.results[self._judged][1]
                if _stamp(msg) < _stamp(result) + AFTER_RESULT:
                    break
                self.residual[result.command_id] = msg
                self._judged += 1
        return keep_state


@pytest.fixture(scope="module")
def hil(tmp_path_factory):
    with cpu_load(processes=LOAD, seconds=LOAD_SECONDS):
        yield from _hil(tmp_path_factory)


def _hil(tmp_path_factory):
    import rclpy

    logs = tmp_path_factory.mktemp("hil_fly")
    started = time.monotonic()
    # The planner and the controller need no rig to start: they start while the rig's child process comes up.
    processes = [
        NodeProcess([installed_executable("planner_node"), "--ros-args", "-p", "c_star:=1.0", "-p", "i_star:=0.0",
                     "-p", "stroke_duration:=0.1", "-p", f"max_wing_speed:={MAX_WING_SPEED}"], logs / "planner.log",
                    cwd=REPO),
        # Debug: its log says, cycle by cycle, what it planned, what the rig flew and what it fitted.
        NodeProcess([installed_executable("controller_node"), "--ros-args", "--log-level", "roll_controller:=debug"], logs / "controller.log", cwd=REPO),
    ]
    emulator = None
    context = rclpy.context.Context()
    rclpy.init(context=context)
    driver = None
    try:
        emulator = RigProcess(str(logs / "rig-tty"), c_star=TRUE_C, i_star=TRUE_I, roll_noise=NOISE, noise_seed=18)
        processes.append(NodeProcess(driver_args(port=emulator.port, **DRIVER), logs / "driver.log", cwd=REPO))
        driver = DriverClient(context, processes[2])
        for sub in list(driver.node.subscriptions):  # see the module docstring ("Load")
            if sub.topic_name in ("/roll_state", "/joint_states"):
                driver.node.destroy_subscription(sub)
        assert driver.transition("configure"), processes[2].output()
        assert driver.transition("activate"), processes[2].output()
        # The controller's profiles reach the driver only once its publisher matched: the driver counts the matched
        # publishers of downstroke_profile (the planner, the controller, the driver client) in /diagnostics.
        assert driver.wait(lambda: int(driver.diag_value("profile_publishers", "0")) >= 3, 30.0), driver.diag()
        view = FlyRig(context)
        view.processes, view.driver, view.emulator = processes, driver, emulator
        assert view.client.wait_for_server(timeout_sec=60.0), [p.output() for p in processes]
        assert view.spin_until(lambda: len(view.states) > 10, timeout=15.0), processes[2].output()
        print(f"\nHIL fly: nodes and rig up in {time.monotonic() - started:.1f} s")
        yield view
    finally:
        if driver is not None:
            driver.transition("deactivate")
            driver.close()
        rclpy.try_shutdown(context=context)
        for process in processes:
            process.stop()
        if emulator is not None:
            emulator.stop()


def _residual_rates(hil, profiles) -> list[float]:
    """|roll rate| [rad/s] on the /roll_state this test read, AFTER_RESULT after each profile's StrokeResult (the
    rig's measurement, at the moment the controller judges the cycle by)."""
    assert hil.spin_until(lambda: all(p.command_id in hil.residual for p in profiles), timeout=5.0), \
        "no /roll_state after a stroke's result"
    return [abs(hil.residual[p.command_id].roll_rate) for p in profiles]


def _flew_every_return(hil, profiles, strokes: int) -> None:
    assert len(profiles) == strokes
    results = {r.command_id: r for _, r in hil.results}
    for p in profiles:
        assert p.return_duration_right > 0.0 and p.return_duration_left > 0.0
        flown = results[p.command_id]
        assert flown.status == "flown" and flown.servo_model == "hardware", flown
        assert math.isfinite(flown.return_roll) and math.isfinite(flown.return_roll_rate), flown
        assert flown.setpoints_clamped == 0 and flown.setpoints_rejected == 0, flown
        assert flown.timing_ok and flown.max_setpoint_gap == 0.0, flown  # the rig played it itself, on time
        # Issue 22 item 2: the return within the calibration's speed limit (peak joint speed 2 dphi / d), so that
        # the driver slows none of its setpoints.
        for sweep, duration in ((p.sweep_right, p.return_duration_right), (p.sweep_left, p.return_duration_left)):
            assert 2.0 * sweep / duration <= MAX_WING_SPEED * (1.0 + 1e-9), (p, MAX_WING_SPEED)
        assert flown.setpoints_rate_limited == 0, flown
    _, _, wing_right, wing_left = hil.roll_now()
    # The return ends at the stroke-start pose, where the rig's servos report the wings.
    assert abs(wing_right) < 1e-3 and abs(wing_left) < 1e-3, (wing_right, wing_left)


def _fly(hil, name: str, *, target: float, most: int, **goal) -> tuple:
    """Fly one goal and check that it reached ``target`` [rad] within ``most`` strokes; its feedback, profiles and
    residual rates."""
    started = time.monotonic()
    first = len(hil.profiles)
    arrived: list = []
    handle = hil.send(feedback=arrived, max_strokes=most, **goal)
    future = handle.get_result_async()
    while not future.done():
        assert time.monotonic() - started < GOAL_TIMEOUT, f"no result within {GOAL_TIMEOUT} s"
        hil.executor.spin_once(timeout_sec=0.02)
    answer = future.result()
    feedback = [f for _, f in arrived]
    profiles = [p for _, p in hil.profiles[first:]]
    roll, _, _, _ = hil.roll_now(count=JUDGED_STATES)
    rates = _residual_rates(hil, profiles)
    strokes = "; ".join(f"{f.stroke}: roll {math.degrees(f.roll):+.2f} deg, rate {f.roll_rate:+.4f} rad/s, "
                        f"C* {f.c_star_estimate:.3f}, I* {f.i_star_estimate:.3f}" for f in feedback)
    print(f"\nHIL fly {name}: {answer.result.reason!r} after {answer.result.strokes} strokes in "
          f"{time.monotonic() - started:.1f} s, error on /roll_state {math.degrees(target - roll):+.3f} deg, "
          f"|rate| after each stroke on /roll_state {[round(r, 4) for r in rates]} rad/s; feedback {strokes}")
    _reached(hil, answer, feedback, target=target, most=most)
    _flew_every_return(hil, profiles, answer.result.strokes)
    learnt = feedback[-1]
    assert learnt.c_star_estimate == pytest.approx(TRUE_C, rel=0.02), strokes
    assert learnt.i_star_estimate == pytest.approx(TRUE_I, abs=0.01), strokes
    return feedback, profiles, rates


def test_30_then_120_deg_goals_on_the_emulated_rig_are_reached_within_half_a_degree_and_the_rate_falls(hil):
    _, _, rates = _fly(hil, "30 deg", target=math.radians(30.0), most=MOST_30, target_roll=math.radians(30.0))
    assert rates[-1] <= HIL_RATE and (len(rates) == 1 or rates[-1] < max(rates[:-1])), rates

    start, _, _, _ = hil.roll_now(count=JUDGED_STATES)
    # Sent as the absolute target start + 120 deg: a relative goal's origin is the controller's reading at
    # acceptance, which this test can only approach by its own reading before it sends the goal, and the body still
    # drifts at up to HIL_RATE between the two (a CI run with the origin one noisy sample each: reached 0.49 deg off
    # the controller's origin, 0.52 deg off the test's).
    _, _, rates = _fly(hil, "120 deg further", target=start + math.radians(120.0), most=MOST_120,
                       target_roll=start + math.radians(120.0))
    assert rates[-1] <= HIL_RATE, rates
    assert hil.driver.state() == "active"  # (its service call also takes the driver's queued /diagnostics)
    print(f"HIL fly: driver {hil.driver.diag()[1]!r}, rig {hil.emulator.state()}")
