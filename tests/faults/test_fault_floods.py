"""Floods over real DDS: three publishers sending as fast as they go, each command and each profile accounted for.

The publishers are reliable KEEP_ALL (so nothing is lost on the sending side) and the test's subscriptions too (so
nothing is lost on the receiving side): whatever goes missing went missing in the node. Only counts are asserted,
never rates.
"""
from __future__ import annotations

import math
import time

import pytest

from faults.support_faults import by_id, good_profile, reliable, wait_settled
from rollflap_ros.msg import DownstrokeProfile, RollCommand, StrokeResult
from rollflap_ros.srv import PlanRoll
from support import wait_for_match

pytestmark = pytest.mark.ros
PUBLISHERS = 3


def test_three_publishers_flooding_the_planner_get_exactly_one_answer_per_command(planner, peer, figures):
    per_publisher = 1000
    process = planner()
    client = peer("flood_client")
    profiles = client.collect(DownstrokeProfile, "/downstroke_profile", reliable(keep_all=True))
    senders = [peer(f"flood_sender_{k}") for k in range(PUBLISHERS)]
    publishers = [s.node.create_publisher(RollCommand, "/roll_command", reliable(per_publisher, keep_all=True))
                  for s in senders]
    assert client.call(PlanRoll, "/plan_roll", PlanRoll.Request(command=RollCommand(id=1, roll_angle=0.1))), \
        process.output()
    assert wait_for_match(client, *publishers, subscriber="/planner", timeout=20.0), process.output()
    assert client.wait(lambda: profiles_matched(client), 20.0), process.output()

    expected = set()
    started = time.monotonic()
    for k in range(per_publisher):  # interleaved, as fast as the publishers go
        for p, publisher in enumerate(publishers):
            command_id = 100_000 * (p + 1) + k
            roll = math.radians(-30.0 + 60.0 * ((k * 7 + p * 13) % 101) / 100.0)
            publisher.publish(RollCommand(id=command_id, roll_angle=roll, stroke_duration=0.01))
            expected.add(command_id)
    all_in = wait_settled(client.wait, lambda: len(profiles) >= len(expected), lambda: len(profiles), quiet=8.0,
                          timeout=120.0)
    figures.set("seconds_to_last_answer (informative)", round(time.monotonic() - started, 2) if all_in else None)
    client.sleep(1.0)  # duplicates, if any, arrive by now
    answers = by_id(profiles.messages, "command_id")
    lost = expected - set(answers)
    duplicates = {i: len(v) for i, v in answers.items() if len(v) > 1}
    figures.set("publishers", PUBLISHERS)
    figures.add("messages_sent", len(expected))
    figures.add("inputs_tried", len(expected))
    figures.add("answers", len(profiles))
    figures.add("lost", len(lost))
    figures.set("duplicates", len(duplicates))
    assert process.proc.poll() is None, process.output()[-3000:]
    assert not lost, (f"{len(lost)} of {len(expected)} commands got no answer (3 publishers x {per_publisher}, "
                      f"reliable keep-all)", sorted(lost)[:10])
    assert not duplicates, dict(list(duplicates.items())[:10])
    assert set(answers) == expected, sorted(set(answers) - expected)[:10]
    not_feasible = [(m.command_id, m.reason) for m in profiles.messages if not m.feasible]
    assert not not_feasible, not_feasible[:5]
    figures.add("faults_survived", 1)


def profiles_matched(client) -> bool:
    return bool(client.endpoints("/downstroke_profile", publishers=True))


def test_three_publishers_flooding_the_sim_get_exactly_one_stroke_result_per_profile(sim, peer, figures):
    per_publisher = 400
    duration = 0.006  # s: valid (STROKE_DURATION_RANGE) and short, so even a sim that flies every one is done soon
    process = sim()
    client = peer("sim_flood_client")
    results = client.collect(StrokeResult, "/stroke_result", reliable(keep_all=True))
    senders = [peer(f"sim_flood_sender_{k}") for k in range(PUBLISHERS)]
    publishers = [s.node.create_publisher(DownstrokeProfile, "/downstroke_profile",
                                          reliable(per_publisher, keep_all=True)) for s in senders]
    assert wait_for_match(client, *publishers, subscriber="/sim", timeout=20.0), process.output()
    assert client.wait(lambda: client.endpoints("/stroke_result", publishers=True), 20.0), process.output()

    expected = set()
    started = time.monotonic()
    for k in range(per_publisher):
        for p, publisher in enumerate(publishers):
            command_id = 100_000 * (p + 1) + k
            publisher.publish(good_profile(command_id, duration=duration, sweeps=(0.2 + 0.001 * k, 0.3)))
            expected.add(command_id)
    all_in = wait_settled(client.wait, lambda: {r.command_id for r in results.messages} >= expected,
                          lambda: len(results), quiet=8.0, timeout=120.0)
    figures.set("seconds_to_last_result (informative)", round(time.monotonic() - started, 2) if all_in else None)
    client.sleep(1.0)
    got = by_id(results.messages, "command_id")
    lost = expected - set(got)
    duplicates = {i: len(v) for i, v in got.items() if len(v) > 1}
    statuses = {}
    for r in results.messages:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    figures.set("publishers", PUBLISHERS)
    figures.add("messages_sent", len(expected))
    figures.add("inputs_tried", len(expected))
    figures.add("results", len(results))
    figures.add("lost", len(lost))
    figures.set("duplicates", len(duplicates))
    figures.set("statuses", statuses)
    assert process.proc.poll() is None, process.output()[-3000:]
    assert not lost, (f"{len(lost)} of {len(expected)} profiles got no StrokeResult (3 publishers x {per_publisher})",
                      statuses, sorted(lost)[:10])
    assert not duplicates, dict(list(duplicates.items())[:10])
    wrong = [(r.command_id, r.status, r.reason) for r in results.messages
             if r.status not in ("flown", "superseded") or (r.status != "flown" and not r.reason)]
    assert not wrong, wrong[:5]
    # Whatever the queueing policy, the newest profile is never superseded: one of the three last ones was flown.
    lasts = [r.status for r in results.messages if r.command_id % 100_000 == per_publisher - 1]
    assert "flown" in lasts, lasts
    figures.add("faults_survived", 1)
