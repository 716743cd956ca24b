"""Recording runs to MCAP, without rosbag2, and reading recordings back (ours or any ``ros2 bag record -s mcap``).

The file layout is the one rosbag2's MCAP storage plugin writes, so a recording opens in Foxglove, PlotJuggler,
``ros2 bag info`` / ``ros2 bag play`` on a distro and with the ``mcap`` / ``mcap-ros2-support`` readers:

* header profile ``ros2``; one schema per message type, named ``pkg/msg/Type``, encoding ``ros2msg``, holding the
  type's ``.msg`` text followed by every type it uses, recursively, each after a line of 80 ``=`` and
  ``MSG: pkg/Type`` (rosbag2's ``LocalMessageDefinitionSource`` order: the dependencies of each definition sorted
  by name, depth first, each type once);
* one channel per topic, message encoding ``cdr``, with the metadata ``offered_qos_profiles`` (the QoS the topic's
  publishers offered, rosbag2's YAML) and ``topic_type_hash`` (``RIHS01_...``);
* messages exactly as received (serialized CDR, never decoded and re-encoded); ``log_time`` is the time the message
  was received, ``publish_time`` the publisher's DDS source timestamp (both ns since the Unix epoch, system clock),
  ``sequence`` the publisher's DDS sequence number (mod 2^32; a gap in it is a message this recorder never got);
* a metadata record ``rosbag2`` (``ROS_DISTRO``), one ``rollflap_ros/parameters/<node>`` per rollflap node of the
  namespace (every parameter of the node, values as text, see :func:`parameter_text`) and, last,
  ``rollflap_ros/recording`` (start and end time, why it stopped, counts per topic).

The reader half (:func:`read_messages`, :func:`read_parameters`) needs only ``mcap`` and ``mcap-ros2-support``: it
imports no rclpy and never initialises ROS. The recorder half (:class:`Recorder`) imports rclpy when it is built.
"""
from __future__ import annotations

import heapq
import importlib
import json
import math
import os
import queue
import re
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from rollflap_ros.base import checks
from rollflap_ros.files import FileRefused
from rollflap_ros.files.mcap_bounds import open_mcap
from rollflap_ros.files.writing import create_file

__all__ = [
    "DEFAULT_TOPICS", "PARAMETERS_PREFIX", "RECORDING_METADATA", "ROLLFLAP_NODES", "RecordedMessage", "Recorder",
    "RecordingSummary", "TopicSpec", "mcap_files", "message_definition", "offered_qos_yaml", "parameter_text",
    "read_messages", "read_parameters",
]

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
PARAMETERS_PREFIX = "rollflap_ros/parameters/"
RECORDING_METADATA = "rollflap_ros/recording"
# The nodes of this package whose parameters a recording keeps (by node name, within the recorded namespace).
ROLLFLAP_NODES: tuple[str, ...] = ("planner", "sim", "driver", "roll_controller")
# rosbag2's separator between the definitions of a ros2msg schema.
_DEFINITION_SEPARATOR = "=" * 80 + "\n"


@dataclass(frozen=True)
class TopicSpec:
    """A topic the recorder knows in advance.

    Attributes
    ----------
    name
        Relative to the recorder's namespace (``roll_state``) or absolute (``/diagnostics``).
    type_name
        ``pkg/msg/Type``.
    reliable
        Subscribe reliable (what the package's publishers of commands, profiles and results offer) or best effort
        (sensor data: a reliable reader would not match the sim's and the driver's best-effort writers).
    keep_all
        Reliable KEEP_ALL, as the planner reads commands and as consumers that must see every answer read its
        profiles (``rollflap_ros.messages.COMMAND_QOS``, ``ANSWER_QOS``): a full reader makes the writer wait
        instead of overwriting. Otherwise KEEP_LAST with a depth of 1000.
    """

    name: str
    type_name: str
    reliable: bool
    keep_all: bool = False


# Every topic of the package, read with QoS that matches the nodes' writers: commands and profiles reliable KEEP_ALL
# (the planner's COMMAND_QOS / ANSWER_QOS), results reliable (RELIABLE_QOS), the state streams best effort (the
# sim's and the driver's sensor-data writers), /wing_commands and /diagnostics reliable (their depth-10 writers).
DEFAULT_TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec("roll_command", "rollflap_ros/msg/RollCommand", reliable=True, keep_all=True),
    TopicSpec("downstroke_profile", "rollflap_ros/msg/DownstrokeProfile", reliable=True, keep_all=True),
    TopicSpec("roll_state", "rollflap_ros/msg/RollState", reliable=False),
    TopicSpec("joint_states", "sensor_msgs/msg/JointState", reliable=False),
    TopicSpec("stroke_result", "rollflap_ros/msg/StrokeResult", reliable=True),
    TopicSpec("wing_commands", "sensor_msgs/msg/JointState", reliable=True),
    TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", reliable=True),
)

# History depth of every recorder subscription: 2 s of the 500 Hz state streams. A late executor then finds the
# messages waiting in the DDS reader instead of overwritten (sensor-data QoS keeps only 5).
_RECORDER_DEPTH = 1000
# How often the graph is looked at for rollflap nodes (parameters) and for topics of unknown type [s].
_GRAPH_POLL = 0.25
# Longest wait at stop for parameter look-ups already under way [s].
_PARAMETER_GRACE = 2.0
# A parameter request with no answer after this long [s] is sent again, at most _PARAMETER_TRIES times in all: a new
# client's service_is_ready() sees only the request side, and a reply the server sends before its reply writer has
# matched our reader is lost (a campaign in a CI run got no planner parameters in its 5 s and predicted with the
# defaults).
_PARAMETER_RETRY, _PARAMETER_TRIES = 1.0, 5
# Longest the final drain of already-received messages may take at stop [s].
_DRAIN_LIMIT = 0.5


# ------------------------------------------------------------------------------------------ message definitions

def _share_dir(package: str, *, prefixes: Sequence[Path] | None) -> Path | None:
    """``<prefix>/share/<package>``, found as rosbag2 finds it (ament index), else under ``sys.prefix`` (the venv)."""
    if prefixes is None:
        try:
            from ament_index_python.packages import get_package_share_directory

            return Path(get_package_share_directory(package))
        except (ImportError, LookupError, OSError, ValueError):
            pass  # no AMENT_PREFIX_PATH (the venv's Python run directly), or the package is not in the index
        prefixes = [Path(sys.prefix)]
    for prefix in prefixes:
        candidate = Path(prefix) / "share" / package
        if candidate.is_dir():
            return candidate
    return None


def _definition_file(type_name: str, *, prefixes: Sequence[Path] | None) -> tuple[str, Path]:
    """The package of ``pkg/Type`` or ``pkg/msg/Type`` and its installed ``.msg`` file (LookupError if none)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        package, kind, name = parts[0], "msg", parts[1]
    elif len(parts) == 3:
        package, kind, name = parts
    else:
        raise LookupError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")
    share = _share_dir(package, prefixes=prefixes)
    path = share / kind / f"{name}.msg" if share is not None else None
    if path is None or not path.is_file():
        raise LookupError(f"no installed definition of {type_name} (looked for share/{package}/{kind}/{name}.msg)")
    return package, path


# The field types of a .msg text: rosbag2's regular expression, so that the same dependencies are found.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
                         "uint32", "int64", "uint64", "string", "wstring"})


def _dependencies(text: str, package: str) -> list[str]:
    """The message types a ``.msg`` text uses, as ``pkg/Type``, sorted (rosbag2 keeps them in a std::set)."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        name = match.group(1)
        if name in _PRIMITIVES:
            continue
        found.add(name if "/" in name else f"{package}/{name}")
    return sorted(found)


def message_definition(type_name: str, *, prefixes: Sequence[Path] | None = None) -> str:
    """The ``ros2msg`` schema text of a message type, as ``ros2 bag record`` stores it in an MCAP schema.

    The type's installed ``.msg`` text, then each type it uses (recursively, each once) after a separator line of 80
    ``=`` and a line ``MSG: pkg/Type``: the order and format of rosbag2's ``LocalMessageDefinitionSource``, which
    Foxglove, PlotJuggler and mcap-ros2-support parse.

    Parameters
    ----------
    type_name
        ``pkg/msg/Type`` (or ``pkg/Type``).
    prefixes
        Install prefixes to look in (``<prefix>/share/<pkg>/msg/<Type>.msg``); by default the ament index
        (``AMENT_PREFIX_PATH``), else ``sys.prefix``.

    Returns
    -------
    str
        The concatenated definitions.

    Raises
    ------
    LookupError
        A definition (of the type or of one it uses) is not installed.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise LookupError(f"message definitions nested too deep resolving {type_name}")
        package, path = _definition_file(name, prefixes=prefixes)
        text = path.read_text(encoding="utf-8")
        result = text
        for dependency in _dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                result += "\n" + _DEFINITION_SEPARATOR + f"MSG: {dependency}\n" + append(dependency, depth - 1)
        return result

    return append(type_name, 50)


def _type_hash_from_share(type_name: str, *, prefixes: Sequence[Path] | None = None) -> str:
    """The ``RIHS01_...`` hash rosidl installed next to the ``.msg`` file (``<Type>.json``), or "" if none."""
    try:
        _, path = _definition_file(type_name, prefixes=prefixes)
        hashes = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))["type_hashes"]
    except (LookupError, OSError, ValueError, KeyError):
        return ""
    full = type_name if type_name.count("/") == 2 else type_name.replace("/", "/msg/", 1)
    return next((h["hash_string"] for h in hashes if h.get("type_name") == full), "")


# ------------------------------------------------------------------------------------------- QoS and parameters

def _duration_node(nanoseconds: int) -> dict[str, int]:
    # rmw's "infinite" is INT64_MAX ns, which rosbag2 writes as {sec: 9223372036, nsec: 854775807}.
    nanoseconds = max(0, int(nanoseconds))
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def offered_qos_yaml(profiles: Iterable[Any]) -> str:
    """rosbag2's ``offered_qos_profiles`` channel metadata: a YAML list of QoS profiles, policies as integers.

    The integer form (rosbag2 metadata version 8) is the one every distro reads: Humble reads only integers, Jazzy
    and later detect the form per profile (and assume version 8 for an MCAP file without serialized metadata).

    Parameters
    ----------
    profiles
        rclpy ``QoSProfile`` objects (e.g. ``TopicEndpointInfo.qos_profile`` of the topic's publishers).

    Returns
    -------
    str
        The YAML text; "" for no profile (what rosbag2 reads as "none offered").
    """
    import yaml

    nodes = []
    for qos in profiles:
        nodes.append({
            "history": int(qos.history), "depth": int(qos.depth), "reliability": int(qos.reliability),
            "durability": int(qos.durability), "deadline": _duration_node(qos.deadline.nanoseconds),
            "lifespan": _duration_node(qos.lifespan.nanoseconds), "liveliness": int(qos.liveliness),
            "liveliness_lease_duration": _duration_node(qos.liveliness_lease_duration.nanoseconds),
            "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
        })
    return yaml.safe_dump(nodes, sort_keys=False, default_flow_style=False) if nodes else ""


def parameter_text(value: Any) -> str:
    """A parameter value as stored in the recording: the text ``-p name:=value`` would take for it.

    Parameters
    ----------
    value
        The Python value (``rclpy.parameter.parameter_value_to_python``): bool, int, float, str, a list of those,
        or None (not set).

    Returns
    -------
    str
        ``true``/``false``; integers in decimal; floats in the shortest text that reads back to the same double
        (``repr``: ``0.1``, ``nan``, ``inf``); strings as they are; arrays as JSON (``[1.0, 2.0]``, ``["a", "b"]``);
        "" when not set. ``float(text)`` and ``yaml.safe_load(text)`` give numbers and booleans back.
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return json.dumps([v if not isinstance(v, float) or math.isfinite(v) else repr(v) for v in value])
    return str(value)


# ----------------------------------------------------------------------------------------------------- reader

@dataclass(frozen=True)
class RecordedMessage:
    """One message read back from an MCAP recording.

    Attributes
    ----------
    topic
        The full topic name, e.g. ``/roll_state``.
    type_name
        The schema name, ``pkg/msg/Type``.
    log_time_ns
        When the recorder received it [ns since the Unix epoch].
    publish_time_ns
        When it was published (the DDS source timestamp for our recordings and rosbag2's since Jazzy; the receive
        time in older bags) [ns since the Unix epoch].
    msg
        The message decoded by mcap-ros2-support from the file's own schema: an object with the message's fields
        as attributes (nested messages likewise, arrays as lists), not the rclpy class.
    """

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    msg: Any


def mcap_files(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[Path]:
    """The MCAP files named by ``paths``: files as given, directories (a bag folder) as their ``*.mcap``, sorted.

    Raises
    ------
    FileNotFoundError
        A path does not exist, or a directory holds no ``*.mcap`` file.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    files: list[Path] = []
    for item in paths:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            if not found:
                raise FileNotFoundError(f"no *.mcap file in {path}")
            files.extend(found)
        elif os.path.lexists(path):
            files.append(path)  # whatever it is: open_mcap says why if it is not a regular file
        else:
            raise FileNotFoundError(f"no such recording: {path}")
    return files


def _unfinished_file_messages(path: Path, stream: Any, topics: set[str] | None) -> Iterator[RecordedMessage]:
    """The messages of a file that was never finished (recorder killed, power lost): in file order, up to the cut."""
    import struct

    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    stream.seek(0)
    reader = NonSeekingReader(stream, decoder_factories=[DecoderFactory()])
    count = 0
    try:
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics, log_time_order=False):
            count += 1
            yield RecordedMessage(topic=channel.topic, type_name=schema.name if schema else "",
                                  log_time_ns=message.log_time, publish_time_ns=message.publish_time, msg=decoded)
    except (McapError, struct.error, EOFError) as error:
        # The last chunk was being written when the recorder died: what was flushed before it is all there.
        warnings.warn(f"{path} was not finished (cut after {count} messages: {_short(error)})", stacklevel=4)
        return
    except Exception as error:  # noqa: BLE001 - the mcap libraries' any other error: a malformed file
        raise _unreadable(path, count, error) from None
    warnings.warn(f"{path} has no summary section (not finished); read in file order", stacklevel=4)


def _file_messages(path: Path, topics: set[str] | None) -> Iterator[RecordedMessage]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open_mcap(path=path) as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        try:
            summary = reader.get_summary()
        except Exception:  # noqa: BLE001 - no readable summary (a cut file): read it through instead
            yield from _unfinished_file_messages(path, stream, topics)
            return
        if summary is not None:
            # Only channels mcap-ros2-support can decode: a bag may hold IDL-only schemas (ros2idl) or other
            # encodings; those are skipped with a warning unless asked for by name, which is an error.
            wanted = []
            for channel in summary.channels.values():
                if topics is not None and channel.topic not in topics:
                    continue
                schema = summary.schemas.get(channel.schema_id)
                if channel.message_encoding == MESSAGE_ENCODING and schema is not None \
                        and schema.encoding == SCHEMA_ENCODING:
                    wanted.append(channel.topic)
                elif topics is not None:
                    raise ValueError(f"{path}: topic {channel.topic} cannot be decoded (message encoding "
                                     f"{channel.message_encoding!r}, schema encoding "
                                     f"{schema.encoding if schema else None!r}; only cdr with ros2msg)")
                else:
                    warnings.warn(f"{path}: skipping {channel.topic}: not cdr with a ros2msg schema", stacklevel=3)
            selected: Iterable[str] | None = wanted
        else:
            selected = topics  # no summary (an unfinished file): read it through
        if selected is not None and not selected:
            return
        count = 0
        try:
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=selected,
                                                                                  log_time_order=True):
                count += 1
                yield RecordedMessage(topic=channel.topic, type_name=schema.name if schema else "",
                                      log_time_ns=message.log_time, publish_time_ns=message.publish_time,
                                      msg=decoded)
        except Exception as error:  # noqa: BLE001 - the mcap libraries' errors: a malformed file
            raise _unreadable(path, count, error) from None


def _short(error: BaseException, most: int = 120) -> str:
    """An exception's message, cut to ``most`` characters (a library's message may quote the file)."""
    text = " ".join(str(error).split())
    return text if len(text) <= most else text[:most] + "..."


def _unreadable(path: Path, count: int, error: BaseException) -> FileRefused:
    return FileRefused(f"{path} is not a readable recording: after {count} messages, {type(error).__name__}: "
                       f"{_short(error)}")


def read_messages(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
                  topics: str | Iterable[str] | None = None) -> Iterator[RecordedMessage]:
    """Every message of one or more MCAP recordings, decoded, in receive-time order.

    Works for any ROS 2 MCAP file with ``cdr`` messages and ``ros2msg`` schemas (``rollflap record``,
    ``ros2 bag record -s mcap``): decoding uses the definitions stored in the file, not the installed packages.

    Parameters
    ----------
    paths
        A file, a folder (its ``*.mcap`` files, e.g. a rosbag2 bag or a campaign folder), or several of those.
    topics
        Full topic names to read (e.g. ``"/roll_state"``); all decodable topics if None.

    Yields
    ------
    RecordedMessage
        In ascending ``log_time_ns`` across all files (ties keep file order). A file that was never finished (its
        recorder killed) is read in file order up to where it was cut, with a warning: ``rollflap record`` flushes
        at least every second, so that loses at most about the last second.

    Raises
    ------
    FileNotFoundError
        A path does not exist.
    FileRefused
        A file is not a regular file, is larger than ``files.mcap_bounds.MAX_RECORDING_BYTES``, or is malformed
        (:func:`rollflap_ros.files.mcap_bounds.check_mcap`, or an error of the MCAP reader or decoder); a
        ``ValueError``.
    ValueError
        A topic asked for by name cannot be decoded (not cdr with a ros2msg schema).
    """
    wanted = {topics} if isinstance(topics, str) else (set(topics) if topics is not None else None)
    streams = [_file_messages(path, wanted) for path in mcap_files(paths)]
    if len(streams) == 1:
        yield from streams[0]
    else:
        yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)


def read_parameters(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """The node parameters a ``rollflap record`` recording stored, by node name.

    Parameters
    ----------
    path
        A recording, or a folder of recordings (a later file's entry for a node replaces an earlier one's).

    Returns
    -------
    dict
        ``{node_name: {parameter_name: value_text}}`` (node names without namespace, e.g. ``"planner"``; values as
        :func:`parameter_text` wrote them, e.g. ``"1.0"``, ``"triangular"``, ``"true"``). Empty for a file without
        them (e.g. a ``ros2 bag`` recording).
    """
    from mcap.reader import make_reader

    result: dict[str, dict[str, str]] = {}
    for file in mcap_files(path):
        with open_mcap(path=file) as stream:
            count = 0
            try:
                for record in make_reader(stream).iter_metadata():
                    count += 1
                    if record.name.startswith(PARAMETERS_PREFIX):
                        result[record.name[len(PARAMETERS_PREFIX):]] = dict(record.metadata)
            except Exception as error:  # noqa: BLE001 - the mcap library's errors: a malformed file
                raise _unreadable(file, count, error) from None
    return result


# --------------------------------------------------------------------------------------------------- recorder

@dataclass
class TopicCounts:
    """Per-topic figures of a recording.

    Attributes
    ----------
    topic, type_name
        Full topic name and ``pkg/msg/Type``.
    received
        Messages taken from DDS by the recorder's subscription.
    written
        Messages written to the file.
    missed
        Gaps in the publishers' DDS sequence numbers between the first and the last message received from each
        publisher: messages published while recording that never reached the recorder. rclpy 7 (Jazzy) does not
        tell the publisher of a message: there the numbers are counted per topic, and not for a topic that shows
        more than one publisher (:meth:`Recorder._count_gap`).
    """

    topic: str
    type_name: str
    received: int = 0
    written: int = 0
    missed: int = 0


@dataclass
class RecordingSummary:
    """What a finished recording holds.

    Attributes
    ----------
    path
        The MCAP file.
    topics
        Counts per topic, in subscription order.
    start_time_ns, end_time_ns
        System clock at the start and at the stop of the recording [ns since the Unix epoch].
    elapsed
        Recording time [s] (monotonic clock).
    stop_reason
        ``duration``, ``SIGINT``, ``SIGTERM``, ``shutdown``, ``error: ...`` or what the caller gave.
    parameters
        Names of the nodes whose parameters were stored.
    max_queue
        Largest number of messages that waited for the writer thread at once.
    """

    path: Path
    topics: list[TopicCounts]
    start_time_ns: int
    end_time_ns: int
    elapsed: float
    stop_reason: str
    parameters: list[str] = field(default_factory=list)
    max_queue: int = 0

    @property
    def messages(self) -> int:
        """Messages written, all topics."""
        return sum(t.written for t in self.topics)

    @property
    def topics_with_messages(self) -> int:
        """Topics with at least one message written."""
        return sum(1 for t in self.topics if t.written)

    def line(self) -> str:
        """``recorded N messages on K topics in S s to FILE``."""
        return (f"recorded {self.messages} messages on {self.topics_with_messages} topics in {self.elapsed:.1f} s "
                f"to {self.path}")

    def table(self) -> str:
        """Per-topic counts as a text table."""
        width = max([len("topic"), *(len(t.topic) for t in self.topics)])
        lines = [f"{'topic':<{width}}  {'type':<36} {'received':>9} {'written':>9} {'missed':>7}"]
        lines += [f"{t.topic:<{width}}  {t.type_name:<36} {t.received:>9} {t.written:>9} {t.missed:>7}"
                  for t in self.topics]
        return "\n".join(lines)


def _normalise_namespace(namespace: str) -> str:
    namespace = "/" + namespace.strip("/")
    return namespace


def _message_class(type_name: str) -> type:
    """The generated Python class of ``pkg/msg/Type`` (ImportError/AttributeError if not installed)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


_STOP = object()


class Recorder:
    """Records topics to an MCAP file from its own node, executor thread and writer thread.

    The subscriptions (raw: the serialized CDR as received) run in a ``SingleThreadedExecutor`` on a thread of the
    recorder; each callback only counts the message and queues it. A writer thread owns the ``mcap`` writer: it
    registers each topic's channel at its first message (with the QoS its publishers offered then), writes the
    messages, flushes a chunk at least every ``flush_interval`` so that a crash loses little, and at the end writes
    the summary metadata and the MCAP footer. The parameters of the rollflap nodes of the namespace are fetched
    (``list_parameters`` + ``get_parameters``) as soon as each node shows up in the graph; a request with no answer
    within a second is sent again, five times at most.

    Parameters
    ----------
    out
        The MCAP file to write, created by :meth:`start` without following a symbolic link
        (:func:`rollflap_ros.files.writing.create_file`).
    overwrite
        Whether an existing regular file ``out`` is replaced; without it an existing file is refused
        (``FileRefused``, a ``ValueError``, from :meth:`start`), and a symbolic link is refused either way.
    topics
        Topic names (relative to ``namespace`` or absolute); the package's topics (:data:`DEFAULT_TOPICS`) if None.
        A topic that is not one of those is subscribed once a publisher shows it in the graph, with its type from
        there and QoS matched to the publishers' offers (as rosbag2 does).
    namespace
        The rig's namespace (``/`` for the root).
    compression
        Chunk compression: ``zstd`` (default), ``lz4`` or ``none`` (what rosbag2 writes by default); every MCAP
        reader named above reads all three.
    context
        The rclpy context (initialised by the caller); the default context if None.
    flush_interval
        Longest time a received message stays in memory before it is in the file [s].
    log
        Called with a line of text for each event worth telling (start, parameters stored, late topics); silent if
        None.
    """

    def __init__(self, *, out: str | os.PathLike[str], topics: Sequence[str] | None = None, namespace: str = "/",
                 compression: str = "zstd", context: Any = None, flush_interval: float = 1.0,
                 log: Callable[[str], None] | None = None, overwrite: bool = False) -> None:
        if compression not in ("zstd", "lz4", "none"):
            checks.fail("compression", "zstd, lz4 or none", compression)
        if not flush_interval > 0:
            raise ValueError(f"flush_interval must be > 0 s, got {flush_interval}")
        from rclpy.exceptions import NameValidationException
        from rclpy.validate_namespace import validate_namespace
        from rclpy.validate_topic_name import validate_topic_name

        self.path = Path(out)
        self._overwrite = bool(overwrite)
        self.namespace = _normalise_namespace(namespace)
        try:
            validate_namespace(self.namespace)
            for name in topics or ():
                validate_topic_name(name)
        except NameValidationException as error:
            raise ValueError(str(error).strip()) from None
        self._compression = compression
        self._context = context
        self._flush_interval = float(flush_interval)
        self._log = log or (lambda line: None)
        self._requested = list(topics) if topics is not None else [spec.name for spec in DEFAULT_TOPICS]
        if not self._requested:
            raise ValueError("no topic to record")
        self._node: Any = None
        self._executor: Any = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._slots: list[TopicCounts] = []       # by slot
        self._received: list[int] = []           # by slot; executor thread only
        self._announced: list[bool] = []
        self._slot_types: list[str] = []
        self._subscriptions: list[Any] = []
        self._pending: dict[str, str] = {}        # full topic name -> as requested, waiting for a publisher
        self._params: dict[str, dict[str, Any]] = {}
        self._stop_requested = threading.Event()
        self._spin_thread: threading.Thread | None = None
        self._writer_thread: threading.Thread | None = None
        self._writer_error: BaseException | None = None
        self._stop_reason = ""
        self._start_ns = 0
        self._end_ns = 0
        self._start_mono = 0.0
        self._elapsed = 0.0
        self._max_queue = 0
        self._summary: RecordingSummary | None = None

    # -- public

    def start(self) -> None:
        """Open the file, subscribe, and start the executor and writer threads."""
        from mcap.writer import CompressionType, Writer
        from rclpy.executors import SingleThreadedExecutor

        import rclpy

        compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                       "none": CompressionType.NONE}[self._compression]
        self._stream = create_file(path=self.path, overwrite=self._overwrite, what="the recording")  # closed by
        # the writer thread at the end
        self._writer = Writer(self._stream, compression=compression)
        self._writer.start(profile=PROFILE, library=_library_identifier())
        self._writer.add_metadata("rosbag2", {"ROS_DISTRO": os.environ.get("ROS_DISTRO", "")})
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}       # slot -> channel id
        self._publisher_seq: dict[tuple[int, bytes], list[int]] = {}
        # Without publisher gids (rclpy 7): the slots whose topic showed more than one publisher (see _count_gap).
        self._without_gid = False
        self._several_publishers: set[int] = set()

        self._node = rclpy.create_node("rollflap_recorder", namespace=self.namespace, context=self._context,
                                       start_parameter_services=False)
        self._start_ns = time.time_ns()
        self._start_mono = time.monotonic()
        # A requested name is one of the package's topics when it resolves to the same full name in this namespace.
        known = {self._node.resolve_topic_name(spec.name): spec for spec in DEFAULT_TOPICS}
        for name in self._requested:
            full = self._node.resolve_topic_name(name)
            if full in known:
                if full not in (t.topic for t in self._slots):
                    spec = known[full]
                    self._subscribe(full, spec.type_name, reliable=spec.reliable, transient_local=False,
                                    keep_all=spec.keep_all)
            else:
                self._pending[full] = name
        self._node.create_timer(_GRAPH_POLL, self._poll_graph)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._writer_thread = threading.Thread(target=self._write_loop, name="rollflap-record-writer", daemon=True)
        self._writer_thread.start()
        self._spin_thread = threading.Thread(target=self._spin_loop, name="rollflap-record-spin", daemon=True)
        self._spin_thread.start()
        subscribed = ", ".join(t.topic for t in self._slots)
        waiting = f"; waiting for {', '.join(self._pending)}" if self._pending else ""
        self._log(f"recording {len(self._slots)} topics to {self.path} (namespace {self.namespace}): "
                  f"{subscribed}{waiting}")

    @property
    def running(self) -> bool:
        """Whether it is still receiving (false once stopped, or ended by an error or an rclpy shutdown)."""
        return self._spin_thread is not None and self._spin_thread.is_alive() and not self._stop_requested.is_set()

    @property
    def failed(self) -> BaseException | None:
        """The writer thread's error (e.g. disk full), once it has stopped on one; None while all is well."""
        return self._writer_error

    @property
    def elapsed(self) -> float:
        """Seconds since :meth:`start`."""
        return time.monotonic() - self._start_mono if self._start_mono else 0.0

    def received(self) -> dict[str, int]:
        """Messages received so far, by full topic name."""
        return {t.topic: n for t, n in zip(self._slots, list(self._received))}

    def parameters_stored(self) -> list[str]:
        """Names of the nodes whose parameters are in the file (or queued for it)."""
        return [name for name, state in self._params.items() if state["state"] == "done"]

    def parameters(self) -> dict[str, dict[str, str]]:
        """The parameters stored so far, by node name: ``{node: {name: value_text}}`` (:func:`parameter_text`)."""
        return {name: dict(state["values"]) for name, state in list(self._params.items())
                if state["state"] == "done"}

    def stop(self, *, reason: str = "stopped") -> RecordingSummary:
        """Stop receiving, write everything received, close the file; return what it holds.

        Waits up to 2 s for parameter look-ups under way and up to 0.5 s to take messages DDS has already
        delivered. Safe to call twice (the second call returns the same summary).
        """
        if self._summary is not None:
            return self._summary
        self._stop_reason = self._stop_reason or reason
        self._stop_requested.set()
        if self._spin_thread is not None:
            self._spin_thread.join()
        if self._writer_thread is not None:
            self._writer_thread.join()
        if self._node is not None:
            self._executor.remove_node(self._node)
            self._node.destroy_node()
            self._executor.shutdown(timeout_sec=0)
        if self._writer_error is not None and not self._stop_reason.startswith("error"):
            self._stop_reason = f"error: {self._writer_error}"
        self._summary = RecordingSummary(
            path=self.path, topics=list(self._slots), start_time_ns=self._start_ns, end_time_ns=self._end_ns,
            elapsed=self._elapsed, stop_reason=self._stop_reason, parameters=self.parameters_stored(),
            max_queue=self._max_queue)
        return self._summary

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop(reason="closed")

    # -- executor thread

    def _subscribe(self, full: str, type_name: str, *, reliable: bool, transient_local: bool,
                   keep_all: bool = False) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        msg_class = _message_class(type_name)
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
                         depth=_RECORDER_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                         else DurabilityPolicy.VOLATILE)
        slot = len(self._slots)
        self._slots.append(TopicCounts(topic=full, type_name=type_name))
        self._received.append(0)
        self._announced.append(False)
        self._slot_types.append(type_name)
        self._subscriptions.append(
            self._node.create_subscription(msg_class, full, self._callback(slot), qos, raw=True))

    def _callback(self, slot: int) -> Callable[[bytes, dict], None]:
        put = self._queue.put
        received = self._received
        announced = self._announced

        def on_message(data: bytes, info: dict) -> None:
            # Kept short on purpose: the executor must be back in the wait set before the DDS reader's history
            # overflows. Receive time from rmw when it gives one (the reception, not this callback).
            if not announced[slot]:
                self._announce(slot)
            received[slot] += 1
            put((slot, data, info.get("received_timestamp") or time.time_ns(), info))

        return on_message

    def _announce(self, slot: int) -> None:
        """Queue the channel of a topic, with the QoS and type hash its publishers offer now."""
        topic = self._slots[slot].topic
        try:
            publishers = self._node.get_publishers_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - the graph query is a nicety; the channel is written without it
            publishers = []
        type_hash = next((str(p.topic_type_hash) for p in publishers if str(p.topic_type_hash) != "INVALID"), "") \
            or _type_hash_from_share(self._slot_types[slot])
        metadata = {"offered_qos_profiles": offered_qos_yaml(p.qos_profile for p in publishers),
                    "topic_type_hash": type_hash}
        self._announced[slot] = True
        self._queue.put(("channel", slot, metadata))

    def _poll_graph(self) -> None:
        if self._pending:
            self._subscribe_discovered()
        if self._without_gid:
            for slot, counts in enumerate(self._slots):
                if slot not in self._several_publishers and self._node.count_publishers(counts.topic) > 1:
                    self._several_publishers.add(slot)
        self._poll_parameters()

    def _subscribe_discovered(self) -> None:
        types = dict(self._node.get_topic_names_and_types())
        for full in list(self._pending):
            if full not in types or not types[full]:
                continue
            type_name = types[full][0]
            publishers = self._node.get_publishers_info_by_topic(full)
            if not publishers:
                continue
            from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

            # rosbag2's adapt_request_to_offers: reliable only if every publisher is, transient local likewise.
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
            latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
            del self._pending[full]
            try:
                self._subscribe(full, type_name, reliable=reliable, transient_local=latched)
            except (ImportError, AttributeError, ValueError) as error:
                self._log(f"cannot record {full}: type {type_name} is not installed here ({error})")
                continue
            self._log(f"recording {full} ({type_name}) from now on")

    def _poll_parameters(self) -> None:
        from rcl_interfaces.srv import GetParameters, ListParameters

        for name, namespace in self._node.get_node_names_and_namespaces():
            if namespace != self.namespace or name not in ROLLFLAP_NODES or name in self._params:
                continue
            prefix = f"{namespace.rstrip('/')}/{name}"
            self._params[name] = {
                "state": "waiting", "full": prefix, "tries": 0, "sent": 0.0,
                "list": self._node.create_client(ListParameters, f"{prefix}/list_parameters"),
                "get": self._node.create_client(GetParameters, f"{prefix}/get_parameters"),
            }
        now = time.monotonic()
        for name, entry in self._params.items():
            if entry["state"] == "waiting" and entry["list"].service_is_ready() and entry["get"].service_is_ready():
                entry["state"] = "listing"
                self._request_parameters(name, entry)
            elif entry["state"] in ("listing", "getting") and now - entry["sent"] > _PARAMETER_RETRY:
                if entry["tries"] >= _PARAMETER_TRIES:
                    self._drop_parameters(name, f"no answer to {_PARAMETER_TRIES} requests")
                else:
                    self._request_parameters(name, entry)

    def _request_parameters(self, name: str, entry: dict[str, Any]) -> None:
        """Send (again) the request of ``entry``'s state: list_parameters when listing, get_parameters when getting.
        The first answer for the state counts; a later one (to an earlier try) finds the state moved on."""
        from rcl_interfaces.srv import GetParameters, ListParameters

        entry["tries"] += 1
        entry["sent"] = time.monotonic()
        state = entry["state"]
        if state == "listing":
            future = entry["list"].call_async(ListParameters.Request(depth=ListParameters.Request.DEPTH_RECURSIVE))
            future.add_done_callback(lambda f, name=name: self._on_parameter_names(name, f, state))
        else:
            future = entry["get"].call_async(GetParameters.Request(names=entry["names"]))
            future.add_done_callback(lambda f, name=name: self._on_parameter_values(name, f, state))

    def _on_parameter_names(self, name: str, future: Any, state: str) -> None:
        entry = self._params[name]
        if entry["state"] != state:
            return  # answered already, or given up
        try:
            result = future.result()
        except Exception as error:  # noqa: BLE001 - a node that goes away mid-call: said, not fatal
            result, entry["error"] = None, error
        if result is None:
            self._drop_parameters(name, f"list_parameters failed {entry.get('error', '')}".strip())
            return
        entry["names"] = sorted(result.result.names)
        entry["state"], entry["tries"] = "getting", 0
        self._request_parameters(name, entry)

    def _on_parameter_values(self, name: str, future: Any, state: str) -> None:
        from rclpy.parameter import parameter_value_to_python

        entry = self._params[name]
        if entry["state"] != state:
            return
        try:
            result = future.result()
        except Exception as error:  # noqa: BLE001 - as above
            result, entry["error"] = None, error
        if result is None or len(result.values) != len(entry["names"]):
            self._drop_parameters(name, f"get_parameters failed {entry.get('error', '')}".strip())
            return
        values = {key: parameter_text(parameter_value_to_python(value))
                  for key, value in zip(entry["names"], result.values)}
        self._queue.put(("metadata", PARAMETERS_PREFIX + name, values))
        entry["values"] = values
        entry["state"] = "done"
        self._release_clients(entry)
        self._log(f"stored the parameters of {entry['full']} ({len(values)})")

    def _drop_parameters(self, name: str, why: str) -> None:
        entry = self._params[name]
        entry["state"] = "failed"
        self._release_clients(entry)
        self._log(f"could not read the parameters of {entry['full']}: {why}")

    def _release_clients(self, entry: dict[str, Any]) -> None:
        for key in ("list", "get"):
            client = entry.pop(key, None)
            if client is not None:
                self._node.destroy_client(client)

    def _spin_loop(self) -> None:
        from rclpy.executors import ExternalShutdownException

        context = self._node.context

        def spin_once(timeout: float) -> bool:
            """One executor pass; False once the context is shut down (rclpy.shutdown elsewhere)."""
            try:
                self._executor.spin_once(timeout_sec=timeout)
            except ExternalShutdownException:
                return False
            except Exception:
                if not context.ok():
                    return False
                raise
            return context.ok()

        try:
            alive = True
            while alive and not self._stop_requested.is_set() and self._writer_error is None:
                alive = spin_once(0.05)
            if not alive and not self._stop_reason:
                self._stop_reason = "shutdown"
            self._elapsed = self.elapsed
            self._end_ns = time.time_ns()
            if alive and self._writer_error is None:
                # Parameter look-ups under way finish, then the messages DDS already holds are taken.
                deadline = time.monotonic() + _PARAMETER_GRACE
                while alive and time.monotonic() < deadline and any(
                        e["state"] in ("listing", "getting") for e in self._params.values()):
                    alive = spin_once(0.02)
                deadline = time.monotonic() + _DRAIN_LIMIT
                quiet = 0
                while alive and quiet < 5 and time.monotonic() < deadline:
                    before = sum(self._received)
                    alive = spin_once(0.0)
                    quiet = quiet + 1 if sum(self._received) == before else 0
            for entry in self._params.values():
                self._release_clients(entry)
            for subscription in self._subscriptions:
                self._node.destroy_subscription(subscription)
            # Topics that never had a message still get their channel: the file lists everything recorded.
            for slot, announced in enumerate(self._announced):
                if not announced:
                    self._announce(slot)
        except BaseException as error:  # noqa: BLE001 - a failing callback ends the recording, said, file closed
            self._stop_reason = f"error: {error!r}"
            self._log(f"recording stopped by an error: {error!r}")
        finally:
            if not self._end_ns:
                self._elapsed = self.elapsed
                self._end_ns = time.time_ns()
            self._queue.put(_STOP)

    # -- writer thread

    def _write_loop(self) -> None:
        writer, get = self._writer, self._queue.get
        slots, channels = self._slots, self._channels
        last_flush = time.monotonic()
        stopped = False
        try:
            while True:
                try:
                    item = get(timeout=self._flush_interval)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    stopped = True
                    break
                if item is not None:
                    depth = self._queue.qsize() + 1
                    if depth > self._max_queue:
                        self._max_queue = depth
                    slot = item[0]
                    if isinstance(slot, int):
                        _, data, log_time, info = item
                        sequence = info.get("publication_sequence_number")
                        self._count_gap(slot, info, sequence)
                        writer.add_message(channel_id=channels[slot], log_time=log_time, data=data,
                                           publish_time=info.get("source_timestamp") or log_time,
                                           sequence=(sequence or 0) & 0xFFFFFFFF)
                        slots[slot].written += 1
                    elif slot == "channel":
                        _, slot, metadata = item
                        channels[slot] = writer.register_channel(
                            topic=slots[slot].topic, message_encoding=MESSAGE_ENCODING,
                            schema_id=self._schema_id(slots[slot].type_name), metadata=metadata)
                    elif slot == "metadata":
                        writer.add_metadata(item[1], item[2])
                if time.monotonic() - last_flush >= self._flush_interval:
                    writer.flush()
                    last_flush = time.monotonic()
            for slot, counts in enumerate(slots):
                counts.received = self._received[slot]
            writer.add_metadata(RECORDING_METADATA, self._recording_metadata())
            writer.finish()
        except BaseException as error:  # noqa: BLE001 - reported by stop() and the CLI, never lost in a thread
            self._writer_error = error
            # The spin thread sees the error and ends with _STOP; take what it still queues until then.
            while not stopped:
                stopped = self._queue.get() is _STOP
        finally:
            self._stream.close()

    def _schema_id(self, type_name: str) -> int:
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            try:
                text = message_definition(type_name)
            except LookupError as error:
                # rosbag2 also writes the channel with an empty definition when it finds none.
                self._log(f"no message definition for {type_name}: {error}")
                text = ""
            schema_id = self._writer.register_schema(name=type_name, encoding=SCHEMA_ENCODING,
                                                     data=text.encode("utf-8"))
            self._schemas[type_name] = schema_id
        return schema_id

    def _count_gap(self, slot: int, info: dict, sequence: int | None) -> None:
        """Count the gaps in the sequence numbers of each publisher of a topic.

        rclpy 9 (Kilted) gives each message's ``publisher_gid``; rclpy 7 (Jazzy) does not, and then the sequence
        numbers are counted per topic (gid ``""`` in the metadata), which is right for a topic with one publisher, as
        each of the package's topics has per rig. A topic that shows a second publisher without gids (in the graph,
        :meth:`_poll_graph`, or by a sequence number that is not past the last) is no longer counted: two
        publishers' numbers interleave, and a gap between them is none.
        """
        if sequence is None:
            return
        gid = info.get("publisher_gid")
        if gid:
            key = (slot, bytes(gid.get("data", b"")))
        else:
            self._without_gid = True
            if slot in self._several_publishers:
                return
            key = (slot, b"")
        entry = self._publisher_seq.get(key)
        if entry is None:
            self._publisher_seq[key] = [sequence, sequence, 1]  # first, last, received
            return
        if not gid and sequence <= entry[1]:
            self._several_publishers.add(slot)
            return
        if sequence > entry[1] + 1:
            self._slots[slot].missed += sequence - entry[1] - 1
        entry[1] = max(entry[1], sequence)
        entry[2] += 1

    def _recording_metadata(self) -> dict[str, str]:
        data = {
            "start_time_ns": str(self._start_ns), "end_time_ns": str(self._end_ns),
            "duration_s": f"{self._elapsed:.3f}", "stop_reason": self._stop_reason or "stopped",
            "namespace": self.namespace, "topics": ",".join(t.topic for t in self._slots),
            "parameters_of": ",".join(self.parameters_stored()), "max_queue": str(self._max_queue),
            "not_seen": ",".join(self._pending),
        }
        publishers: dict[int, list[dict[str, Any]]] = {}
        for (slot, gid), (first, last, received) in self._publisher_seq.items():
            entry = {"gid": gid.hex(), "first": first, "last": last, "received": received}
            if not gid and slot in self._several_publishers:
                entry["several_publishers"] = True  # no gids (rclpy 7): gaps not counted from then on
            publishers.setdefault(slot, []).append(entry)
        for slot, counts in enumerate(self._slots):
            data[f"received:{counts.topic}"] = str(counts.received)
            data[f"written:{counts.topic}"] = str(counts.written)
            data[f"missed:{counts.topic}"] = str(counts.missed)
            # Each publisher's DDS sequence numbers, first and last received: published = last - first + 1.
            data[f"publishers:{counts.topic}"] = json.dumps(publishers.get(slot, []))
        return data


def _library_identifier() -> str:
    try:
        from mcap.writer import LIBRARY_IDENTIFIER
    except ImportError:  # pragma: no cover - every mcap release has it
        LIBRARY_IDENTIFIER = "mcap-python"
    return f"rollflap_ros record; {LIBRARY_IDENTIFIER}"
