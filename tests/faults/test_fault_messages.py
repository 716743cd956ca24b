"""Every malformed field of every message the nodes take, over real DDS against the installed executables.

After each barrage the node process is alive and still answers a normal request correctly: the planner gives a
RollCommand of 0.2 rad a feasible answer with its id, the sim and the driver fly a good profile (status "flown").
Every RollCommand gets exactly one DownstrokeProfile with its id; every DownstrokeProfile that describes a stroke
gets exactly one StrokeResult ("refused" with a reason when its stroke is out of range, or its planned return: the
reason names the return field).
"""
from __future__ import annotations

import math

import pytest
from builtin_interfaces.msg import Duration, Time
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from faults.support_faults import (CAL, HOSTILE_FLOATS, STATUSES, WING_JOINTS, audit_rig, by_id, good_profile,
                                   joint_state, reliable, wait_settled)
from rollflap_ros.msg import DownstrokeProfile, RollCommand, StrokeResult
from rollflap_ros.srv import PlanRoll
from support import Collector, wait_for_match

pytestmark = pytest.mark.ros
HUGE = "x" * 1_000_000
BIG = 100_000  # elements of the "10^5-element arrays"
SHORTEST, LONGEST = 0.005, 10.0  # STROKE_DURATION_RANGE: boundaries are tried, but no verdict is asserted there
MAX_SWEEP = math.pi


# ---- RollCommand ---------------------------------------------------------------------------------------------------

def roll_commands(first_id: int) -> list[tuple[RollCommand, bool]]:
    """(command, must be infeasible) for every hostile value of every RollCommand field."""
    ids = iter(range(first_id, first_id + 10_000))
    cases: list[tuple[RollCommand, bool]] = []
    for roll in HOSTILE_FLOATS + (math.pi, -math.pi, 3.2, -4.0, 1e-12, 0.2, -0.2, 1.1):
        invalid = not math.isfinite(roll) or abs(roll) > math.pi
        cases.append((RollCommand(id=next(ids), roll_angle=roll), invalid))
    for duration in HOSTILE_FLOATS + (1e-9, 0.0049, 10.0001, 1e4, 1e9, SHORTEST, LONGEST, 0.15, 9.99):
        invalid = not math.isfinite(duration) or (duration != 0.0 and not SHORTEST <= duration <= LONGEST)
        cases.append((RollCommand(id=next(ids), roll_angle=0.2, stroke_duration=duration), invalid))
    for roll, duration in ((math.nan, math.nan), (math.inf, -math.inf), (1e300, 1e300), (-0.0, -0.0)):
        cases.append((RollCommand(id=next(ids), roll_angle=roll, stroke_duration=duration),
                      not (math.isfinite(roll) and math.isfinite(duration) and duration == 0.0)))
    headers = (Header(frame_id=HUGE), Header(frame_id="\u00e9\u2603\U0001f680"),
               Header(stamp=Time(sec=-2**31, nanosec=2**32 - 1)), Header(stamp=Time(sec=2**31 - 1, nanosec=0)))
    for header in headers:
        cases.append((RollCommand(header=header, id=next(ids), roll_angle=0.2), False))
    return cases


def extreme_id_commands() -> list[RollCommand]:
    return [RollCommand(id=0, roll_angle=0.1), RollCommand(id=2**32 - 1, roll_angle=-0.1)]


def check_answer(answer: DownstrokeProfile, must_be_infeasible: bool) -> str | None:
    """Why ``answer`` breaks the contract, or None."""
    if "internal error" in answer.reason.lower():
        return f"{answer.command_id}: {answer.reason[:200]}"
    if not answer.feasible and not answer.reason:
        return f"{answer.command_id}: infeasible without a reason"
    if must_be_infeasible and answer.feasible:
        return f"{answer.command_id}: an invalid request was answered feasible"
    return None


def planner_answers_normally(peer, profiles, process, command_id: int) -> None:
    """The liveness check: alive, and a RollCommand of 0.2 rad gets a feasible answer with its id (topic and
    service)."""
    assert process.proc.poll() is None, process.output()[-3000:]
    commands = peer.node.create_publisher(RollCommand, "/roll_command", reliable(10))
    assert wait_for_match(peer, commands, timeout=10.0)
    commands.publish(RollCommand(id=command_id, roll_angle=0.2))
    assert peer.wait(lambda: any(m.command_id == command_id for m in profiles.messages), 30.0), \
        process.output()[-3000:]
    answer = [m for m in profiles.messages if m.command_id == command_id][-1]
    assert answer.feasible, answer.reason
    response = peer.call(PlanRoll, "/plan_roll", PlanRoll.Request(command=RollCommand(id=command_id + 1,
                                                                                      roll_angle=0.2)))
    assert response is not None, process.output()[-3000:]
    assert response.profile.command_id == command_id + 1 and response.profile.feasible, response.profile.reason


def test_planner_survives_every_malformed_roll_command_and_answers_each_exactly_once(planner, peer, figures):
    process = planner()
    client = peer("planner_barrage")
    profiles = client.collect(DownstrokeProfile, "/downstroke_profile", reliable(keep_all=True))
    cases = roll_commands(first_id=1000) + [(c, False) for c in extreme_id_commands()]
    commands = client.node.create_publisher(RollCommand, "/roll_command", reliable(len(cases) + 10, keep_all=True))
    assert client.call(PlanRoll, "/plan_roll", PlanRoll.Request(command=RollCommand(id=999, roll_angle=0.1))), \
        process.output()
    assert wait_for_match(client, commands, timeout=10.0)
    for command, _ in cases:
        commands.publish(command)
    expected = {c.id for c, _ in cases}
    wait_settled(client.wait, lambda: {m.command_id for m in profiles.messages} >= expected, lambda: len(profiles))
    client.sleep(0.5)  # duplicates, if any, arrive by now
    answers = by_id([m for m in profiles.messages if m.command_id in expected], "command_id")
    figures.add("inputs_tried", len(cases))
    figures.add("messages_sent", len(cases))
    figures.add("answers", sum(len(v) for v in answers.values()))
    figures.add("lost", len(expected - set(answers)))
    assert process.proc.poll() is None, process.output()[-3000:]
    assert not expected - set(answers), (f"{len(expected - set(answers))} of {len(expected)} commands got no answer",
                                         process.output()[-3000:])
    assert all(len(v) == 1 for v in answers.values()), {k: len(v) for k, v in answers.items() if len(v) != 1}
    problems = [p for c, invalid in cases if (p := check_answer(answers[c.id][0], invalid))]
    assert not problems, problems

    # The same commands through /plan_roll: one response each, with its id, and nothing published on the topic.
    before = len(profiles)
    service_ids = set()
    for command, invalid in cases:
        if command.id not in (0, 2**32 - 1):
            command.id += 50_000
            service_ids.add(command.id)
        response = client.call(PlanRoll, "/plan_roll", PlanRoll.Request(command=command))
        assert response is not None, (command.id, process.output()[-3000:])
        assert response.profile.command_id == command.id
        problem = check_answer(response.profile, invalid)
        assert problem is None, problem
    figures.add("inputs_tried", len(cases))
    figures.add("answers", len(cases))
    client.sleep(0.3)
    published = [m.command_id for m in profiles.messages[before:] if m.command_id in service_ids]
    assert not published, f"/plan_roll answers were also published on /downstroke_profile: {published[:5]}"
    planner_answers_normally(client, profiles, process, command_id=777)
    figures.add("faults_survived", 2 * len(cases))


# ---- DownstrokeProfile ---------------------------------------------------------------------------------------------

REFUSE, FLY, NO_STROKE, ANY = "must be refused", "must be answered", "describes no stroke", "any verdict"


def _in(value: float, low: float, high: float) -> bool:
    return math.isfinite(value) and low <= value <= high


def verdict(msg: DownstrokeProfile) -> str:
    """What a rig owes this profile, from the documented ranges (STROKE_DURATION_RANGE, MAX_SWEEP, peaks in [0, 1];
    a planned return: both return durations 0, or both within STROKE_DURATION_RANGE)."""
    fields = (msg.sweep_right, msg.sweep_left, msg.peak_time_right, msg.peak_time_left, msg.stroke_duration)
    if not msg.feasible and not all(math.isfinite(v) for v in fields):
        return NO_STROKE  # the planner's answer to an invalid request: nothing to fly
    returns = (msg.return_duration_right, msg.return_duration_left)
    if msg.stroke_duration in (SHORTEST, LONGEST) or any(v in (SHORTEST, LONGEST) for v in returns):
        return ANY
    no_return = returns == (0.0, 0.0)  # -0.0 == 0.0: "both 0" plans none
    valid = (_in(msg.sweep_right, 0.0, MAX_SWEEP) and _in(msg.sweep_left, 0.0, MAX_SWEEP)
             and _in(msg.peak_time_right, 0.0, 1.0) and _in(msg.peak_time_left, 0.0, 1.0)
             and _in(msg.stroke_duration, SHORTEST, LONGEST) and msg.profile in ("triangular", "smooth")
             and (no_return or all(_in(v, SHORTEST, LONGEST) for v in returns)))
    return FLY if valid else REFUSE


def big_trajectory(n: int = BIG) -> JointTrajectory:
    """A trajectory of ``n`` points (one point object repeated: building 10^5 distinct ones costs seconds)."""
    point = JointTrajectoryPoint(positions=[0.0, 0.0], velocities=[0.0, 0.0], time_from_start=Duration(nanosec=1))
    return JointTrajectory(joint_names=list(WING_JOINTS), points=[point] * n)


def hostile_profiles(first_id: int, *, duration: float, sweeps=(1.2, 1.7)) -> list[DownstrokeProfile]:
    """A profile per hostile value of every DownstrokeProfile field; strokes that are valid last ``duration``."""
    ids = iter(range(first_id, first_id + 10_000))

    def base(**fields) -> DownstrokeProfile:
        msg = good_profile(next(ids), duration=duration, sweeps=sweeps)
        for name, value in fields.items():
            setattr(msg, name, value)
        return msg

    out = []
    for name in ("stroke_duration", "sweep_right", "sweep_left", "peak_time_right", "peak_time_left"):
        extra = {"stroke_duration": (1e-9, 0.0049, 10.0001, 1e4, 1e9, SHORTEST),
                 "sweep_right": (3.1416, 7.0, 2.9), "sweep_left": (3.1416, 1e9, 0.01),
                 "peak_time_right": (1.0, 1.0001, 2.0, 0.999), "peak_time_left": (-1e-9, 1.0, 0.001)}[name]
        for value in HOSTILE_FLOATS + extra:
            out.append(base(**{name: value}))
    for profile in ("", "banana", HUGE, "triangular ", "TRIANGULAR", "smooth", "\u00e9\u2603"):
        out.append(base(profile=profile))
    for name in ("c_star", "i_star", "u_star", "requested_roll", "predicted_roll", "predicted_roll_rate"):
        for value in (math.nan, math.inf, -1e300):
            out.append(base(**{name: value}))
    out.append(base(reason=HUGE))
    out.append(base(header=Header(frame_id=HUGE, stamp=Time(sec=-2**31, nanosec=2**32 - 1))))
    out.append(base(feasible=False, reason="out of reach: nearest flown"))  # the planner's nearest reachable stroke
    out.append(base(feasible=False, reason="invalid", sweep_right=math.nan, sweep_left=math.nan,
                    peak_time_right=math.nan, peak_time_left=math.nan, predicted_roll=math.nan))
    out.append(base(feasible=True, sweep_right=math.nan, sweep_left=math.nan, peak_time_right=math.nan,
                    peak_time_left=math.nan))  # claims a stroke and carries none
    out.append(base(sweep_right=-1.0, sweep_left=math.inf, peak_time_right=math.nan, peak_time_left=-5.0,
                    stroke_duration=-1e300, profile=""))
    # The trajectory: rigs fly the sweeps and peak times, so none of these may matter, nor crash anything.
    out.append(base(trajectory=JointTrajectory(joint_names=["a", "b", "c"])))
    out.append(base(trajectory=JointTrajectory(joint_names=[WING_JOINTS[0]] * 2, points=[
        JointTrajectoryPoint(positions=[math.nan], velocities=[1e300] * 3, accelerations=[],
                             effort=[math.inf], time_from_start=Duration(sec=-2**31, nanosec=2**32 - 1))])))
    out.append(base(trajectory=JointTrajectory(joint_names=[HUGE], points=[JointTrajectoryPoint()] * 3)))
    return out


# ---- the planned return (issue 11): DownstrokeProfile.return_duration_*, predicted_return_roll[_rate] -------------

RETURN = (0.03, 0.02)  # a flyable planned return [s] (right, left): the other wing's, while one is hostile
RETURN_FIELDS = ("return_duration_right", "return_duration_left")


def hostile_return_profiles(first_id: int, *, duration: float, sweeps) -> list[tuple[DownstrokeProfile, str]]:
    """(profile, what its one StrokeResult must be) for every hostile value of the return's fields, on a stroke that
    is valid: a field name (refused, the reason naming that field), "flown" (the rig flies it: with the planned return
    when the durations are > 0), or ANY (a range boundary).

    What the rigs do with the fields (messages.return_from_msg, domain.stroke.ReturnStroke): both durations 0 (-0.0
    included) plan no return; otherwise each duration must be within STROKE_DURATION_RANGE, the right one checked
    first. predicted_return_roll is carried on the ticket and predicted_return_roll_rate not even that: neither is
    flown on nor checked, so a profile whose only bad value is one of these is flown.
    """
    ids = iter(range(first_id, first_id + 1000))
    out = []

    def case(want: str, **fields) -> None:
        msg = good_profile(next(ids), duration=duration, sweeps=sweeps)
        msg.return_duration_right, msg.return_duration_left = RETURN
        msg.predicted_return_roll, msg.predicted_return_roll_rate = -0.05, 0.0
        for name, v in fields.items():
            setattr(msg, name, v)
        out.append((msg, want))

    for name in RETURN_FIELDS:
        # 0.0 and -0.0 (in HOSTILE_FLOATS) with the other wing's > 0: a half-planned return is no "both 0".
        for v in HOSTILE_FLOATS + (1e-9, 0.0049, 10.0001, 1e4, SHORTEST):
            case(ANY if v == SHORTEST else name, **{name: v})
    case(RETURN_FIELDS[0], return_duration_right=math.nan, return_duration_left=math.nan)  # the first checked
    case(RETURN_FIELDS[0], return_duration_right=-1e300, return_duration_left=math.inf)
    for name in ("predicted_return_roll", "predicted_return_roll_rate"):
        for v in (math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324):
            case("flown", **{name: v})
    case("flown", return_duration_right=0.0, return_duration_left=0.0, predicted_return_roll=math.nan,
         predicted_return_roll_rate=math.nan)  # no return planned: what the planner's own answers carry
    case("flown", return_duration_right=-0.0, return_duration_left=-0.0, predicted_return_roll=math.inf)
    case("flown", return_duration_right=SHORTEST * 1.01, return_duration_left=LONGEST / 1000)
    return out


def check_return_results(cases: list[tuple[DownstrokeProfile, str]], results: dict[int, list], *,
                         returns_flown: bool, may_supersede: bool) -> list[str]:
    """Why the results of :func:`hostile_return_profiles` break their contract (one result each, checked by
    :func:`check_results` too): a refusal names the return field with the bad value; a flyable one is flown (or
    superseded in a full queue, if ``may_supersede``); a flown stroke whose return was planned reports the return's
    roll and rate finite on a rig that flies returns (``returns_flown``), NaN on a sim whose trials start from rest
    (it flies none)."""
    problems = []
    for msg, want in cases:
        got = results.get(msg.command_id, [])
        what = (f"profile {msg.command_id} (returns {msg.return_duration_right!r}/{msg.return_duration_left!r}, "
                f"predicted {msg.predicted_return_roll!r}/{msg.predicted_return_roll_rate!r}): "
                f"{[(r.status, r.reason[:100]) for r in got]}")
        if len(got) != 1 or want == ANY:
            continue  # check_results reports the count
        result = got[0]
        if want in RETURN_FIELDS:
            # The reason reads "return duration_right must be within [0.005, 10] s, got nan".
            wing = want.removeprefix("return_")
            if result.status != "refused" or "return" not in result.reason or wing not in result.reason:
                problems.append(f"{what}: expected refused naming {want}")
            continue
        if result.status not in (("flown", "superseded") if may_supersede else ("flown",)):
            problems.append(f"{what}: expected flown")
        elif result.status == "flown" and (msg.return_duration_right, msg.return_duration_left) != (0.0, 0.0):
            finite = math.isfinite(result.return_roll) and math.isfinite(result.return_roll_rate)
            if finite != returns_flown:
                problems.append(f"{what}: return_roll {result.return_roll!r}, return_roll_rate "
                                f"{result.return_roll_rate!r} (the rig {'flies' if returns_flown else 'skips'} "
                                f"returns)")
    return problems


def extreme_id_profiles(duration: float) -> list[DownstrokeProfile]:
    low, high = good_profile(0, duration=duration), good_profile(2**32 - 1, duration=duration)
    return [low, high]


def check_results(profiles: list[DownstrokeProfile], results: dict[int, list], *, rig: str) -> list[str]:
    """Why the results break "every profile that describes a stroke gets exactly one StrokeResult"."""
    problems = []
    for msg in profiles:
        got, want = results.get(msg.command_id, []), verdict(msg)
        what = (f"{rig} profile {msg.command_id} ({want}: duration {msg.stroke_duration!r}, sweeps "
                f"{msg.sweep_right!r}/{msg.sweep_left!r}, peaks {msg.peak_time_right!r}/{msg.peak_time_left!r}, "
                f"profile {msg.profile[:20]!r})")
        if want == NO_STROKE:
            if len(got) > 1 or (got and got[0].status not in ("refused",)):
                problems.append(f"{what}: {[(r.status, r.reason[:80]) for r in got]}")
            continue
        if len(got) != 1:
            problems.append(f"{what}: {len(got)} results {[(r.status, r.reason[:80]) for r in got]}")
            continue
        result = got[0]
        if result.status not in STATUSES or (result.status != "flown" and not result.reason):
            problems.append(f"{what}: status {result.status!r} reason {result.reason!r}")
        elif want == REFUSE and result.status != "refused":
            problems.append(f"{what}: status {result.status!r}, expected 'refused'")
        elif want == FLY and result.status == "refused":
            problems.append(f"{what}: a stroke the planner can produce was refused: {result.reason}")
    return problems


# ---- JointState (/wing_commands) -----------------------------------------------------------------------------------

def hostile_joint_states() -> list[JointState]:
    r, l_ = WING_JOINTS
    out = [JointState(), joint_state([r, l_], []), joint_state([], [0.1, 0.2]), joint_state([r, l_], [0.1]),
           joint_state([r], [0.1, 0.2]), joint_state(["a", "b"], [0.1, 0.2]), joint_state([r, r], [0.1, 0.2]),
           joint_state([r, l_, r], [0.1, 0.2, 3.0]), joint_state([l_, r], [0.3, 0.1]),
           joint_state([r, l_], [0.1, 0.2], velocity=[math.nan], effort=[1e300] * 5),
           joint_state([HUGE, l_], [0.1, 0.2]), joint_state([r, l_], [0.1, 0.2], header=Header(frame_id=HUGE)),
           joint_state([f"j{k}" for k in range(BIG)] + [r, l_], [0.5] * BIG + [0.1, 0.2]),
           joint_state([r, l_], [0.1] * BIG), joint_state([r] * BIG, [0.2] * BIG)]
    for value in HOSTILE_FLOATS + (3.2, -3.2, 2.95, -0.2):
        out.append(joint_state([r, l_], [value, 0.2]))
        out.append(joint_state([r, l_], [0.2, value]))
    out.append(joint_state([r, l_], [math.nan, math.inf]))
    return out


def publish_paced(peer, publisher, messages, gap: float = 0.02) -> None:
    """One message, then spin ``gap`` s: a depth-10 subscription takes each one (streamed setpoints are keep-last)."""
    for msg in messages:
        publisher.publish(msg)
        peer.wait(lambda: False, gap)


def test_sim_survives_every_malformed_profile_and_wing_command_and_answers_every_stroke(sim, peer, figures):
    process = sim("wing_max:=2.9")
    client = peer("sim_barrage")
    results = client.collect(StrokeResult, "/stroke_result", reliable(keep_all=True))
    joints = client.collect(JointState, "/joint_states", qos_profile_sensor_data)
    profiles_pub = client.node.create_publisher(DownstrokeProfile, "/downstroke_profile", reliable(500, keep_all=True))
    wings_pub = client.node.create_publisher(JointState, "/wing_commands", reliable(10))
    assert wait_for_match(client, profiles_pub, wings_pub, subscriber="/sim", timeout=20.0), process.output()
    assert client.wait(lambda: len(joints) > 0, 20.0), process.output()

    return_cases = hostile_return_profiles(25_000, duration=0.02, sweeps=(1.2, 1.7))
    profiles = (hostile_profiles(20_000, duration=0.02) + [m for m, _ in return_cases]
                + extreme_id_profiles(duration=0.02))
    huge = good_profile(29_999, duration=0.02)
    huge.trajectory = big_trajectory()
    profiles.append(huge)
    for msg in profiles:
        profiles_pub.publish(msg)
    # Item 1 of issue 13: an invalid profile and an invalid /wing_commands, in either order.
    wing_messages = hostile_joint_states()
    publish_paced(client, wings_pub, wing_messages)
    tail = good_profile(29_998, duration=0.02)
    tail.stroke_duration = math.nan
    publish_paced(client, wings_pub, [joint_state(["a"], [math.nan])])
    profiles_pub.publish(tail)
    profiles.append(tail)
    publish_paced(client, wings_pub, [joint_state(["b"], [math.inf])])

    owed = {m.command_id for m in profiles if verdict(m) != NO_STROKE}
    wait_settled(client.wait, lambda: owed <= {r.command_id for r in results.messages} or process.proc.poll() is not None,
                 lambda: len(results))
    client.sleep(0.5)
    figures.add("inputs_tried", len(profiles) + len(wing_messages) + 2)
    figures.add("messages_sent", len(profiles) + len(wing_messages) + 2)
    figures.add("results", len(results))
    assert process.proc.poll() is None, ("the sim died", process.output()[-3000:])
    # Still flies a good profile.
    n = len(results)
    profiles_pub.publish(good_profile(29_990))
    assert client.wait(lambda: any(r.command_id == 29_990 for r in results.messages[n:]), 30.0), \
        process.output()[-3000:]
    assert [r for r in results.messages[n:] if r.command_id == 29_990][0].status == "flown"
    got = by_id(results.messages, "command_id")
    figures.add("lost", len(owed - set(got)))
    problems = check_results(profiles, got, rig="sim")
    problems += check_return_results(return_cases, got, returns_flown=True, may_supersede=True)  # continuous: default
    figures.add("return_fields_tried", len(return_cases))
    assert not problems, f"{len(problems)} problems:\n" + "\n".join(problems[:25])
    positions = [p for m in joints.messages for p in m.position[1:]]
    assert positions and all(math.isfinite(p) and math.radians(-10.0) - 1e-9 <= p <= 2.9 + 1e-9 for p in positions)
    figures.add("faults_survived", len(profiles) + len(wing_messages) + 2)


def test_sim_reset_in_mid_stroke_leaves_no_stroke_without_a_result(sim, peer, figures):
    """``~/reset`` (std_srvs/Trigger) while a stroke flies and two more wait: each still gets exactly one
    StrokeResult (interrupted or superseded, with the reason), nothing vanishes."""
    process = sim()
    client = peer("sim_reset")
    results = client.collect(StrokeResult, "/stroke_result", reliable(keep_all=True))
    joints = client.collect(JointState, "/joint_states", qos_profile_sensor_data)
    profiles_pub = client.node.create_publisher(DownstrokeProfile, "/downstroke_profile", reliable())
    assert wait_for_match(client, profiles_pub, subscriber="/sim", timeout=20.0), process.output()
    assert client.wait(lambda: len(joints) > 0, 20.0), process.output()
    ids = (60, 61, 62)
    for command_id in ids:
        profiles_pub.publish(good_profile(command_id, duration=2.0, sweeps=(1.0, 1.0)))
    assert client.wait(lambda: joints.messages[-1].position[1] > 0.2, 10.0), process.output()[-3000:]
    assert client.call(Trigger, "/sim/reset", Trigger.Request()).success
    figures.add("faults_injected")
    wait_settled(client.wait, lambda: {r.command_id for r in results.messages} >= set(ids), lambda: len(results),
                 quiet=3.0, timeout=15.0)
    client.sleep(0.3)
    got = by_id(results.messages, "command_id")
    figures.add("inputs_tried", len(ids) + 1)
    figures.add("lost", len(set(ids) - set(got)))
    assert process.proc.poll() is None, process.output()[-3000:]
    summary = {i: [(r.status, r.reason) for r in got.get(i, [])] for i in ids}
    assert all(len(got.get(i, [])) == 1 for i in ids), ("strokes dropped by ~/reset got no StrokeResult", summary)
    assert all(r[0][0] in STATUSES and (r[0][0] == "flown" or r[0][1]) for r in summary.values()), summary
    assert summary[60][0][0] == "interrupted", summary
    figures.add("faults_survived")


@pytest.mark.slow
def test_driver_survives_every_malformed_profile_wing_command_and_lifecycle_request(device, driver, figures):
    rig = device("rig")
    # Fast back to the stroke-start pose between the barrage's strokes (the rig's limit is 60 rad/s).
    client = driver(rig, watchdog_timeout=0.2, preposition_speed=20.0)
    assert client.transition("configure"), client.process.output()
    assert client.transition("activate"), client.process.output()
    profiles_pub = client.node.create_publisher(DownstrokeProfile, "/downstroke_profile", reliable(500, keep_all=True))
    results = Collector()
    client.node.create_subscription(StrokeResult, "/stroke_result", results, reliable(keep_all=True))
    assert wait_for_match(client, profiles_pub, count=2, subscriber="/driver", timeout=20.0), client.process.output()
    assert client.wait(lambda: len(client.joints) > 0, 20.0), client.process.output()

    return_cases = hostile_return_profiles(35_000, duration=0.02, sweeps=(0.3, 0.45))
    profiles = (hostile_profiles(30_000, duration=0.02, sweeps=(0.3, 0.45)) + [m for m, _ in return_cases]
                + extreme_id_profiles(duration=0.02))
    huge = good_profile(39_999, duration=0.02)
    huge.trajectory = big_trajectory()
    profiles.append(huge)
    for msg in profiles:
        profiles_pub.publish(msg)
    wing_messages = hostile_joint_states()
    publish_paced(client, client.wing_commands, wing_messages)
    # Lifecycle requests that name no transition, or one that is not allowed from "active".
    bad_transitions = [Transition(id=0), Transition(id=99), Transition(id=255, label="kaboom"),
                       Transition(id=Transition.TRANSITION_CONFIGURE), Transition(id=Transition.TRANSITION_CLEANUP),
                       Transition(label=HUGE)]
    for transition in bad_transitions:
        response = client._call(client._change, ChangeState.Request(transition=transition))
        assert not response.success, transition
    assert client.state() == "active"

    owed = {m.command_id for m in profiles if verdict(m) != NO_STROKE}
    wait_settled(client.wait, lambda: owed <= {r.command_id for r in results.messages}
                 or client.process.proc.poll() is not None, lambda: len(results))
    client.wait(lambda: False, 0.5)
    figures.add("inputs_tried", len(profiles) + len(wing_messages) + len(bad_transitions))
    figures.add("messages_sent", len(profiles) + len(wing_messages) + len(bad_transitions))
    figures.add("results", len(results))
    assert client.process.proc.poll() is None, ("the driver died", client.process.output()[-3000:])
    received = rig.received()
    audit = audit_rig(received, cal=CAL["rig"])
    figures.add("setpoints_checked", audit.setpoints)
    figures.add("limit_violations", audit.angle_violations + audit.speed_violations)
    assert audit.ok(), audit
    # Still streams, and flies a good profile.
    n = len(results)
    profiles_pub.publish(good_profile(39_990))
    assert client.wait(lambda: any(r.command_id == 39_990 for r in results.messages[n:]), 30.0), \
        client.process.output()[-3000:]
    assert [r for r in results.messages[n:] if r.command_id == 39_990][0].status == "flown"
    assert len(rig.received()) > len(received)
    got = by_id(results.messages, "command_id")
    figures.add("lost", len(owed - set(got)))
    problems = check_results(profiles, got, rig="driver")
    problems += check_return_results(return_cases, got, returns_flown=True, may_supersede=False)
    figures.add("return_fields_tried", len(return_cases))
    assert not problems, f"{len(problems)} problems:\n" + "\n".join(problems[:25])
    figures.add("faults_survived", len(profiles) + len(wing_messages) + len(bad_transitions))
