"""Devices that fail under an active driver: unplugged and replugged mid-stroke, restarted in place mid-stroke,
e-stopped or deactivated mid-stroke, and talking garbage.

What is checked is what a device can see: every setpoint it received (the emulators record them) within the
calibration's angle limits and speed limit, also across the fault; the stroke that was cut reported "interrupted"
on /stroke_result with a reason; streaming resumes; the driver alive and its errors counted in /diagnostics.
"""
from __future__ import annotations

import random
import struct

import pytest

from faults.support_faults import (CAL, audit_rig, audit_targets, diag_values, driver_answers, good_profile,
                                   received_angles, reliable, results_for, stream_while)
from rollflap_ros.hardware import dynamixel, riglink
from rollflap_ros.hardware.crc import crc16
from rollflap_ros.msg import StrokeResult
from support import Collector, wait_for_match

pytestmark = pytest.mark.ros
# A slow stroke, well inside every calibration's speed limit (peak 2 * sweep / t_f = 1.8 rad/s): 1 s to cut it in.
LONG_STROKE = dict(duration=1.0, sweeps=(0.9, 0.7), peaks=(0.5, 0.5))
MID_STROKE = 0.3  # rad: the right wing past this is in mid-stroke


def active_driver(device_kind, device, driver, **params):
    dev = device(device_kind)
    client = driver(dev, watchdog_timeout=0.2, **params)
    assert client.transition("configure"), client.process.output()[-3000:]
    assert client.transition("activate"), client.process.output()[-3000:]
    results = Collector()
    client.node.create_subscription(StrokeResult, "/stroke_result", results, reliable(keep_all=True))
    profiles = client.node.create_publisher(type(good_profile(0)), "/downstroke_profile", reliable())
    assert wait_for_match(client, profiles, count=2, subscriber="/driver", timeout=20.0), \
        client.process.output()[-3000:]
    assert client.wait(lambda: len(client.diagnostics) > 0, 20.0), client.process.output()[-3000:]
    return dev, client, results, profiles


def angles(dev, received_entry) -> tuple[float, float]:
    return received_angles(dev.kind, received_entry)


def at_rest(client, dev) -> int:
    """Stream the stroke-start pose until the device has it; return the device log's length then."""
    assert stream_while(client, 0.0, 0.0, lambda: any(max(abs(a) for a in angles(dev, e)) < 1e-3
                                                      for e in dev.received()[-3:]), 15.0), dev.received()[-3:]
    return len(dev.received())


def fly_long(client, dev, profiles, command_id: int, *, wait: bool = True, **stroke) -> int:
    """Fly LONG_STROKE (or ``stroke``'s changes to it) from rest; with ``wait``, wait until it is in mid-stroke: the
    right wing past MID_STROKE since the wings were at rest (a rig's own wings, as it plays strokes itself; a
    setpoint the device received, for the others), watched in the device's process. Returns the device log's
    length at rest."""
    start = at_rest(client, dev)
    profiles.publish(good_profile(command_id, **{**LONG_STROKE, **stroke}))
    if wait:
        assert dev.call("wait_beyond", (start, MID_STROKE, 10.0)), \
            (dev.received()[-3:], client.process.output()[-3000:])
    return start


def cut_and_check(client, dev, results, profiles, figures, *, cut, restore, command_id: int):
    """Fly a long stroke, ``cut()`` it in mid-stroke (``cut`` returns the device log's length at the fault),
    ``restore()``; the cut stroke must be reported interrupted, streaming must resume, a new stroke must be flown.
    Returns the index into the device's log where its new session starts, and what went wrong (every check is made,
    so that one report shows all of it)."""
    problems = []
    start = fly_long(client, dev, profiles, command_id, wait=False)
    # The device faults itself once the stroke is past MID_STROKE: when the test polled the wings and then asked, a
    # loaded run's unplug came after the 1 s stroke had ended (reported "flown", rightly).
    mark = cut(start)  # the device log's length at the fault: every setpoint from this index on came after it
    assert mark is not None, ("the stroke never got past mid-stroke", dev.received()[-3:])
    figures.add("faults_injected")
    client.wait(lambda: False, 0.5)
    restore()
    if not client.wait(lambda: results_for(results, command_id), 10.0):
        problems.append(f"the stroke cut in mid-flight ({command_id}) got no StrokeResult")
    got = results_for(results, command_id)
    if got and not (len(got) == 1 and got[0].status == "interrupted" and got[0].reason):
        problems.append(("the cut stroke was reported", [(r.status, r.reason, r.flown_roll) for r in got]))
    # Streaming resumes without a restart of the driver.
    target = (0.3, 0.2)
    if not stream_while(client, *target, lambda: any(
            max(abs(a - b) for a, b in zip(angles(dev, e), target)) < 0.01 for e in dev.received()[mark:][-5:]), 15.0):
        problems.append(("streaming did not resume", dev.state(), dev.received()[-2:], client.diag()))
    profiles.publish(good_profile(command_id + 1, duration=0.1))
    if not client.wait(lambda: results_for(results, command_id + 1), 15.0):
        problems.append("the next stroke got no StrokeResult")
    elif results_for(results, command_id + 1)[0].status != "flown":
        problems.append(("the next stroke was not flown", results_for(results, command_id + 1)[0]))
    if not problems:
        figures.add("faults_survived")
    return mark, problems


def audit(dev, *, marks: list[int], figures):
    received = dev.received()
    if dev.kind == "rig":
        resumes, strokes = dev.played()
        result = audit_rig(received, cal=CAL["rig"], resets={**resumes, **{m: (0.0, 0.0) for m in marks}},
                           strokes=strokes)
    else:
        result = audit_targets(received, cal=CAL[dev.kind], reconnects=tuple(marks))
    figures.add("setpoints_checked", result.setpoints)
    figures.add("limit_violations", result.angle_violations + result.speed_violations)
    return result


@pytest.mark.parametrize("kind", ["rig", "maestro"])
def test_unplug_and_replug_mid_stroke_interrupts_the_stroke_keeps_every_setpoint_in_limits_and_resumes(
        kind, device, driver, figures):
    dev, client, results, profiles = active_driver(kind, device, driver)
    mark, problems = cut_and_check(client, dev, results, profiles, figures,
                                   cut=lambda start: dev.call("unplug", (start, MID_STROKE, 10.0)),
                                   restore=lambda: dev.call("replug"), command_id=100)
    if not client.wait(lambda: int(client.diag()[2].get("reconnects", 0)) >= 1, 3.0):
        problems.append(("no reconnect in /diagnostics", client.diag()))
    result = audit(dev, marks=[mark], figures=figures)
    assert client.process.proc.poll() is None, client.process.output()[-3000:]
    assert result.ok(), (result, problems)
    assert not problems, problems


def test_rig_restarting_in_place_mid_stroke_interrupts_the_stroke_and_streaming_resumes(device, driver, figures):
    """The rig's controller resets with the port staying put (a UART-attached board's reset or brown-out): it comes
    back unarmed and answers setpoints with ERROR NOT_ARMED until a new HELLO."""
    dev, client, results, profiles = active_driver("rig", device, driver)
    mark, problems = cut_and_check(client, dev, results, profiles, figures,
                                   cut=lambda start: dev.call("restart", (start, MID_STROKE, 10.0)),
                                   restore=lambda: None, command_id=200)
    result = audit(dev, marks=[mark], figures=figures)
    assert client.process.proc.poll() is None, client.process.output()[-3000:]
    assert result.ok(), (result, problems)
    assert not problems, problems


def test_a_stroke_cut_by_estop_or_deactivate_is_reported_interrupted(device, driver, figures):
    dev, client, results, profiles = active_driver("rig", device, driver)
    for command_id, cut in ((300, "estop"), (310, "deactivate")):
        # A cut the host sends after it saw the wings mid-stroke: a 4 s stroke leaves it about 2.4 s to arrive (a
        # loaded test process may take a while), where the 1 s stroke left 0.6 s.
        fly_long(client, dev, profiles, command_id, duration=4.0)
        if cut == "estop":
            assert client.estop().success
        else:
            assert client.transition("deactivate")
        figures.add("faults_injected")
        assert client.wait(lambda: results_for(results, command_id), 5.0), \
            (f"the stroke cut by {cut} got no StrokeResult", client.process.output()[-3000:])
        got = results_for(results, command_id)
        assert len(got) == 1 and got[0].status == "interrupted" and got[0].reason, [(r.status, r.reason) for r in got]
        if cut == "estop":
            assert client.state() == "inactive"  # the e-stop takes the driver out of active; activate resumes
        assert client.transition("activate"), client.process.output()[-3000:]
        figures.add("faults_survived")
    result = audit(dev, marks=[], figures=figures)
    assert result.ok(), result


# ---- garbage on the wire -------------------------------------------------------------------------------------------

def rig_garbage(rng: random.Random) -> list[bytes]:
    """Random bytes, near-sync noise and every kind of malformed rig-link frame, from the device to the host."""
    chunks = [bytes(rng.getrandbits(8) for _ in range(256)) for _ in range(40)]  # 10 KiB of noise
    chunks += [riglink.SYNC + bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 80))) for _ in range(40)]

    def frame(version, msg_type, seq, payload, *, crc_ok=True):
        head = struct.pack("<2sBBHB", riglink.SYNC, version, msg_type, seq, len(payload) & 0xFF)
        crc = crc16(head + payload) ^ (0 if crc_ok else 0x1234)
        return head + payload + struct.pack("<H", crc)

    telemetry = riglink.Telemetry(timestamp_us=1, roll=0.0, roll_rate=0.0, right=0.0, left=0.0,
                                  status=riglink.Status(0), setpoint_seq=0).pack()
    absurd = struct.pack("<QiiiiHH", 2**64 - 1, 2**31 - 1, -2**31, 2**31 - 1, -2**31, 0xFFFF, 0xFFFF)
    for seq in range(30):
        chunks += [
            frame(2, riglink.MsgType.TELEMETRY, seq, telemetry, crc_ok=False),       # bad CRC
            frame(2, 0x7F, seq, b"\x00" * 5),                                         # unknown type, good CRC
            frame(2, riglink.MsgType.TELEMETRY, seq, telemetry[:-3]),                 # wrong length, good CRC
            frame(9, riglink.MsgType.TELEMETRY, seq, telemetry),                      # wrong version
            frame(2, riglink.MsgType.ACK, seq, b""),                                  # empty ACK
            struct.pack("<2sBBHB", riglink.SYNC, 2, 3, seq, 255) + b"\x00" * 10,      # impossible length
            frame(2, riglink.MsgType.TELEMETRY, seq, telemetry)[:-4],                 # truncated
            frame(2, riglink.MsgType.ERROR, seq, struct.pack("<BH", 0xEE, seq)),       # unknown error code
        ]
    # CRC-valid frames that decode but lie: roll, wings and rates at the int32 limits (about ±2147 rad), every status
    # bit, an unsolicited HELLO of another version and role.
    chunks += [frame(2, riglink.MsgType.TELEMETRY, 1000, absurd), frame(2, riglink.MsgType.TELEMETRY, 1001, absurd),
               riglink.encode_frame(message=riglink.Hello(version=1, role=riglink.Role.HOST), seq=1002, version=1),
               riglink.encode_frame(message=riglink.Hello(version=2, role=riglink.Role.DEVICE, device_id=1), seq=1003)]
    rng.shuffle(chunks)
    return chunks


def serial_garbage(kind: str, rng: random.Random) -> list[bytes]:
    chunks = [bytes(rng.getrandbits(8) for _ in range(256)) for _ in range(40)]
    if kind == "dynamixel":
        status = dynamixel.status(dxl_id=1, params=struct.pack("<i", 1234))
        chunks += [status[:-1] + bytes([status[-1] ^ 0xFF]), status[:7], dynamixel.status(dxl_id=77, params=b"\x01"),
                   dynamixel.status(dxl_id=1, error=0x80, params=b""), b"\xff\xff\xfd\x00" * 50,
                   b"\xff\xff\xfd\x00\x01\xff\xff" + b"\x00" * 20]
    else:
        chunks += [bytes([0x00, 0x7F] * 64), bytes(range(256))]
    rng.shuffle(chunks)
    return chunks


ERROR_COUNTERS = ("crc_errors", "framing_errors", "bytes_dropped", "device_errors", "timeouts")


def error_count(values: dict) -> int:
    return sum(int(values.get(k, 0)) for k in ERROR_COUNTERS)


@pytest.mark.parametrize("kind", ["rig", "maestro", "dynamixel"])
def test_garbage_from_the_device_is_survived_and_counted_in_diagnostics(kind, device, driver, figures):
    dev, client, results, profiles = active_driver(kind, device, driver)
    target = (0.4, 0.3)
    assert stream_while(client, *target, lambda: any(max(abs(a - b) for a, b in zip(angles(dev, e), target)) < 0.01
                                                     for e in dev.received()[-3:]), 10.0), dev.received()[-3:]
    before = diag_values(client.diagnostics, "driver")
    rng = random.Random(13)
    chunks = rig_garbage(rng) if kind == "rig" else serial_garbage(kind, rng)
    sent = 0
    for k in range(0, len(chunks), 20):  # in bursts, the stream going on in between
        sent += dev.call("inject", chunks[k:k + 20])
        stream_while(client, *target, lambda: False, 0.05)
    figures.add("bytes_of_garbage", sent)
    figures.add("inputs_tried", len(chunks))
    figures.add("faults_injected", len(chunks))
    assert sent > 10_000, sent
    mark = len(dev.received())
    assert client.wait(lambda: error_count(diag_values(client.diagnostics, "driver")) > error_count(before), 5.0), \
        ("the garbage is not counted in /diagnostics", before, diag_values(client.diagnostics, "driver"))
    after = diag_values(client.diagnostics, "driver")
    figures.set("diagnostics_error_counters", {k: after.get(k) for k in ERROR_COUNTERS})
    assert client.process.proc.poll() is None, client.process.output()[-3000:]
    assert driver_answers(client, 5.0) and client.state() == "active"
    # Streaming goes on (after a reconnect if the driver chose to drop the link).
    target = (0.2, 0.35)
    assert stream_while(client, *target, lambda: any(max(abs(a - b) for a, b in zip(angles(dev, e), target)) < 0.01
                                                     for e in dev.received()[mark:][-3:]), 15.0), \
        (dev.received()[-3:], client.diag())
    profiles.publish(good_profile(400, duration=0.1))
    assert client.wait(lambda: results_for(results, 400), 15.0), client.process.output()[-3000:]
    assert results_for(results, 400)[0].status == "flown"
    result = audit(dev, marks=[], figures=figures)
    assert result.ok(), result
    figures.add("faults_survived", len(chunks))
