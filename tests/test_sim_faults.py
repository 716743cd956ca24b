"""sim_node over real DDS against bad and abusive input: malformed messages, impossible strokes, floods, resets,
parameter changes mid-stroke. Every profile that carries a stroke gets exactly one StrokeResult; nothing stops the node.
"""
from __future__ import annotations

import copy
import math
import re

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from rollflap_ros.msg import DownstrokeProfile
from support import installed_executable
from test_sim_node import Rig, reference_profile

pytestmark = pytest.mark.ros


@pytest.fixture
def start_sim(ros_context, start_process):
    rigs = []

    def start(*overrides: str) -> Rig:
        args = [installed_executable("sim_node"), "--ros-args", "-p", "c_star:=1.0", "-p", "stroke_duration:=0.1"]
        for override in overrides:
            args += ["-p", override]
        rig = Rig(ros_context, start_process(args, name="sim"))
        rigs.append(rig)
        return rig

    yield start
    for rig in rigs:
        rig.node.destroy_node()


def with_duration(profile: DownstrokeProfile, seconds: float, command_id: int) -> DownstrokeProfile:
    """The same stroke stretched to ``seconds`` (with U = 0 the dimensionless stroke, and so its roll, is unchanged)."""
    stretched = copy.deepcopy(profile)
    stretched.stroke_duration, stretched.command_id = seconds, command_id
    return stretched


def diagnostic_values(rig: Rig) -> dict[str, str]:
    if not rig.diagnostics.messages:
        return {}
    return {kv.key: kv.value for kv in rig.diagnostics.messages[-1].status[0].values}


def wait_for_diagnostics(rig: Rig, predicate, timeout: float = 10.0) -> dict[str, str]:
    """The latest /diagnostics values once ``predicate(values)`` holds (fails the test after ``timeout`` s)."""
    assert rig.wait(lambda: predicate(diagnostic_values(rig)), timeout), (diagnostic_values(rig),
                                                                          rig.process.output()[-3000:])
    return diagnostic_values(rig)


def results_for(rig: Rig, ids, timeout: float = 20.0) -> dict[int, list]:
    """All StrokeResults by command id, once every id in ``ids`` has one."""
    assert rig.wait(lambda: {m.command_id for m in rig.results.messages} >= set(ids), timeout), (
        sorted(m.command_id for m in rig.results.messages), rig.process.output()[-3000:])
    by_id: dict[int, list] = {}
    for m in rig.results.messages:
        by_id.setdefault(m.command_id, []).append(m)
    return by_id


def call(rig: Rig, service_type, name: str, request):
    client = rig.node.create_client(service_type, name)
    assert client.wait_for_service(timeout_sec=10.0), rig.process.output()[-3000:]
    future = client.call_async(request)
    rig.executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.done(), rig.process.output()[-3000:]
    return future.result()


def set_parameter(rig: Rig, name: str, value: float):
    parameter = Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
    return call(rig, SetParameters, "/sim/set_parameters", SetParameters.Request(parameters=[parameter])).results[0]


def wait_until_flying(rig: Rig) -> None:
    """Until the sim publishes a wing moved off its start pose (a stroke has started)."""
    n = len(rig.states)
    assert rig.wait(lambda: any(m.wing_left > 1e-3 for m in rig.states.messages[n:]), 10.0), rig.process.output()


def assert_flies_normally(rig: Rig, command_id: int) -> None:
    result = rig.fly(reference_profile(command_id, 60.0, 120.0))
    assert result.command_id == command_id and result.status == "flown" and result.reason == ""
    assert abs(math.degrees(result.flown_roll - result.predicted_roll)) <= 0.05


def bad_profile(command_id: int) -> DownstrokeProfile:
    bad = reference_profile(command_id, 60.0, 120.0)
    bad.sweep_right = -1.0
    return bad


BAD_WING_COMMAND = JointState(name=["elbow"], position=[1.0])


@pytest.mark.parametrize("order", ["profile_first", "wing_command_first"])
def test_an_invalid_profile_and_an_invalid_wing_command_in_either_order_do_not_stop_the_sim(start_sim, order):
    # 13.1: the two warnings shared one logging call site behind rclpy's deprecated warn(): exit 1 on the second.
    rig = start_sim()
    for k in range(2):
        if order == "profile_first":
            rig.profiles.publish(bad_profile(100 + k))
            rig.wing_commands.publish(BAD_WING_COMMAND)
        else:
            rig.wing_commands.publish(BAD_WING_COMMAND)
            rig.profiles.publish(bad_profile(100 + k))
        rig.wait(lambda: False, 0.2)
    by_id = results_for(rig, [100, 101])
    assert rig.process.proc.poll() is None, rig.process.output()
    for command_id in (100, 101):
        (result,) = by_id[command_id]
        assert result.status == "refused" and "sweep_right" in result.reason
    values = wait_for_diagnostics(rig, lambda v: int(v.get("setpoints_rejected", 0)) >= 2
                                  and int(v.get("profiles_refused", 0)) >= 2)
    assert values["setpoints_rejected"] == "2" and values["profiles_refused"] == "2"
    assert_flies_normally(rig, 7)
    assert rig.process.proc.poll() is None


# Every field of a DownstrokeProfile that can be out of range, with what the refusal must name.
MALFORMED = [
    ("stroke_duration", 1e9, "stroke duration must be within [0.005, 10] s"),   # was: _ArrayMemoryError, exit 1
    ("stroke_duration", 1e4, "stroke duration must be within [0.005, 10] s"),   # was: 3.3 GB, busy for hours
    ("stroke_duration", 1e-9, "stroke duration must be within [0.005, 10] s"),  # was: flown
    ("stroke_duration", 10.001, "stroke duration must be within [0.005, 10] s"),
    ("stroke_duration", 0.0, "stroke duration must be within [0.005, 10] s"),
    ("stroke_duration", -0.1, "stroke duration must be within [0.005, 10] s"),
    ("stroke_duration", math.nan, "stroke duration must be within [0.005, 10] s"),
    ("stroke_duration", math.inf, "stroke duration must be within [0.005, 10] s"),
    ("sweep_right", -0.1, "sweep_right must be within [0, 3.14"),
    ("sweep_left", 4.0, "sweep_left must be within [0, 3.14"),
    ("sweep_left", math.inf, "sweep_left must be within [0, 3.14"),
    ("sweep_right", math.nan, "sweep_right must be within [0, 3.14"),  # feasible, yet no stroke: not "no stroke"
    ("peak_time_right", 1.5, "peak_right must be in [0, 1]"),
    ("peak_time_left", -1e-3, "peak_left must be in [0, 1]"),
    ("peak_time_left", math.nan, "peak_left must be in [0, 1]"),
    ("profile", "banana", "profile must be one of"),
    ("profile", "", "profile must be one of"),
    ("profile", "x" * 1_000_000, "profile must be one of"),  # the reason echoes it: cut short
]


def test_every_malformed_profile_field_is_refused_with_its_reason_and_counted_and_the_sim_flies_on(start_sim):
    rig = start_sim()
    sent = {}
    for k, (field, value, _) in enumerate(MALFORMED):
        bad = reference_profile(200 + k, 60.0, 120.0)
        setattr(bad, field, value)
        sent[200 + k] = bad
        rig.profiles.publish(bad)
    by_id = results_for(rig, sent)
    for k, (field, value, expected) in enumerate(MALFORMED):
        (result,) = by_id[200 + k]
        assert result.status == "refused", (field, value, result)
        assert expected in result.reason and len(result.reason) < 400, (field, value, result.reason[:400])
        assert math.isnan(result.flown_roll) and math.isnan(result.roll_error)
        assert math.isnan(result.final_roll_rate) and math.isnan(result.max_wing_tracking_error)
        assert result.requested_roll == sent[200 + k].requested_roll
    values = wait_for_diagnostics(rig, lambda v: v.get("profiles_refused") == str(len(MALFORMED)))
    assert values["strokes_flown"] == "0" and values["strokes_queued"] == "0"
    status = rig.diagnostics.messages[-1].status[0]
    assert status.message == f"{len(MALFORMED)} profiles refused"
    assert_flies_normally(rig, 8)
    assert rig.process.proc.poll() is None


def test_an_infeasible_profile_without_a_stroke_gets_no_result_and_is_counted(start_sim):
    rig = start_sim()
    nothing = DownstrokeProfile(command_id=300, feasible=False, reason="requested roll must be finite",
                                profile="triangular", stroke_duration=0.1, sweep_right=math.nan, sweep_left=math.nan,
                                peak_time_right=math.nan, peak_time_left=math.nan, requested_roll=math.nan,
                                predicted_roll=math.nan)
    rig.profiles.publish(nothing)
    assert_flies_normally(rig, 301)  # flown after the one before it was taken: in order, one subscription
    assert [m.command_id for m in rig.results.messages] == [301]
    values = wait_for_diagnostics(rig, lambda v: v.get("strokes_flown") == "1")
    assert values["profiles_without_stroke"] == "1" and values["profiles_refused"] == "0"
    assert rig.diagnostics.messages[-1].status[0].message == "ok"


def test_a_burst_beyond_the_queue_bound_supersedes_the_oldest_waiting_strokes_and_each_gets_one_result(start_sim):
    bound, n = 3, 9
    rig = start_sim(f"max_queued_strokes:={bound}", "trial_from_rest:=true")  # each flown one a trial from rest
    stroke = reference_profile(0, 60.0, 120.0)
    ids = list(range(400, 400 + n))
    for command_id in ids:  # in one burst: the first starts flying, the rest queue behind it
        rig.profiles.publish(with_duration(stroke, 1.0, command_id))
    queued_seen = []
    by_id = {}

    def done():
        values = diagnostic_values(rig)
        if values:
            queued_seen.append(int(values["strokes_queued"]))
        return {m.command_id for m in rig.results.messages} >= set(ids)

    assert rig.wait(done, 30.0), rig.process.output()[-3000:]
    for m in rig.results.messages:
        by_id.setdefault(m.command_id, []).append(m)
    assert all(len(by_id[i]) == 1 for i in ids), by_id  # exactly one result each
    status = {i: by_id[i][0].status for i in ids}
    flown = [i for i in ids if status[i] == "flown"]
    superseded = [i for i in ids if status[i] == "superseded"]
    assert sorted(flown + superseded) == ids, status
    # The newest `bound` are flown; what was superseded was the oldest waiting: all superseded ids come before the
    # last `bound`, and at most the first one (already flying when the rest came) escaped being superseded.
    assert flown[-bound:] == ids[-bound:] and len(flown) <= bound + 1, status
    assert len(superseded) >= n - bound - 1
    for i in superseded:
        newer = int(re.search(r"superseded by command (\d+)", by_id[i][0].reason).group(1))
        assert newer > i and math.isnan(by_id[i][0].flown_roll), by_id[i][0].reason
    for i in flown:
        assert abs(math.degrees(by_id[i][0].flown_roll - by_id[i][0].predicted_roll)) <= 0.05
    values = wait_for_diagnostics(rig, lambda v: v.get("strokes_flown") == str(len(flown)))
    assert values["strokes_superseded"] == str(len(superseded)) and values["strokes_queued"] == "0"
    assert values["max_queued_strokes"] == str(bound)
    assert queued_seen and max(queued_seen) <= bound


def test_reset_interrupts_the_flying_stroke_and_supersedes_each_waiting_one(start_sim):
    rig = start_sim()
    stroke = reference_profile(0, 60.0, 120.0)
    for command_id in (500, 501, 502):
        rig.profiles.publish(with_duration(stroke, 5.0, command_id))
    wait_until_flying(rig)
    response = call(rig, Trigger, "/sim/reset", Trigger.Request())
    assert response.success
    assert response.message == ("rig at rest in its start pose; 1 flying stroke interrupted, 2 queued strokes dropped "
                                "(superseded)")
    by_id = results_for(rig, [500, 501, 502], timeout=10.0)
    (cut,) = by_id[500]
    assert cut.status == "interrupted" and cut.reason.startswith("interrupted by ~/reset at "), cut.reason
    assert "of the 5 s stroke" in cut.reason
    assert math.isfinite(cut.flown_roll) and cut.roll_error == pytest.approx(cut.flown_roll - cut.predicted_roll)
    for command_id in (501, 502):
        (dropped,) = by_id[command_id]
        assert dropped.status == "superseded" and "~/reset" in dropped.reason and math.isnan(dropped.flown_roll)
    assert_flies_normally(rig, 503)
    values = wait_for_diagnostics(rig, lambda v: v.get("strokes_flown") == "1")
    assert (values["strokes_interrupted"], values["strokes_superseded"]) == ("1", "2")


def test_a_model_parameter_change_mid_stroke_interrupts_it_and_the_next_stroke_flies_the_new_model(start_sim):
    rig = start_sim()
    stroke = reference_profile(0, 60.0, 120.0)
    rig.profiles.publish(with_duration(stroke, 5.0, 600))
    rig.profiles.publish(with_duration(stroke, 0.1, 601))  # waiting behind it: stays queued
    wait_until_flying(rig)
    assert set_parameter(rig, "roll_bias", 0.01).successful  # what is published only: the stroke flies on
    assert set_parameter(rig, "c_star", 2.0).successful
    by_id = results_for(rig, [600, 601], timeout=10.0)
    (cut,) = by_id[600]
    assert cut.status == "interrupted" and "a parameter change (c_star)" in cut.reason, cut.reason
    (next_one,) = by_id[601]
    assert next_one.status == "flown"
    # Planned for C* = 1, flown at C* = 2: the roll differs from the prediction (by degrees, not noise).
    assert abs(math.degrees(next_one.roll_error)) > 1.0


def test_a_parameter_change_that_touches_only_what_is_published_lets_the_stroke_fly_to_its_end(start_sim):
    rig = start_sim()
    rig.profiles.publish(with_duration(reference_profile(0, 60.0, 120.0), 2.0, 650))
    wait_until_flying(rig)
    assert set_parameter(rig, "roll_bias", 0.01).successful
    assert set_parameter(rig, "publish_rate", 200.0).successful
    (result,) = results_for(rig, [650], timeout=10.0)[650]
    assert result.status == "flown" and abs(math.degrees(result.roll_error)) <= 0.05


def test_start_up_only_parameters_are_read_only_and_taken_from_the_command_line(start_sim):
    rig = start_sim("max_queued_strokes:=4", "physics_rate:=2000.0", "time_mode:=realtime")
    names = ["time_mode", "physics_rate", "max_queued_strokes"]
    described = call(rig, DescribeParameters, "/sim/describe_parameters", DescribeParameters.Request(names=names))
    assert [d.read_only for d in described.descriptors] == [True, True, True]
    values = call(rig, GetParameters, "/sim/get_parameters", GetParameters.Request(names=names)).values
    assert (values[0].string_value, values[1].double_value, values[2].integer_value) == ("realtime", 2000.0, 4)
    refused = set_parameter(rig, "physics_rate", 500.0)
    assert not refused.successful and "read-only" in refused.reason, refused.reason
    parameter = Parameter(name="max_queued_strokes",
                          value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=100))
    refused = call(rig, SetParameters, "/sim/set_parameters", SetParameters.Request(parameters=[parameter])).results[0]
    assert not refused.successful and "read-only" in refused.reason, refused.reason
    values = call(rig, GetParameters, "/sim/get_parameters", GetParameters.Request(names=names)).values
    assert (values[1].double_value, values[2].integer_value) == (2000.0, 4)  # unchanged
    assert_flies_normally(rig, 9)
