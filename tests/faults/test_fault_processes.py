"""kill -9 of each process, and a restart: the survivors keep working, the restarted process works again.

The driver on an emulated rig: killed with the wings held away from the safe pose, the device's own watchdog parks
them (seen from the emulator's state); a new driver process configures, activates and streams again.
"""
from __future__ import annotations

import signal
import time

import pytest

from faults.support_faults import (CAL, audit_rig, audit_targets, device_wings, driver_answers, good_profile, reliable,
                                   results_for, stream_while, wings_at)
from rollflap_ros.hardware.riglink import Status
from rollflap_ros.msg import DownstrokeProfile, RollCommand, StrokeResult
from support import wait_for_match

pytestmark = pytest.mark.ros


def kill9(process) -> None:
    process.proc.send_signal(signal.SIGKILL)
    assert process.proc.wait(timeout=10) == -signal.SIGKILL


@pytest.mark.slow
def test_kill9_of_planner_and_sim_the_survivor_keeps_working_and_the_restarted_one_works_again(
        planner, sim, peer, figures):
    plan, fly = planner(), sim()
    client = peer("kill_client")
    profiles = client.collect(DownstrokeProfile, "/downstroke_profile", reliable(keep_all=True))
    results = client.collect(StrokeResult, "/stroke_result", reliable(keep_all=True))
    commands = client.node.create_publisher(RollCommand, "/roll_command", reliable())
    direct = client.node.create_publisher(DownstrokeProfile, "/downstroke_profile", reliable())

    assert wait_for_match(client, commands, subscriber="/planner", timeout=60.0), (plan.output(), fly.output())
    assert wait_for_match(client, direct, count=2, subscriber="/sim", timeout=60.0), (plan.output(), fly.output())
    assert client.wait(lambda: bool(client.endpoints("/downstroke_profile", publishers=True))
                       and bool(client.endpoints("/stroke_result", publishers=True)), 60.0), \
        (plan.output(), fly.output())
    client.sleep(0.5)

    def after_restart(first_id: int, send) -> int:
        """A process that just started may not have discovered its peers yet (volatile DDS: what is published before
        the match is not for it). Send new ids until one is flown; return how many were needed."""
        for attempt in range(6):
            send(first_id + attempt)
            if client.wait(lambda: results_for(results, first_id + attempt), 5.0):
                assert results_for(results, first_id + attempt)[0].status == "flown"
                return attempt + 1
        raise AssertionError(("nothing flown after a (re)start", plan.output()[-2000:], fly.output()[-2000:]))

    def via_planner(command_id: int) -> None:
        commands.publish(RollCommand(id=command_id, roll_angle=0.2))
        assert client.wait(lambda: any(m.command_id == command_id for m in profiles.messages), 15.0), \
            (command_id, plan.output()[-2000:])

    figures.set("commands_needed_at_start", after_restart(10, via_planner))
    # The planner dies: the sim keeps flying what it is sent.
    known_planner = client.endpoints("/roll_command", publishers=False)
    kill9(plan)
    figures.add("faults_injected")
    direct.publish(good_profile(2))
    assert client.wait(lambda: results_for(results, 2), 15.0), fly.output()[-2000:]
    assert results_for(results, 2)[0].status == "flown" and fly.proc.poll() is None
    # A new planner: commands are answered and flown again.
    plan = planner()
    assert client.wait_new_endpoint("/roll_command", publishers=False, known=known_planner, timeout=60.0), \
        plan.output()
    figures.set("commands_needed_after_planner_restart", after_restart(30, via_planner))
    figures.add("faults_survived")
    # The sim dies: the planner keeps answering.
    known_sim = client.endpoints("/stroke_result", publishers=True)
    kill9(fly)
    figures.add("faults_injected")
    fly = sim()  # starts while the planner shows it survived
    via_planner(4)  # the planner survives the sim
    assert plan.proc.poll() is None
    # The new sim flies new profiles.
    assert client.wait_new_endpoint("/stroke_result", publishers=True, known=known_sim, timeout=60.0), fly.output()
    figures.set("commands_needed_after_sim_restart", after_restart(50, via_planner))
    after_restart(60, lambda command_id: direct.publish(good_profile(command_id)))
    figures.add("faults_survived")
    figures.add("messages_sent", 6)
    figures.add("inputs_tried", 2)


@pytest.mark.parametrize("kind", ["rig", "dynamixel"])
def test_kill9_of_the_driver_the_devices_watchdog_takes_over_and_a_new_driver_configures_again(
        kind, device, driver, figures):
    """rig: its watchdog (0.25 s without a SETPOINT or HEARTBEAT) brings the wings to the safe pose. Dynamixel: the
    Bus Watchdog the driver set at configure fires (register -1) and the servos stop where they are; the next driver
    must clear it, or its goals are refused."""
    dev = device(kind)
    first = driver(dev, watchdog_timeout=0.2)
    assert first.transition("configure") and first.transition("activate"), first.process.output()[-3000:]
    held = (0.6, 0.4)
    assert stream_while(first, *held, lambda: wings_at(dev, held), 10.0), device_wings(dev)
    stream_while(first, *held, lambda: False, 0.3)  # the stream goes on right up to the kill
    kill9(first.process)
    killed_at = time.monotonic()
    figures.add("faults_injected")
    index_after_kill = len(dev.received())
    if kind == "rig":
        took_over = first.wait(lambda: dev.state()["status"] & Status.WATCHDOG and wings_at(dev, (0.0, 0.0)), 5.0)
    else:
        took_over = first.wait(lambda: all(v == -1 for v in dev.state()["bus_watchdog"].values()), 5.0)
    figures.set("device_watchdog_after_kill_s", round(time.monotonic() - killed_at, 3))
    assert took_over, (f"the {kind}'s watchdog did not take over after the driver was killed", dev.state())

    second = driver(dev, watchdog_timeout=0.2)
    assert driver_answers(second), second.process.output()
    assert second.transition("configure"), second.process.output()[-3000:]
    assert second.transition("activate"), second.process.output()[-3000:]
    target = (0.3, 0.2)
    assert stream_while(second, *target, lambda: wings_at(dev, target), 10.0), \
        ("a new driver does not move the servos", dev.state().get("bus_watchdog"), device_wings(dev))
    if kind == "rig":
        state = dev.state()
        assert state["status"] & Status.ARMED and not state["status"] & Status.WATCHDOG, state
        audit = audit_rig(dev.received(), cal=CAL["rig"], resets={index_after_kill: (0.0, 0.0)})
    else:
        audit = audit_targets(dev.received(), cal=CAL[kind], reconnects=(index_after_kill,))
    figures.add("setpoints_checked", audit.setpoints)
    figures.add("limit_violations", audit.angle_violations + audit.speed_violations)
    assert audit.ok(), audit
    figures.add("faults_survived")
