"""sim_node over real DDS: flying profiles (ideal and lagged servos), streaming, reset, fast mode, realtime stamps,
bad setpoints, diagnostics, namespaces; and, without ROS, the realtime tick budget. (Bad and abusive input:
tests/test_sim_faults.py.)"""
from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from rollflap_ros.model.dynamics import simulate
from rollflap_ros.model.params import ModelParams
from rollflap_ros.model.return_stroke import plan_return
from rollflap_ros.model.zero_momentum import solve_peak_times
from rollflap_ros.msg import DownstrokeProfile, RollState, StrokeResult
from rollflap_ros.sim_node import TickBudget, TicksDue
from support import Collector, installed_executable, spin_until, wait_for_match

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
PARAMS = ModelParams(c_star=1.0)


def reference_profile(command_id: int, sweep_right_deg: float, sweep_left_deg: float) -> DownstrokeProfile:
    """A zero-momentum profile and its roll, from the adaptive reference integrator (not the sim's stepper)."""
    right, left = math.radians(sweep_right_deg), math.radians(sweep_left_deg)
    solution = solve_peak_times(params=PARAMS, profile="triangular", sweep_right=right, sweep_left=left)
    assert bool(solution.feasible)
    p_r, p_l = float(solution.peak_right), float(solution.peak_left)
    truth = simulate(params=PARAMS, profile="triangular", sweep_right=right, sweep_left=left,
                     peak_right=p_r, peak_left=p_l)
    return DownstrokeProfile(command_id=command_id, feasible=True, profile="triangular", c_star=1.0,
                             stroke_duration=0.1, sweep_right=right, sweep_left=left, peak_time_right=p_r,
                             peak_time_left=p_l, requested_roll=truth.roll_final, predicted_roll=truth.roll_final)


class Rig:
    """The test's view of a running sim: publishers, collectors and a spin helper."""

    def __init__(self, context, process, topics: str = ""):
        """``topics``: the namespace the sim's topics are in ("" for none, "/rig_a")."""
        self.process = process
        self.node = rclpy.create_node("sim_test_client" + topics.replace("/", "_"), context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.results, self.states, self.joints, self.diagnostics = Collector(), Collector(), Collector(), Collector()
        self.node.create_subscription(StrokeResult, f"{topics}/stroke_result", self.results, QOS)
        self.node.create_subscription(RollState, f"{topics}/roll_state", self.states, qos_profile_sensor_data)
        self.node.create_subscription(JointState, f"{topics}/joint_states", self.joints, qos_profile_sensor_data)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics, 10)
        self.profiles = self.node.create_publisher(DownstrokeProfile, f"{topics}/downstroke_profile", QOS)
        self.wing_commands = self.node.create_publisher(JointState, f"{topics}/wing_commands", 10)
        assert self.wait(lambda: len(self.states) > 0, 20.0), process.output()
        assert wait_for_match(self, self.profiles, self.wing_commands, timeout=20.0), \
            process.output()

    def wait(self, predicate, timeout):
        return spin_until(self.node, predicate, timeout=timeout, executor=self.executor)

    def fly(self, profile: DownstrokeProfile) -> StrokeResult:
        before = len(self.results)
        self.profiles.publish(profile)
        assert self.wait(lambda: len(self.results) > before, 10.0), self.process.output()
        return self.results.messages[-1]

    def stream(self, right: float, left: float) -> None:
        self.wing_commands.publish(JointState(name=["right_wing_flap", "left_wing_flap"], position=[right, left]))


@pytest.fixture
def start_sim(ros_context, start_process):
    rigs = []

    def start(*overrides: str, remap: tuple[str, ...] = (), topics: str = "") -> Rig:
        args = [installed_executable("sim_node"), "--ros-args", "-p", "c_star:=1.0", "-p", "stroke_duration:=0.1"]
        for override in overrides:
            args += ["-p", override]
        for rule in remap:
            args += ["-r", rule]
        rig = Rig(ros_context, start_process(args, name="sim"), topics=topics)
        rigs.append(rig)
        return rig

    yield start
    for rig in rigs:
        rig.node.destroy_node()


@pytest.mark.ros
def test_a_profile_flown_with_ideal_servos_ends_at_the_predicted_roll_with_the_momentum_arrested(start_sim):
    rig = start_sim("trial_from_rest:=true")  # two trials from rest: the second is the first mirrored
    profile = reference_profile(5, 60.0, 120.0)
    result = rig.fly(profile)
    assert result.command_id == 5 and result.servo_model == "ideal"
    assert result.status == "flown" and result.reason == ""
    assert result.timing_ok is True and result.max_setpoint_gap == 0.0  # the sim plays a stroke on its own clock
    assert abs(math.degrees(result.flown_roll - profile.predicted_roll)) <= 0.05
    assert abs(result.final_roll_rate) <= 0.05  # rad/s; peak roll rates in this stroke are ~10 rad/s
    assert result.roll_error == pytest.approx(result.flown_roll - result.predicted_roll)
    # The same stroke mirrored rolls the other way.
    mirrored = rig.fly(reference_profile(6, 120.0, 60.0))
    assert mirrored.flown_roll == pytest.approx(-result.flown_roll, abs=math.radians(0.05))


@pytest.mark.ros
def test_a_lagged_servo_model_costs_roll_and_the_cost_is_reported(start_sim):
    rig = start_sim("servo_model:=lag", "servo_time_constant:=0.01", "servo_max_speed:=30.0")
    profile = reference_profile(9, 60.0, 120.0)
    result = rig.fly(profile)
    assert result.servo_model == "lag"
    assert result.max_wing_tracking_error > math.radians(5.0)
    assert abs(result.roll_error) > math.radians(0.5)
    assert result.roll_error == pytest.approx(result.flown_roll - profile.predicted_roll)


@pytest.mark.ros
def test_streamed_wing_commands_drive_the_wings_and_an_asymmetric_stream_rolls_the_body(start_sim):
    rig = start_sim()
    for k in range(1, 51):  # a 0.5 s ramp of the left wing only, at 100 Hz
        rig.stream(0.0, math.radians(60.0) * k / 50)
        rig.wait(lambda: False, 0.01)
    assert rig.wait(lambda: abs(rig.joints.messages[-1].position[2] - math.radians(60.0)) < 1e-9, 5.0)
    last = rig.joints.messages[-1]
    assert list(last.name) == ["body_roll", "right_wing_flap", "left_wing_flap"]
    assert last.position[1] == pytest.approx(0.0, abs=1e-12)
    state = rig.states.messages[-1]
    assert state.source == "sim"
    assert state.roll > math.radians(0.5)  # a left down-stroke alone banks the body right (docs/model.md)


@pytest.mark.ros
def test_a_step_on_wing_commands_moves_the_wing_at_the_rigs_speed_limit_and_a_planned_stroke_is_not_slowed(
        start_sim):
    """Issue 24 item 9: one 1.5 rad step moved the default sim's wing at 750 rad/s; the rig's wings move at most
    WING_MAX_SPEED (60 rad/s). Measured as a user would, from /joint_states and its stamps (physics time)."""
    from rollflap_ros.domain.limits import WING_MAX_SPEED

    rig = start_sim("trial_from_rest:=true")  # the planned stroke below: a trial from rest, not from the streamed pose
    assert rig.wait(lambda: len(rig.joints) > 0, 10.0)
    start = len(rig.joints)
    rig.stream(1.5, 0.0)
    assert rig.wait(lambda: abs(rig.joints.messages[-1].position[1] - 1.5) < 1e-9, 5.0), rig.process.output()
    assert rig.wait(lambda: False, 0.05) is False  # a few more states at rest there
    states = rig.joints.messages[start:]
    origin = stamp_ns(states[0].header.stamp)  # whole nanoseconds: a float of seconds since 1970 keeps only 0.2 us
    samples = np.array([((stamp_ns(m.header.stamp) - origin) * 1e-9, m.position[1]) for m in states])
    speeds = np.abs(np.diff(samples[:, 1])) / np.diff(samples[:, 0])
    assert speeds.max() <= WING_MAX_SPEED * (1 + 1e-6), speeds.max()
    assert speeds.max() >= 0.9 * WING_MAX_SPEED  # at the limit, not slower (sensor-data QoS may drop a state)
    moving = samples[(samples[:, 1] > 1e-9) & (samples[:, 1] < 1.5 - 1e-9)]
    assert len(moving) >= 5  # 25 ms on the way at 500 Hz: about 12 states, not one tick
    n = len(rig.diagnostics)
    assert rig.wait(lambda: len(rig.diagnostics) > n, 5.0)
    values = {kv.key: kv.value for kv in diagnostics_status(rig).values}
    assert values["setpoints_rate_limited"] == "1"  # the one streamed pair, counted once, as the driver counts it
    # A planned stroke within the limit (peak 2 * 120 deg / 0.1 s = 41.9 rad/s) flies as predicted, not slowed.
    profile = reference_profile(11, 60.0, 120.0)
    result = rig.fly(profile)
    assert result.status == "flown" and result.setpoints_rate_limited == 0
    assert abs(math.degrees(result.flown_roll - profile.predicted_roll)) <= 0.05


@pytest.mark.ros
def test_reset_returns_the_rig_to_rest(start_sim, ros_context):
    rig = start_sim()
    rig.fly(reference_profile(3, 50.0, 110.0))
    assert abs(rig.states.messages[-1].roll) > math.radians(5.0)
    reset = rig.node.create_client(Trigger, "/sim/reset")
    assert reset.wait_for_service(timeout_sec=10.0)
    future = reset.call_async(Trigger.Request())
    rig.executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.result().success
    n = len(rig.states)
    assert rig.wait(lambda: len(rig.states) > n + 5, 5.0)
    latest = rig.states.messages[-1]
    assert latest.roll == 0.0 and latest.roll_rate == 0.0 and latest.wing_left == 0.0


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


@pytest.mark.ros
def test_fast_mode_publishes_clock_and_stamps_with_sim_time_which_use_sim_time_nodes_follow(start_sim, ros_context):
    # How much faster than the wall clock it runs is a benchmark (bench/bench_sim.py), not a test.
    rig = start_sim("time_mode:=fast")
    clocks = Collector()
    rig.node.create_subscription(Clock, "/clock", clocks, 10)
    follower = rclpy.create_node("sim_time_follower", context=ros_context,
                                 parameter_overrides=[rclpy.parameter.Parameter("use_sim_time", value=True)])
    rig.executor.add_node(follower)
    assert rig.wait(lambda: len(clocks) > 0, 10.0)
    sim0 = stamp_seconds(clocks.messages[-1].clock)
    assert sim0 < 1e6  # sim time since start-up, not wall time (~1.7e9 s)
    # /clock advances, and never goes back.
    assert rig.wait(lambda: stamp_seconds(clocks.messages[-1].clock) >= sim0 + 1.0, 60.0), rig.process.output()
    ticks = [stamp_seconds(m.clock) for m in clocks.messages]
    assert all(b > a for a, b in zip(ticks, ticks[1:]))
    # A use_sim_time node's clock is the sim's.
    assert rig.wait(lambda: follower.get_clock().now().nanoseconds * 1e-9 > sim0, 10.0)
    assert follower.get_clock().now().nanoseconds * 1e-9 <= stamp_seconds(clocks.messages[-1].clock) + 1.0
    # Strokes are flown in fast mode too, and what the sim publishes is stamped with its sim time.
    before = stamp_seconds(clocks.messages[-1].clock)
    result = rig.fly(reference_profile(8, 60.0, 120.0))
    assert abs(math.degrees(result.flown_roll - result.predicted_roll)) <= 0.05
    assert rig.wait(lambda: stamp_seconds(clocks.messages[-1].clock) > stamp_seconds(result.header.stamp), 10.0)
    assert before + 0.1 <= stamp_seconds(result.header.stamp)  # the 0.1 s stroke started after `before`
    latest_clock = stamp_seconds(clocks.messages[-1].clock)
    assert stamp_seconds(result.header.stamp) <= latest_clock
    state_stamp = stamp_seconds(rig.states.messages[-1].header.stamp)
    assert sim0 < state_stamp < latest_clock + 1.0
    follower.destroy_node()


def diagnostics_status(rig: Rig) -> DiagnosticStatus:
    return rig.diagnostics.messages[-1].status[0]


@pytest.mark.ros
def test_diagnostics_say_ok_at_level_ok_and_name_the_bad_setpoints_at_warn(start_sim):
    # 12.4: the message was "bad setpoints seen" at level OK too (a level is bytes: `if level` was always true).
    rig = start_sim()
    assert rig.wait(lambda: len(rig.diagnostics) > 0, 10.0), rig.process.output()
    ok = diagnostics_status(rig)
    assert (ok.level, ok.message, ok.name, ok.hardware_id) == (DiagnosticStatus.OK, "ok", "rollflap_ros: sim", "sim")
    rig.stream(math.nan, 0.5)
    rig.stream(3.0, 0.5)
    n = len(rig.diagnostics)
    assert rig.wait(lambda: len(rig.diagnostics) > n and diagnostics_status(rig).level == DiagnosticStatus.WARN,
                    10.0), rig.process.output()
    assert diagnostics_status(rig).message == "bad setpoints seen (1 rejected, 1 clamped)"


@pytest.mark.ros
def test_two_rigs_in_two_namespaces_fly_side_by_side_with_diagnostics_and_clock_global(start_sim):
    # 12.7: the topics are relative, so __ns:=/rig_a moves them; ~/reset is /rig_a/sim/reset.
    rig_a = start_sim("time_mode:=fast", remap=("__ns:=/rig_a",), topics="/rig_a")
    rig_b = start_sim(remap=("__ns:=/rig_b",), topics="/rig_b")
    expected = {f"/{ns}/{topic}" for ns in ("rig_a", "rig_b")
                for topic in ("downstroke_profile", "wing_commands", "roll_state", "joint_states", "stroke_result")}
    expected |= {"/diagnostics", "/clock"}  # global; /clock from the fast one
    assert rig_a.wait(lambda: expected <= set(dict(rig_a.node.get_topic_names_and_types())), 10.0), \
        sorted(dict(rig_a.node.get_topic_names_and_types()))
    names = dict(rig_a.node.get_topic_names_and_types())
    for topic in ("downstroke_profile", "wing_commands", "roll_state", "joint_states", "stroke_result", "rig_a/clock"):
        assert f"/{topic}" not in names, (topic, sorted(names))
    result_a = rig_a.fly(reference_profile(11, 60.0, 120.0))
    result_b = rig_b.fly(reference_profile(12, 120.0, 60.0))
    assert (result_a.command_id, result_a.status, result_b.command_id, result_b.status) == (11, "flown", 12, "flown")
    assert result_b.flown_roll == pytest.approx(-result_a.flown_roll, abs=math.radians(0.05))
    assert [m.command_id for m in rig_a.results.messages] == [11]  # each rig flew only what was sent to it
    assert [m.command_id for m in rig_b.results.messages] == [12]
    for ns in ("rig_a", "rig_b"):
        reset = rig_a.node.create_client(Trigger, f"/{ns}/sim/reset")
        assert reset.wait_for_service(timeout_sec=10.0), ns


@pytest.mark.ros
def test_bad_setpoints_are_rejected_or_clamped_counted_and_reported(start_sim):
    rig = start_sim("wing_max:=2.0")
    rig.stream(math.nan, 0.5)
    rig.stream(3.0, 0.5)   # beyond wing_max
    rig.stream(0.3, -2.0)  # below wing_min
    rig.wait(lambda: False, 0.3)

    def counters():
        if not rig.diagnostics.messages:
            return {}
        return {kv.key: kv.value for kv in rig.diagnostics.messages[-1].status[0].values}

    assert rig.wait(lambda: int(counters().get("setpoints_rejected", 0)) >= 1
                    and int(counters().get("setpoints_clamped", 0)) >= 2, 5.0), counters()
    assert rig.diagnostics.messages[-1].status[0].level == DiagnosticStatus.WARN
    assert rig.diagnostics.messages[-1].status[0].message == "bad setpoints seen (1 rejected, 2 clamped)"
    assert counters()["setpoints_rejected"] == "1" and counters()["setpoints_clamped"] == "2"  # per setpoint
    positions = np.array([m.position[1:] for m in rig.joints.messages])
    assert np.all(np.isfinite(positions))
    assert positions.max() <= 2.0 + 1e-12 and positions.min() >= math.radians(-10.0) - 1e-12
    assert rig.process.proc.poll() is None


def with_return(profile: DownstrokeProfile, *, duration: float = 0.12) -> DownstrokeProfile:
    """``profile`` with the zero-momentum return plan_return makes for it (the longer wing back in ``duration`` s)."""
    back = plan_return(params=PARAMS, stroke_duration=profile.stroke_duration, profile=profile.profile,
                       sweep_right=profile.sweep_right, sweep_left=profile.sweep_left, duration=duration)
    assert back.feasible, back.reason
    profile.return_duration_right, profile.return_duration_left = back.duration_right, back.duration_left
    profile.predicted_return_roll, profile.predicted_return_roll_rate = back.predicted_roll, back.predicted_roll_rate
    return profile


@pytest.mark.ros
def test_a_continuous_sim_keeps_the_roll_across_two_profiles_and_flies_their_returns(start_sim):
    rig = start_sim()  # continuous: the default
    n = len(rig.diagnostics)
    assert rig.wait(lambda: len(rig.diagnostics) > n, 10.0), rig.process.output()
    assert {kv.key: kv.value for kv in diagnostics_status(rig).values}["trial_from_rest"] == "false"

    def roll_after(result: StrokeResult) -> float:
        # The latest roll_state, a few after the result: the body is at rest there (zero-momentum return).
        count = len(rig.states)
        assert rig.wait(lambda: len(rig.states) > count + 5, 5.0), rig.process.output()
        return rig.states.messages[-1].roll

    cycles = 0.0
    for command_id in (31, 32):
        profile = with_return(reference_profile(command_id, 60.0, 120.0))
        result = rig.fly(profile)
        assert (result.command_id, result.status) == (command_id, "flown")
        # Each stroke's roll is measured from its own start; its return adds the predicted roll and ends at rest.
        assert abs(math.degrees(result.flown_roll - profile.predicted_roll)) <= 0.05
        assert abs(math.degrees(result.return_roll - profile.predicted_return_roll)) <= 0.05
        assert abs(result.return_roll_rate) <= 0.05  # rad/s
        cycles += result.flown_roll + result.return_roll
        # /roll_state keeps the running total: not re-centred between the profiles.
        assert abs(math.degrees(roll_after(result) - cycles)) <= 0.05
    assert abs(math.degrees(cycles)) > 15.0  # two cycles of about -11.5 deg each


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.mark.ros
def test_a_realtime_sim_stamps_each_state_with_the_physics_time_it_describes(start_sim):
    # Defaults: physics 1 kHz, roll_state at 500 Hz, so a state every 2 physics ticks. The stamps are the sim's
    # physics time on its ROS-time origin: consecutive ones step by exactly 2 ms, not by when they were published.
    rig = start_sim()
    tick, period, microsecond = 1_000_000, 2_000_000, 1_000  # [ns]
    stamps: list[int] = []
    runs = {"now": 0, "longest": 0}  # consecutive gaps of exactly one period: the current run, the longest

    def on_state(msg: RollState) -> None:
        stamps.append(stamp_ns(msg.header.stamp))
        if len(stamps) > 1:
            runs["now"] = runs["now"] + 1 if abs(stamps[-1] - stamps[-2] - period) <= microsecond else 0
            runs["longest"] = max(runs["longest"], runs["now"])

    # Deep, so that a busy test process loses none; best effort, as the sim offers.
    rig.node.create_subscription(RollState, "/roll_state", on_state,
                                 QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                                            reliability=ReliabilityPolicy.BEST_EFFORT))
    n = len(rig.diagnostics)
    assert rig.wait(lambda: runs["longest"] >= 199 and len(rig.diagnostics) >= n + 3, 30.0), \
        (runs, rig.process.output())
    # 200 messages in a row spaced by exactly the publish period (199 gaps), and every gap
    # seen (a lost message, a dropped stall) is a whole number of publish periods or physics ticks, never a fraction.
    gaps = np.diff(np.array(stamps, dtype=np.int64))
    assert np.all(gaps >= period - microsecond), gaps.min()
    assert np.all(np.abs(gaps - np.round(gaps / tick) * tick) <= microsecond), gaps[:20]

    # /diagnostics is stamped with the latest tick's time: stamp - sim_time - realtime_dropped_s is the origin, the
    # same in every report (a stamp span is the physics time it covers), and it is ROS (wall) time, not 0.
    def values(msg: DiagnosticArray) -> dict[str, str]:
        return {kv.key: kv.value for kv in msg.status[0].values}

    reports = rig.diagnostics.messages[n:]
    origins = [stamp_ns(m.header.stamp) - round(float(values(m)["sim_time"]) * 1e9)
               - round(float(values(m)["realtime_dropped_s"]) * 1e9) for m in reports]
    assert max(origins) - min(origins) <= microsecond, origins
    sim_times = [float(values(m)["sim_time"]) for m in reports]
    assert sim_times[-1] - sim_times[0] > 1.0  # three reports at 1 Hz: the span checked is a real one
    now = rig.node.get_clock().now().nanoseconds
    assert 0 < now - origins[0] < 120 * 10**9
    assert values(reports[-1])["time_mode"] == "realtime" and int(values(reports[-1])["realtime_catch_up_max"]) >= 1
    # Every roll_state lies on the same physics grid: origin + a whole number of ticks.
    offsets = np.array(stamps, dtype=np.int64) - origins[0]
    assert np.all(np.abs(offsets - np.round(offsets / tick) * tick) <= microsecond)


# --- the realtime tick budget (no ROS): monotonic times fed in, the ticks due and the time each describes checked
DT = 1e-3


def test_the_budget_grants_the_ticks_the_clock_says_are_due_and_makes_up_missed_periods():
    budget = TickBudget(dt=DT, max_catch_up=50)
    origin = 1000.0
    assert budget.due(now=origin) == TicksDue(run=0, dropped=0)  # the first call anchors: tick 0 is the origin
    granted = 0
    # Irregular callbacks, gaps up to 40 ticks (missed periods): after each, the ticks granted in all are the
    # ticks whose time lies within half a tick of the clock, round(elapsed / dt), and nothing is dropped.
    for elapsed in (0.001, 0.0019, 0.0031, 0.0034, 0.0104, 0.0504, 0.051, 0.0912, 0.0913, 0.1):
        due = budget.due(now=origin + elapsed)
        granted += due.run
        assert due.dropped == 0
        assert granted == round(elapsed / DT), elapsed
        assert budget.time_of(ticks=granted) == pytest.approx(round(elapsed / DT) * DT, abs=1e-12)
    assert budget.max_run == 40  # 0.0104 -> 0.0504: ticks 11..50
    assert budget.dropped_ticks == 0 and budget.dropped_time == 0.0


def test_timer_jitter_below_half_a_period_grants_exactly_one_tick_per_callback():
    budget = TickBudget(dt=DT)
    budget.anchor(now=0.0)
    rng = np.random.default_rng(7)
    runs = [budget.due(now=k * DT + float(rng.uniform(-0.45, 0.45)) * DT).run for k in range(1, 2001)]
    assert runs == [1] * 2000


def test_a_stall_beyond_the_cap_runs_the_cap_drops_the_rest_and_re_anchors_the_origin():
    budget = TickBudget(dt=DT, max_catch_up=50)
    budget.anchor(now=5.0)
    assert budget.due(now=5.010).run == 10
    # A 0.5 s stall: 500 ticks due, 50 run (the latest ones), 450 dropped.
    assert budget.due(now=5.510) == TicksDue(run=50, dropped=450)
    assert (budget.dropped_ticks, budget.max_run) == (450, 50)
    assert budget.dropped_time == pytest.approx(0.450, abs=1e-12)
    # The state after the 60 ticks run describes the stall's end (0.510 s after the origin): the stamps jumped by
    # the dropped time, and the budget is caught up, not racing: the next millisecond grants one tick.
    assert budget.time_of(ticks=60) == pytest.approx(0.510, abs=1e-12)
    assert budget.due(now=5.5110) == TicksDue(run=1, dropped=0)
    assert budget.time_of(ticks=61) == pytest.approx(0.511, abs=1e-12)
    # A backlog of exactly the cap is made up in full; one tick more drops that one.
    assert budget.due(now=5.5610) == TicksDue(run=50, dropped=0)
    assert budget.due(now=5.6121) == TicksDue(run=50, dropped=1)
    assert budget.time_of(ticks=61 + 100) == pytest.approx(0.612, abs=1e-12)  # the tick nearest 0.6121 s
    assert budget.dropped_ticks == 451


def test_a_clock_that_goes_back_grants_nothing_and_time_is_not_granted_twice():
    budget = TickBudget(dt=DT)
    budget.anchor(now=2.0)
    assert budget.due(now=2.005).run == 5
    assert budget.due(now=1.0) == TicksDue(run=0, dropped=0)
    assert budget.due(now=2.005).run == 0
    assert budget.due(now=2.006).run == 1


def test_a_second_anchor_changes_nothing():
    budget = TickBudget(dt=DT)
    budget.anchor(now=1.0)
    budget.anchor(now=3.0)
    assert budget.anchored and budget.due(now=1.003).run == 3


@pytest.mark.parametrize("kwargs, name", [
    ({"dt": 0.0}, "dt"), ({"dt": -1e-3}, "dt"), ({"dt": math.nan}, "dt"), ({"dt": math.inf}, "dt"),
    ({"dt": DT, "max_catch_up": 0}, "max_catch_up"), ({"dt": DT, "max_catch_up": 2.5}, "max_catch_up"),
    ({"dt": DT, "max_catch_up": True}, "max_catch_up")])
def test_a_budget_refuses_a_bad_step_or_cap(kwargs, name):
    with pytest.raises(ValueError, match=f"^{name} must be"):
        TickBudget(**kwargs)


@pytest.mark.parametrize("now", [math.nan, math.inf, -math.inf])
def test_a_budget_refuses_a_non_finite_clock(now):
    budget = TickBudget(dt=DT)
    with pytest.raises(ValueError, match="^now must be a finite number"):
        budget.due(now=now)
    budget.anchor(now=0.0)
    with pytest.raises(ValueError, match="^now must be a finite number"):
        budget.due(now=now)
    assert budget.due(now=0.002).run == 2
