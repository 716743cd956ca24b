"""`rollflap record` over real DDS, read back with a second reader (mcap-ros2-support's own), and the reader.

The recorder runs as the installed ``rollflap`` command in a child process, stopped with SIGINT or SIGTERM as a user
or ``ros2 launch`` would. What it wrote is checked against what was published, message for message and field for
field, through ``mcap_ros2.reader.read_ros2_messages`` (which decodes with the schema text stored in the file) and
``mcap.reader`` for the file layout; :mod:`rollflap_ros.recording`'s own reader is checked against the same file.
"""
from __future__ import annotations

import array
import importlib
import io
import json
import math
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import yaml

from rollflap_ros.harness.node_process import package_prefix
from rollflap_ros.recording import (DEFAULT_TOPICS, PARAMETERS_PREFIX, RECORDING_METADATA, Recorder, TopicCounts,
                                    message_definition, offered_qos_yaml, parameter_text, read_messages,
                                    read_parameters)
from support import installed_executable, spin_until, wait_for_match

ROLLFLAP = str(package_prefix() / "bin" / "rollflap")
SEPARATOR = "=" * 80


def ros2_reader(path: Path):
    """mcap-ros2-support's high-level reader (its module warns that it is deprecated in favour of the factory)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages
    return list(read_ros2_messages(str(path)))


# ------------------------------------------------------------------------------------------- field comparison

def assert_same(published, decoded, where: str = "msg") -> None:
    """Every field of an rclpy message equals the same field of the mcap-ros2-support decoding (NaN equals NaN)."""
    if hasattr(published, "get_fields_and_field_types"):
        fields = list(published.get_fields_and_field_types())
        assert sorted(fields) == sorted(decoded.__slots__), where
        for name in fields:
            assert_same(getattr(published, name), getattr(decoded, name), f"{where}.{name}")
    elif isinstance(published, (list, tuple, array.array)) or type(published).__name__ == "ndarray":
        published, decoded = list(published), list(decoded)
        assert len(published) == len(decoded), where
        for i, (a, b) in enumerate(zip(published, decoded)):
            assert_same(a, b, f"{where}[{i}]")
    elif isinstance(published, bytes) and len(published) == 1:
        assert decoded == published[0], where  # an rclpy `byte` is bytes of one; the CDR decoder gives the number
    elif isinstance(published, float):
        assert (math.isnan(published) and math.isnan(decoded)) or published == decoded, f"{where}: {decoded}"
    else:
        assert published == decoded, f"{where}: {published!r} != {decoded!r}"


# ------------------------------------------------------------------------------------------- known messages

_DOUBLES = (0.0, -1.5, math.nan, 1e-300, math.inf, -math.inf, 0.1, 3.141592653589793)
_STRINGS = ("", "sim", "out of reach: requested 80.0°, reachable [-63.8, 63.8]°", "x" * 300)


def filled(msg_class, seed: int, *, sequence_length: int = 3):
    """A message of ``msg_class`` with every field set from ``seed``: NaN and infinities among the doubles, empty,
    long and non-ASCII strings, extreme integers, nested messages and sequences (recursively)."""
    msg = msg_class()
    for k, (name, kind) in enumerate(msg_class.get_fields_and_field_types().items()):
        setattr(msg, name, _value(kind, seed + 7 * k, msg_class, name, sequence_length))
    return msg


def _value(kind: str, seed: int, owner, name: str, sequence_length: int):
    if kind.startswith("sequence<"):
        inner = kind[len("sequence<"):-1].split(",")[0]
        return [_value(inner, seed + i, owner, name, sequence_length) for i in range(sequence_length)]
    if kind in ("double", "float"):
        value = _DOUBLES[seed % len(_DOUBLES)]
        # float32 fields get values a float32 holds exactly, so that equality is exact.
        return value if kind == "double" or not math.isfinite(value) else float(int(value * 4)) / 4
    if kind == "string":
        return _STRINGS[seed % len(_STRINGS)]
    if kind == "boolean":
        return bool(seed % 2)
    if kind == "octet":
        return bytes([seed % 4])
    bounds = {"uint8": (0, 255), "int8": (-128, 127), "uint16": (0, 65535), "int16": (-32768, 32767),
              "uint32": (0, 2**32 - 1), "int32": (-2**31, 2**31 - 1), "uint64": (0, 2**64 - 1),
              "int64": (-2**63, 2**63 - 1)}
    if kind in bounds:
        low, high = bounds[kind]
        if owner.__name__ in ("Time", "Duration") and name == "nanosec":
            return seed * 1_000_003 % 1_000_000_000
        return (low, high, low + 1 + seed % 1000, max(low, 0) + seed)[seed % 4]
    if "/" in kind:
        package, type_name = kind.split("/")
        return filled(getattr(importlib.import_module(f"{package}.msg"), type_name), seed,
                      sequence_length=sequence_length)
    raise AssertionError(f"test filler has no value for {kind}")


def default_messages():
    """Known messages for each default topic: {name as in DEFAULT_TOPICS: [messages]}."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from rollflap_ros.msg import DownstrokeProfile, RollCommand, RollState, StrokeResult

    profiles = [filled(DownstrokeProfile, i) for i in range(4)]
    for i, profile in enumerate(profiles):  # a realistic trajectory: 51 points of both wings
        profile.trajectory.points = [filled(profile.trajectory.points[0].__class__, 100 * i + k) for k in range(51)]
    return {
        "roll_command": [filled(RollCommand, i) for i in range(20)],
        "downstroke_profile": profiles,
        "roll_state": [filled(RollState, i) for i in range(300)],
        "joint_states": [filled(JointState, i) for i in range(300)],
        "stroke_result": [filled(StrokeResult, i) for i in range(6)],
        "wing_commands": [filled(JointState, 1000 + i) for i in range(10)],
        "/diagnostics": [filled(DiagnosticArray, i) for i in range(3)],
    }


# ------------------------------------------------------------------------------------------- helpers

def wait_for_output(process, text: str, *, timeout: float = 60.0) -> str:
    """Wait until the child process has printed ``text``; return its output (fail if it exits or times out)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        output = process.output()
        if text in output:
            return output
        assert process.proc.poll() is None, f"exited with {process.proc.returncode}:\n{output}"
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} within {timeout} s:\n{process.output()}")


def start_recorder(start_process, out: Path, *args: str):
    process = start_process([ROLLFLAP, "record", "--out", str(out), *args], name="record")
    wait_for_output(process, "recording ")
    return process


def finish(process, sig: int = signal.SIGINT, *, timeout: float = 30.0) -> str:
    """Signal the recorder, wait for it to exit 0, return its output."""
    process.proc.send_signal(sig)
    assert process.proc.wait(timeout=timeout) == 0, process.output()
    output = process.output()
    assert "Traceback" not in output, output
    return output


def layout(path: Path):
    """The file's header, summary and metadata records, read by the mcap library."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        reader = make_reader(stream)
        header, summary = reader.get_header(), reader.get_summary()
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    assert summary is not None, "no summary section: the file was not finished"
    return header, summary, metadata


def summary_count(output: str) -> tuple[int, int]:
    match = re.search(r"recorded (\d+) messages on (\d+) topics in [\d.]+ s to ", output)
    assert match, output
    return int(match.group(1)), int(match.group(2))


# ------------------------------------------------------------------------------------------- no DDS

def test_schema_text_is_rosbag2s_concatenation_and_decodes_nested_types():
    """DownstrokeProfile -> JointTrajectory -> JointTrajectoryPoint -> Duration, Header -> Time: each definition
    once, in rosbag2's order (sorted dependencies, depth first), each section the installed .msg text; and
    mcap-ros2-support decodes a message serialized by rclpy with it, nested fields and int32 Time included."""
    from builtin_interfaces.msg import Duration
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectoryPoint

    from rollflap_ros.msg import DownstrokeProfile

    text = message_definition("rollflap_ros/msg/DownstrokeProfile")
    sections = text.split("\n" + SEPARATOR + "\n")
    names = [section.split("\n", 1)[0] for section in sections[1:]]
    assert names == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time", "MSG: trajectory_msgs/JointTrajectory",
                     "MSG: trajectory_msgs/JointTrajectoryPoint", "MSG: builtin_interfaces/Duration"]
    share = package_prefix() / "share"
    assert sections[0] == (share / "rollflap_ros" / "msg" / "DownstrokeProfile.msg").read_text()
    for name, section in zip(names, sections[1:]):
        package, type_name = name.removeprefix("MSG: ").split("/")
        assert section.split("\n", 1)[1] == (share / package / "msg" / f"{type_name}.msg").read_text()

    msg = filled(DownstrokeProfile, 3)
    msg.header.stamp.sec = -5  # int32 in builtin_interfaces/Time: the file's definition, not a built-in guess
    msg.trajectory.points = [JointTrajectoryPoint(positions=[0.1 * k, -0.2 * k], velocities=[1.0, 2.0],
                                                  time_from_start=Duration(sec=k, nanosec=2_000_000 * k))
                             for k in range(51)]
    buffer = io.BytesIO()
    writer = Writer(buffer)
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema(name="rollflap_ros/msg/DownstrokeProfile", encoding="ros2msg",
                                    data=text.encode())
    channel = writer.register_channel(topic="/downstroke_profile", message_encoding="cdr", schema_id=schema)
    writer.add_message(channel_id=channel, log_time=1, publish_time=1, data=serialize_message(msg))
    writer.finish()
    buffer.seek(0)
    (_, _, _, decoded), = make_reader(buffer, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
    assert_same(msg, decoded)
    assert decoded.header.stamp.sec == -5
    assert decoded.trajectory.points[50].time_from_start.nanosec == 100_000_000


def test_every_default_type_has_a_definition_and_a_missing_one_is_a_clear_error():
    for spec in DEFAULT_TOPICS:
        assert message_definition(spec.type_name).strip()
    with pytest.raises(LookupError, match="no installed definition"):
        message_definition("rollflap_ros/msg/NoSuchType")


def test_offered_qos_yaml_is_rosbag2s_integer_form():
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL, deadline=Duration(seconds=1.5))
    (first, second) = yaml.safe_load(offered_qos_yaml([reliable, qos_profile_sensor_data]))
    assert list(first) == ["history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
                           "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
    assert (first["history"], first["depth"], first["reliability"], first["durability"]) == (1, 1000, 1, 1)
    assert first["deadline"] == {"sec": 1, "nsec": 500_000_000}
    assert (second["reliability"], second["depth"]) == (2, 5)
    assert offered_qos_yaml([]) == ""


def test_parameter_text():
    assert [parameter_text(v) for v in (True, False, 3, 0.1, "triangular", "", None)] == \
        ["true", "false", "3", "0.1", "triangular", "", ""]
    assert float(parameter_text(math.radians(160.0))) == math.radians(160.0)  # every bit of the double
    assert parameter_text([1.0, 2.5]) == "[1.0, 2.5]"
    assert parameter_text(["a", "b"]) == '["a", "b"]'
    assert float(parameter_text(math.nan)) != float(parameter_text(math.nan))  # nan reads back as nan


def test_gaps_are_counted_per_publisher_or_per_topic_where_rclpy_gives_no_publisher_gid(tmp_path):
    # rclpy 9 (Kilted) gives each message's publisher_gid, rclpy 7 (Jazzy) does not (issue 24.10): without it the
    # sequence numbers are counted per topic, and not once a topic shows a second publisher.
    recorder = Recorder(out=tmp_path / "r.mcap", topics=["a", "b", "c"])
    recorder._slots = [TopicCounts(topic=t, type_name="std_msgs/msg/Empty") for t in ("/a", "/b", "/c")]
    recorder._publisher_seq, recorder._without_gid, recorder._several_publishers = {}, False, set()

    def gid(n: int) -> dict:
        return {"data": bytes([n]) * 16}

    for sequence, publisher in [(1, 1), (5, 2), (2, 1), (6, 2), (4, 1), (7, 2)]:  # two publishers, interleaved
        recorder._count_gap(0, {"publisher_gid": gid(publisher)}, sequence)
    assert recorder._slots[0].missed == 1 and not recorder._without_gid  # publisher 1 skipped 3
    for sequence in (10, 11, 13, 14, None):
        recorder._count_gap(1, {}, sequence)
    assert recorder._slots[1].missed == 1 and recorder._without_gid
    for sequence in (20, 21, 1, 2, 25, 3):  # a second publisher's numbers: not past the last
        recorder._count_gap(2, {}, sequence)
    assert recorder._slots[2].missed == 0 and recorder._several_publishers == {2}
    metadata = recorder._recording_metadata()
    assert [p["received"] for p in json.loads(metadata["publishers:/a"])] == [3, 3]
    assert json.loads(metadata["publishers:/b"]) == [{"gid": "", "first": 10, "last": 14, "received": 4}]
    (shared,) = json.loads(metadata["publishers:/c"])
    assert shared["several_publishers"] is True and metadata["missed:/c"] == "0"


def test_the_reader_imports_without_rclpy():
    code = ("import sys, rollflap_ros.recording as r; "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'; print(r.read_messages.__name__)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr


# ------------------------------------------------------------------------------------------- over DDS

@pytest.mark.ros
def test_every_message_on_every_default_topic_is_recorded_field_for_field(ros_context, start_process, tmp_path):
    """A test publisher sends known messages on every default topic of a namespace; the recorder, stopped with
    Ctrl-C, holds each of them, in order, every field equal, with the layout of `ros2 bag record -s mcap`."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from rollflap_ros.messages import RELIABLE_QOS

    namespace = "/rec_all"
    out = tmp_path / "all.mcap"
    recorder = start_recorder(start_process, out, "--namespace", namespace)

    node = rclpy.create_node("recording_test_publisher", namespace=namespace, context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    expected = default_messages()
    types = {spec.name: spec for spec in DEFAULT_TOPICS}
    qos = {spec.name: RELIABLE_QOS if spec.reliable else qos_profile_sensor_data for spec in DEFAULT_TOPICS}
    qos["wing_commands"] = qos["/diagnostics"] = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    publishers = {name: node.create_publisher(type(messages[0]), name, qos[name])
                  for name, messages in expected.items()}
    assert wait_for_match(node, *publishers.values(), timeout=30.0), recorder.output()
    # Best-effort messages sent before the recorder's reader has matched our writer are lost by design (the writer
    # may see the reader first): warm up with messages marked as such until both sides have surely matched.
    best_effort = [name for name in expected if not types[name].reliable]
    warmups = {"roll_state": "warm-up", "joint_states": ["warm-up"]}
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:
        for name in best_effort:
            warm = type(expected[name][0])()
            setattr(warm, "source" if name == "roll_state" else "name", warmups[name])
            publishers[name].publish(warm)
        time.sleep(0.02)
    for index in range(max(len(m) for m in expected.values())):
        for name, messages in expected.items():
            if index < len(messages):
                publishers[name].publish(messages[index])
        time.sleep(0.002)  # about the sim's 500 Hz
    for name in expected:
        if types[name].reliable:
            assert publishers[name].wait_for_all_acked(Duration(seconds=10)), name
    time.sleep(0.5)  # the last best-effort samples are on their way
    output = finish(recorder, signal.SIGINT)

    header, summary, metadata = layout(out)
    assert header.profile == "ros2"
    full = {name: name if name.startswith("/") else f"{namespace}/{name}" for name in expected}
    channels = {channel.topic: channel for channel in summary.channels.values()}
    assert set(channels) == set(full.values())
    for name, topic in full.items():
        channel = channels[topic]
        schema = summary.schemas[channel.schema_id]
        assert (channel.message_encoding, schema.encoding, schema.name) == ("cdr", "ros2msg", types[name].type_name)
        assert schema.data.decode() == message_definition(types[name].type_name)
        offered = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert [p["reliability"] for p in offered] == [1 if types[name].reliable else 2], topic
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")

    recorded: dict[str, list] = {topic: [] for topic in full.values()}
    for item in ros2_reader(out):
        recorded[item.channel.topic].append(item)
    for name, messages in expected.items():
        items = recorded[full[name]]
        if name in warmups:
            items = [m for m in items if getattr(m.ros_msg, "source" if name == "roll_state" else "name")
                     != warmups[name]]
        assert len(items) == len(messages), (name, len(items), len(messages))
        for published, item in zip(messages, items):
            assert_same(published, item.ros_msg, name)
            assert 0 < item.publish_time_ns <= item.log_time_ns
        sequences = [m.sequence_count for m in items]
        assert sequences == list(range(sequences[0], sequences[0] + len(items))), name  # the publisher's counter

    record = metadata[RECORDING_METADATA]
    assert record["stop_reason"] == "SIGINT" and record["namespace"] == namespace
    for topic, items in recorded.items():
        assert record[f"received:{topic}"] == record[f"written:{topic}"] == str(len(items)), topic
        assert record[f"missed:{topic}"] == "0", topic
        (publisher,) = json.loads(record[f"publishers:{topic}"])  # ours: its DDS sequence numbers, none skipped
        assert publisher["received"] == publisher["last"] - publisher["first"] + 1 == len(items), topic
    assert "rosbag2" in metadata and not [name for name in metadata if name.startswith(PARAMETERS_PREFIX)]
    assert summary_count(output) == (sum(len(i) for i in recorded.values()), len(recorded))

    # The package's own reader sees the same messages (any topic; here the profiles, nested types included).
    ours = list(read_messages(out, topics=f"{namespace}/downstroke_profile"))
    assert [m.type_name for m in ours] == ["rollflap_ros/msg/DownstrokeProfile"] * 4
    for published, message in zip(expected["downstroke_profile"], ours):
        assert_same(published, message.msg)
    assert len(list(read_messages([tmp_path]))) == sum(len(i) for i in recorded.values())
    assert read_parameters(out) == {}
    node.destroy_node()


@pytest.mark.ros
def test_a_flown_command_and_the_nodes_parameters_are_recorded_and_sigterm_leaves_a_valid_file(
        ros_context, start_process, tmp_path):
    """planner_node + sim_node fly a command while recording; the recorder, stopped with SIGTERM, holds the
    command, its profile and result as the commander received them, every /roll_state without a gap in the sim's
    sequence numbers, and both nodes' parameters."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data

    from rollflap_ros.messages import RELIABLE_QOS
    from rollflap_ros.msg import DownstrokeProfile, RollCommand, RollState, StrokeResult
    from support import Collector

    overrides = ["-p", "c_star:=1.5", "-p", "i_star:=0.05", "-p", "stroke_duration:=0.08", "-p", "profile:=smooth"]
    start_process([installed_executable("planner_node"), "--ros-args", *overrides], name="planner")
    start_process([installed_executable("sim_node"), "--ros-args", *overrides, "-p", "noise_seed:=7"], name="sim")
    out = tmp_path / "flown.mcap"
    recorder = start_recorder(start_process, out)
    wait_for_output(recorder, "stored the parameters of /planner")
    wait_for_output(recorder, "stored the parameters of /sim")

    node = rclpy.create_node("recording_test_commander", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    profiles, results, states = Collector(), Collector(), Collector()
    node.create_subscription(DownstrokeProfile, "/downstroke_profile", profiles, RELIABLE_QOS)
    node.create_subscription(StrokeResult, "/stroke_result", results, RELIABLE_QOS)
    node.create_subscription(RollState, "/roll_state", states, qos_profile_sensor_data)
    commands = node.create_publisher(RollCommand, "/roll_command", RELIABLE_QOS)
    assert wait_for_match(node, commands, count=2, subscriber="/planner", timeout=30.0)  # planner + recorder
    assert spin_until(node, lambda: len(states) > 0 and node.count_publishers("/stroke_result") >= 1, timeout=30.0,
                      executor=executor)
    assert spin_until(node, lambda: node.count_subscribers("/downstroke_profile") >= 3, timeout=30.0,
                      executor=executor)  # the sim's, the recorder's and this node's readers are in the graph
    # The planner's profile writer must have matched the sim's reader, which this test cannot see: on a loaded machine
    # a first profile can go out before it has and is never flown. Each command is answered and recorded either way;
    # the first one flown (within 8 s) is the one checked below.
    flown_id = None
    for command_id in (4242, 4243, 4244):
        command = RollCommand(id=command_id, roll_angle=math.radians(25.0), stroke_duration=0.0)
        command.header.stamp = node.get_clock().now().to_msg()
        commands.publish(command)
        if spin_until(node, lambda: any(r.command_id == command_id for r in results.messages), timeout=8.0,
                      executor=executor):
            flown_id = command_id
            break
    assert flown_id is not None, recorder.output()
    spin_until(node, lambda: False, timeout=0.5, executor=executor)
    output = finish(recorder, signal.SIGTERM)
    node.destroy_node()
    (answer,) = [m for m in profiles.messages if m.command_id == flown_id]
    (flown,) = [m for m in results.messages if m.command_id == flown_id]

    _, summary, metadata = layout(out)
    assert metadata[RECORDING_METADATA]["stop_reason"] == "SIGTERM"
    parameters = read_parameters(out)
    assert {"planner", "sim"} <= set(parameters)
    assert parameters["planner"]["c_star"] == "1.5" and parameters["planner"]["profile"] == "smooth"
    assert parameters["planner"]["stroke_duration"] == "0.08"
    assert parameters["sim"]["i_star"] == "0.05" and parameters["sim"]["noise_seed"] == "7"
    assert parameters["sim"]["time_mode"] == "realtime" and parameters["sim"]["use_sim_time"] == "false"

    by_topic: dict[str, list] = {}
    for item in ros2_reader(out):
        by_topic.setdefault(item.channel.topic, []).append(item)
    (recorded_command,) = [m.ros_msg for m in by_topic["/roll_command"] if m.ros_msg.id == flown_id]
    assert_same(command, recorded_command)
    (profile,) = [m.ros_msg for m in by_topic["/downstroke_profile"] if m.ros_msg.command_id == flown_id]
    assert_same(answer, profile)
    assert profile.feasible and len(profile.trajectory.points) > 10
    (result,) = [m.ros_msg for m in by_topic["/stroke_result"] if m.ros_msg.command_id == flown_id]
    assert_same(flown, result)
    for topic in ("/roll_state", "/joint_states"):
        sequences = [m.sequence_count for m in by_topic[topic]]
        assert len(sequences) > 100, topic
        assert sequences == list(range(sequences[0], sequences[0] + len(sequences))), f"{topic}: a message lost"
        assert metadata[RECORDING_METADATA][f"missed:{topic}"] == "0"
    assert {m.ros_msg.source for m in by_topic["/roll_state"]} == {"sim"}
    assert by_topic["/diagnostics"], "the sim's 1 Hz diagnostics"
    assert summary.statistics.message_count == summary_count(output)[0]


@pytest.mark.ros
def test_duration_ends_it_and_an_existing_file_is_refused(tmp_path):
    out = tmp_path / "empty.mcap"
    args = [ROLLFLAP, "record", "--out", str(out), "--namespace", "/rec_empty", "--topics", "roll_state",
            "stroke_result", "--duration", "1"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert summary_count(done.stdout) == (0, 0) and f" s to {out}" in done.stdout
    _, summary, metadata = layout(out)
    assert sorted(c.topic for c in summary.channels.values()) == ["/rec_empty/roll_state", "/rec_empty/stroke_result"]
    assert metadata[RECORDING_METADATA]["stop_reason"] == "duration"

    again = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "exists" in again.stderr
    bad = subprocess.run([ROLLFLAP, "record", "--out", str(tmp_path / "x.mcap"), "--duration", "0"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--duration" in bad.stderr


@pytest.mark.ros
def test_a_topic_of_another_package_is_recorded_once_it_appears(ros_context, start_process, tmp_path):
    import rclpy
    from rclpy.duration import Duration
    from std_msgs.msg import String

    out = tmp_path / "chatter.mcap"
    recorder = start_recorder(start_process, out, "--topics", "/rec_chatter", "roll_state")
    node = rclpy.create_node("recording_test_chatter", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    publisher = node.create_publisher(String, "/rec_chatter", 10)
    wait_for_output(recorder, "recording /rec_chatter (std_msgs/msg/String) from now on")
    assert wait_for_match(node, publisher, timeout=20.0)
    sent = [String(data=f"hello {i} °") for i in range(10)]
    for msg in sent:
        publisher.publish(msg)
    assert publisher.wait_for_all_acked(Duration(seconds=10))
    finish(recorder)
    node.destroy_node()

    items = [m for m in ros2_reader(out) if m.channel.topic == "/rec_chatter"]
    assert [m.ros_msg.data for m in items] == [m.data for m in sent]
    assert (items[0].schema.name, items[0].schema.encoding) == ("std_msgs/msg/String", "ros2msg")


@pytest.mark.ros
def test_a_killed_recorder_leaves_what_it_flushed_readable(ros_context, start_process, tmp_path):
    """SIGKILL gives no chance to finish the file; what was flushed (at least every second) still reads back."""
    import rclpy
    from rclpy.duration import Duration
    from std_msgs.msg import String

    out = tmp_path / "killed.mcap"
    recorder = start_recorder(start_process, out, "--topics", "/rec_killed")
    node = rclpy.create_node("recording_test_killed", context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    publisher = node.create_publisher(String, "/rec_killed", 10)
    wait_for_output(recorder, "recording /rec_killed (std_msgs/msg/String) from now on")
    assert wait_for_match(node, publisher, timeout=20.0)
    for i in range(20):
        publisher.publish(String(data=f"before the kill {i}"))
    assert publisher.wait_for_all_acked(Duration(seconds=10))
    time.sleep(3.0)  # > the recorder's 1 s flush interval
    recorder.proc.kill()
    recorder.proc.wait(timeout=10)
    node.destroy_node()
    with pytest.warns(UserWarning, match="not finished"):
        items = list(read_messages(out))
    assert [m.msg.data for m in items] == [f"before the kill {i}" for i in range(20)]


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_record_never_writes_through_a_link_and_says_so_before_any_dds(tmp_path, capsys, overwrite):
    from rollflap_ros.cli import main

    target = tmp_path / "created-through-the-link.mcap"
    (tmp_path / "dangling.mcap").symlink_to(target)
    assert main(["record", "--out", str(tmp_path / "dangling.mcap"), "--duration", "1", *overwrite]) == 2
    assert "is a symbolic link; refusing to write through or replace it" in capsys.readouterr().err
    assert not target.exists()
