import math
import struct

import pytest
from hypothesis import given, settings, strategies as st

from rollflap_ros.hardware import riglink
from rollflap_ros.hardware.riglink import FrameReader, MsgType, Status
from tests.hardware.reference import crc16_bitwise


def test_setpoint_frame_by_hand():
    # docs/rig-protocol.md's worked example: A5 5A | v2 | type 02 | seq 0x0102 LE | len 12 | host time 0x12345678 us
    # | right 0.5 rad = 500000 urad = 0x0007A120 | left -0.25 rad = -250000 = 0xFFFC2F70 | CRC (bitwise reference).
    head_payload = bytes.fromhex("A5 5A 02 02 02 01 0C 78 56 34 12 20 A1 07 00 70 2F FC FF")
    assert crc16_bitwise(head_payload) == 0xB637
    expected = head_payload + bytes.fromhex("37 B6")
    frame = riglink.encode_frame(message=riglink.Setpoint(right=0.5, left=-0.25, host_time_us=0x12345678), seq=0x0102,
                                 version=2)
    assert frame == expected
    assert riglink.frame_size(MsgType.SETPOINT) == len(expected) == 21


def test_hello_layout_is_the_same_in_every_version():
    # The version handshake only works if either end can read the other's HELLO: version u8 first, then as in v1.
    payload = bytes.fromhex("01 01 F4 01 50 4C 46 52")  # a v1 device's HELLO: role 1, 500 Hz, id 0x52464C50
    assert riglink.Hello.unpack(payload) == riglink.Hello(version=1, role=riglink.Role.DEVICE, telemetry_rate_hz=500,
                                                          device_id=0x52464C50)


def test_host_time_is_microseconds_modulo_2_to_the_32():
    assert riglink.host_time_us(seconds=1.5) == 1_500_000
    assert riglink.host_time_us(seconds=2**32 * 1e-6 + 0.000003) == 3  # 4294.967299 s wraps to 3 us
    with pytest.raises(ValueError, match="host time"):
        riglink.host_time_us(seconds=math.nan)
    with pytest.raises(ValueError, match="uint32"):
        riglink.Setpoint(right=0.0, left=0.0, host_time_us=2**32).pack()


def test_every_message_round_trips():
    messages = [riglink.Hello(role=riglink.Role.DEVICE, telemetry_rate_hz=500, device_id=7),
                riglink.Setpoint(right=1.25, left=-0.000001, host_time_us=0xFFFFFFFF),
                riglink.Telemetry(timestamp_us=2**40 + 3, roll=-0.3, roll_rate=12.5, right=0.1, left=0.2,
                                  status=Status.ARMED | Status.WATCHDOG, setpoint_seq=65535),
                riglink.Heartbeat(), riglink.Estop(reason=3), riglink.Ack(acked_type=1, acked_seq=9),
                riglink.ErrorReply(code=riglink.ErrorCode.NOT_ARMED, ref_seq=4)]
    stream = b"".join(riglink.encode_frame(message=m, seq=i) for i, m in enumerate(messages))
    frames = FrameReader().feed(stream)
    assert [f.seq for f in frames] == list(range(len(messages)))
    assert [f.message() for f in frames] == messages
    assert all(f.version == riglink.PROTOCOL_VERSION for f in frames)


def test_encoding_refuses_nonfinite_and_oversized_angles():
    for bad in (math.nan, math.inf, 3000.0):
        with pytest.raises(ValueError, match="right"):
            riglink.Setpoint(right=bad, left=0.0).pack()


def test_decode_refuses_unknown_type_and_wrong_length():
    with pytest.raises(ValueError, match="unknown"):
        riglink.decode_message(message_type=0x7E, payload=b"")
    with pytest.raises(ValueError, match="SETPOINT"):
        riglink.decode_message(message_type=MsgType.SETPOINT, payload=b"\x00" * 7)
    with pytest.raises(ValueError, match="SETPOINT"):  # a v1 SETPOINT (no host time) does not decode as v2
        riglink.decode_message(message_type=MsgType.SETPOINT, payload=b"\x00" * 8)


def test_reader_counts_crc_framing_and_dropped_bytes():
    good = riglink.encode_frame(message=riglink.Setpoint(right=0.1, left=0.2), seq=5)
    corrupt = bytearray(good)
    corrupt[9] ^= 0x10
    oversized = bytes.fromhex("A5 5A 01 02 00 00 FF")
    reader = FrameReader()
    frames = reader.feed(b"junk" + bytes(corrupt) + oversized + good[:6])
    assert frames == []
    frames = reader.feed(good[6:])
    assert [f.seq for f in frames] == [5]
    assert reader.crc_errors == 1 and reader.framing_errors == 1
    assert reader.bytes_dropped == 4 + len(corrupt) + len(oversized)


frames_strategy = st.lists(st.tuples(st.integers(0, 0xFFFF), st.floats(-10, 10), st.floats(-10, 10)), min_size=1, max_size=6)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=80), frames_strategy, st.integers(1, 40), st.integers(0, 200))
def test_reader_fuzz_never_raises_and_recovers_following_frames(garbage, items, chunk, flip):
    tail = b"".join(riglink.encode_frame(message=riglink.Setpoint(right=r, left=l), seq=s) for s, r, l in items)
    stream = bytearray(garbage + tail + bytes(riglink.MAX_PAYLOAD + riglink.OVERHEAD))
    if garbage:
        stream[flip % len(garbage)] ^= 0xA5  # more near-sync noise
    reader = FrameReader()
    got = []
    for i in range(0, len(stream), chunk):
        got += reader.feed(bytes(stream[i:i + chunk]))
    assert [f.seq for f in got][-len(items):] == [s for s, _, _ in items]
    if len(got) == len(items):  # no frame was found in the garbage, so all of it was thrown away and counted
        assert reader.bytes_dropped >= len(garbage)


@settings(max_examples=100, deadline=None)
@given(frames_strategy, st.integers(0, 10_000), st.integers(0, 7))
def test_a_flipped_bit_is_caught_and_the_rest_survive(items, position, bit):
    frames = [riglink.encode_frame(message=riglink.Setpoint(right=r, left=l), seq=s) for s, r, l in items]
    victim = bytearray(frames[0])
    victim[position % len(victim)] ^= 1 << bit
    reader = FrameReader()
    got = reader.feed(bytes(victim) + b"".join(frames[1:]) + bytes(80))
    assert [f.seq for f in got] == [s for s, _, _ in items[1:]]
    assert reader.crc_errors + reader.framing_errors + reader.bytes_dropped > 0


def test_stroke_frame_by_hand():
    # docs/rig-protocol.md's v3 worked example: A5 5A | v3 | type 08 | seq 0x0010 | len 39 | stroke_id 7 | start
    # 0x0123456789 us | triangular | 100000 us | 1.2 rad, 0.9 rad in urad | peaks 500000 ppm | no return | CRC.
    head_payload = bytes.fromhex(
        "A5 5A 03 08 10 00 27 07 00 89 67 45 23 01 00 00 00 00 A0 86 01 00 80 4F 12 00 A0 BB 0D 00"
        " 20 A1 07 00 20 A1 07 00 00 00 00 00 00 00 00 00")
    expected = head_payload + struct.pack("<H", crc16_bitwise(head_payload))
    message = riglink.StrokeFrame(stroke_id=7, start_us=0x0123456789, profile="triangular", duration=0.1,
                                  sweep_right=1.2, sweep_left=0.9, peak_right=0.5, peak_left=0.5)
    assert riglink.encode_frame(message=message, seq=0x0010) == expected
    assert riglink.frame_size(MsgType.STROKE) == len(expected) == 48
    [frame] = riglink.FrameReader().feed(expected)
    assert frame.message() == message and not message.has_return


def test_stroke_event_round_trips_and_stroke_fields_out_of_range_are_refused_by_name():
    event = riglink.StrokeEvent(stroke_id=65535, kind=riglink.StrokeEventKind.ABORTED,
                                code=riglink.StrokeRefusal.HOST_STOP, device_time_us=2**64 - 1)
    assert riglink.decode_message(message_type=MsgType.STROKE_EVENT, payload=event.pack()) == event
    assert riglink.frame_size(MsgType.STROKE_EVENT) == 21
    # A refusal code this host does not know (a newer firmware's) is still an answer: kept as its number.
    newer = riglink.decode_message(message_type=MsgType.STROKE_EVENT, payload=bytes([3, 0, 4, 77]) + bytes(8))
    assert newer.kind is riglink.StrokeEventKind.REFUSED and newer.code == 77 and newer.stroke_id == 3
    stop = riglink.StrokeStop(stroke_id=513)
    assert riglink.decode_message(message_type=MsgType.STROKE_STOP, payload=stop.pack()) == stop
    assert riglink.frame_size(MsgType.STROKE_STOP) == 11
    good = dict(stroke_id=1, start_us=10, profile="smooth", duration=0.1, sweep_right=1.0, sweep_left=1.0,
                peak_right=0.5, peak_left=0.5, return_right=0.2, return_left=0.15)
    assert riglink.StrokeFrame.unpack(riglink.StrokeFrame(**good).pack()) == riglink.StrokeFrame(**good)
    for field, bad, words in (("profile", "square", "profile"), ("duration", math.nan, "stroke duration"),
                              ("duration", -0.1, "stroke duration"), ("sweep_right", math.inf, "sweep_right"),
                              ("peak_left", 1.5, "peak_left"), ("return_right", 1e9, "return_right"),
                              ("start_us", -1, "start_us")):
        with pytest.raises(ValueError, match=words):
            riglink.StrokeFrame(**{**good, field: bad}).pack()
    # A profile code the host does not know, or a kind/code outside the enums: a payload that does not decode.
    payload = bytearray(riglink.StrokeFrame(**good).pack())
    payload[10] = 9
    with pytest.raises(ValueError, match="bad STROKE payload"):
        riglink.decode_message(message_type=MsgType.STROKE, payload=bytes(payload))
    with pytest.raises(ValueError, match="bad STROKE_EVENT payload"):  # a kind outside the enum
        riglink.decode_message(message_type=MsgType.STROKE_EVENT, payload=bytes([1, 0, 99, 0]) + bytes(8))
