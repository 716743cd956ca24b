"""SIGINT once, SIGINT twice 50 ms apart, SIGTERM: every node exits with status 0 and no traceback; the driver
parks the wings first (seen at the emulated rig: the last setpoint it received is the safe pose, reached within the
speed limit) although setpoints keep coming on /wing_commands until it has exited.

The three ways run side by side, one planner, sim and driver (each on a rig of its own) per way, the nodes renamed
(``-r __node:=...``) so that each driver has its own lifecycle services: one start-up's wait instead of three.
"""
from __future__ import annotations

import os
import signal
import time

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from sensor_msgs.msg import JointState

from faults.support_faults import BAUD, CAL, CAL_DIR, audit_rig, rig_wings_at
from hil.driver_client import driver_args
from support import installed_executable, wait_for_match

pytestmark = pytest.mark.ros
WAYS = {"sigint": [signal.SIGINT], "sigint_twice": [signal.SIGINT, signal.SIGINT], "sigterm": [signal.SIGTERM]}


def node_args(executable: str, name: str, *params: str) -> list[str]:
    args = [installed_executable(executable), "--ros-args", "-r", f"__node:={name}"]
    for param in params:
        args += ["-p", param]
    return args


def test_each_node_exits_cleanly_on_sigint_sigint_twice_and_sigterm_and_the_driver_parks_first(
        processes, device, peer, figures):
    started = {}
    for way in WAYS:
        started[(way, "planner")] = processes(node_args("planner_node", f"planner_{way}", "c_star:=1.0"),
                                              name=f"planner_{way}")
        started[(way, "sim")] = processes(node_args("sim_node", f"sim_{way}", "c_star:=1.0"), name=f"sim_{way}")
    client = peer("signal_client")
    # The planners build their tables first, and only then do the rigs (1 kHz emulators) and the drivers (500 Hz
    # streams) start: all twelve at once on two cores left a planner without a line of output after 60 s in a CI run.
    ready = {"planner": "planner ready", "sim": "sim ready"}
    assert client.wait(lambda: all(ready[kind] in p.output() for (way, kind), p in started.items()), 60.0), \
        ({k: (p.proc.poll(), p.output()[-300:]) for k, p in started.items() if ready[k[1]] not in p.output()},
         f"load average {os.getloadavg()}")
    rigs = {way: device("rig") for way in WAYS}
    for way, rig in rigs.items():
        driver = driver_args(port=rig.port, backend="rig", baud=BAUD["rig"], calibration_file=str(CAL_DIR / "rig.yaml"),
                             # Twelve processes share two cores here: a test publisher stalled past a short watchdog
                             # would send the wings home by itself, and this test is about the signals.
                             watchdog_timeout=2.0, settle_time=0.05, handshake_timeout=3.0)
        started[(way, "driver")] = processes(driver[:2] + ["-r", f"__node:=driver_{way}"] + driver[2:],
                                             name=f"driver_{way}")
    wings = client.node.create_publisher(JointState, "/wing_commands", 10)
    for way in WAYS:
        rigs[way].wait_ready()
        for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            response = client.call(ChangeState, f"/driver_{way}/change_state",
                                   ChangeState.Request(transition=Transition(id=transition)), timeout=60.0)
            assert response is not None and response.success, (way, started[(way, "driver")].output()[-3000:])
    for way in WAYS:
        assert wait_for_match(client, wings, count=len(WAYS), subscriber=f"/driver_{way}", timeout=60.0), \
            {k: p.output()[-500:] for k, p in started.items()}
    held = (0.6, 0.4)

    def stream(seconds: float, until=lambda: False, every: int = 1) -> bool:
        """Publish ``held`` every 10 ms for up to ``seconds``, asking ``until()`` at every ``every``-th message."""
        deadline, sent = time.monotonic() + seconds, 0
        while time.monotonic() < deadline and not (sent % every == 0 and until()):
            wings.publish(JointState(name=["right_wing_flap", "left_wing_flap"], position=list(held)))
            sent += 1
            client.sleep(0.01)
        return until()

    # Each rig must have had the streamed pose once. Twelve processes and three 1 kHz emulators share two cores here,
    # so a driver may miss the stream for a while and park (a CI run found all three parking at once after 15 s):
    # that is the watchdog working, not what this test is about, so a rig that had the pose stays counted.
    reached = set()

    def all_reached() -> bool:
        reached.update(way for way, rig in rigs.items() if way not in reached and rig_wings_at(rig, held))
        return len(reached) == len(rigs)

    assert stream(30.0, all_reached, every=10), (reached, {way: rig.state()["wings"] for way, rig in rigs.items()})
    for k in range(2):
        for (way, kind), process in started.items():
            if k < len(WAYS[way]):
                process.proc.send_signal(WAYS[way][k])
        stream(0.05)
    # The stream keeps coming until every driver has gone: parking must not depend on it stopping.
    stream(30.0, lambda: all(p.proc.poll() is not None for p in started.values()))
    figures.add("faults_injected", sum(len(WAYS[way]) for way, _ in started))

    problems = []
    for (way, kind), process in started.items():
        code, output = process.proc.poll(), process.output()
        if code != 0:
            problems.append(f"{kind} ({way}) exited with {code}: {output[-800:]}")
        if "Traceback" in output:
            problems.append(f"{kind} ({way}) printed a traceback: {output[-1500:]}")
    for way, rig in rigs.items():
        received = rig.received()
        last = received[-1]
        if not (abs(last[2]) < 1e-6 and abs(last[3]) < 1e-6):
            problems.append(f"driver ({way}): its last setpoint was {last[2:]} rad, not the safe pose: it did not "
                            "park the wings")
        audit = audit_rig(received, cal=CAL["rig"])
        figures.add("setpoints_checked", audit.setpoints)
        figures.add("limit_violations", audit.angle_violations + audit.speed_violations)
        if not audit.ok():
            problems.append(f"driver ({way}): {audit}")
    assert not problems, "\n".join(problems)
    figures.add("faults_survived", len(started))
