"""Hostile files, made deterministically: the attack files of issue 25 ("Files are input too") and the valid files the
fuzz suite (tests/faults/test_fault_files.py) mutates.

Nothing here imports rclpy or starts a node. Every generator is a pure function of its arguments (no clock, no
randomness without a seed), so a failing case can be made again byte for byte.

* **Plans** (text): :func:`alias_bomb` (468 bytes under ``repeats:`` or ``model:``), :func:`leaf_bomb` (10^6
  leaves), :func:`deep_plan` (5000-deep nesting), :func:`duplicate_key_plan`, :func:`python_tag_plan`; and the
  non-files :func:`make_fifo` and ``/dev/zero``.
* **Campaign folders**: :func:`campaign_folder` (a folder as ``rollflap campaign`` leaves it: ``plan.yaml``,
  ``trials.csv``, ``run-001.mcap``), :func:`plant_symlinks` (``trials.csv.tmp``, ``plan.yaml.tmp``,
  ``run-002.mcap``, ``report.png`` pointing outside), :func:`tampered_plan_file` (``runs: [1, 2]``,
  ``plan: [1, 2]``), :func:`long_field_csv` (a 200 KB field).
* **Recordings** (MCAP bytes): :func:`roll_state_recording` (valid, written with ``mcap.writer.Writer`` and the
  RollState definition), :func:`zstd_bomb_recording` (~384 KB holding a chunk of ~3 GB of zeros),
  :func:`declared_huge_recording`, :func:`schema_name_bomb` (77 bytes, a schema name of 0xFFFFFFF0 bytes),
  :func:`unknown_compression_recording`, :func:`rollless_recording` (a RollState schema without ``roll``), and the
  record-level helpers the mutations use (:func:`records_of`, :func:`length_fields`, :func:`rechunk`).
"""
from __future__ import annotations

import csv
import functools
import io
import os
import struct
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import yaml

# ------------------------------------------------------------------------------------------------------ plans

VALID_PLAN = {"roll_deg": [10.0, -20.0], "strokes": [{"sweep_right_deg": 60.0, "sweep_left_deg": 90.0,
                                                       "peak_right": 0.3, "peak_left": 0.6}],
              "repeats": 2, "stroke_duration": 0.1, "rest": 0.2}
VALID_PLAN_TEXT = yaml.safe_dump(VALID_PLAN, sort_keys=False)

ALIAS_BOMB_BYTES = 468


def alias_bomb(key: str = "repeats") -> str:
    """A 468-byte plan whose ``key`` (``repeats`` or ``model``) is a billion-laughs alias bomb: nine levels of nine
    references each, 9^9 = 387 420 489 leaves once expanded (``repr`` of it: gigabytes), every anchor defined inside
    the value of ``key`` so that no unknown key stops the plan before ``key`` is looked at."""
    if key not in ("repeats", "model"):
        raise ValueError(key)
    names = "abcdefghi"
    lines = ["roll_deg: [10]", f"{key}:", f"  - &a [{', '.join(['lol'] * 9)}]"]
    for previous, name in zip(names, names[1:]):
        lines.append(f"  - &{name} [{', '.join([f'*{previous}'] * 9)}]")
    text = "\n".join(lines) + "\n"
    pad = ALIAS_BOMB_BYTES - len(text.encode())
    if pad < 2:
        raise AssertionError(f"the bomb is {len(text)} bytes before padding")
    text += "#" + "x" * (pad - 2) + "\n"
    assert len(text.encode()) == ALIAS_BOMB_BYTES
    return text


def leaf_bomb(levels: int = 6, fan: int = 10) -> str:
    """A plan whose ``repeats`` expands to fan^levels = 10^6 leaves (its repr in an error message: ~8 MB)."""
    lines = ["roll_deg: [10]", "repeats:", f"  - &l0 [{', '.join(['lol'] * fan)}]"]
    for level in range(1, levels):
        lines.append(f"  - &l{level} [{', '.join([f'*l{level - 1}'] * fan)}]")
    return "\n".join(lines) + "\n"


def deep_plan(depth: int = 5000) -> str:
    """``roll_deg`` nested ``depth`` deep in flow sequences (PyYAML recurses once per level)."""
    return "roll_deg: " + "[" * depth + "1" + "]" * depth + "\n"


def duplicate_key_plan() -> str:
    """``roll_deg`` given twice (PyYAML keeps the last silently)."""
    return "roll_deg: [10]\nrepeats: 1\nroll_deg: [170]\n"


def python_tag_plan() -> str:
    """A ``!!python`` tag (safe_load refuses it; the strict loader must too)."""
    return "roll_deg: !!python/object/apply:os.system ['echo pwned > /dev/null']\n"


def make_fifo(path: Path) -> Path:
    """A FIFO at ``path`` that nobody writes: opening it for reading blocks for ever."""
    os.mkfifo(path)
    return path


# ------------------------------------------------------------------------------------------------ campaign folders

TARGET_TEXT = "precious file outside the campaign folder: {name}\n"
PLANTED = ("trials.csv.tmp", "plan.yaml.tmp", "run-002.mcap", "report.png")


def plan_document(plan: Any, *, runs: Sequence[Any] = (), fingerprint: str | None = None,
                  plan_value: Any = "normalised") -> dict[str, Any]:
    """The document ``plan.yaml`` holds (as ``rollflap_ros.campaign.write_plan_file`` writes it)."""
    return {"fingerprint": plan.fingerprint if fingerprint is None else fingerprint, "n_trials": plan.n_trials,
            "plan": plan.to_dict() if plan_value == "normalised" else plan_value, "runs": list(runs)}


def plan_file_text(document: Any) -> str:
    return ("# rollflap campaign: the plan as run (defaults filled in) and, per run, the nodes' parameters\n"
            + yaml.safe_dump(document, sort_keys=False, allow_unicode=True))


def run_entry(run: int = 1) -> dict[str, Any]:
    return {"run": run, "recording": f"run-{run:03d}.mcap", "started": "2025-01-01T00:00:00+00:00",
            "ended": "2025-01-01T00:01:00+00:00", "stop": "complete", "namespace": "/",
            "prediction_model": {"c_star": 1.0, "i_star": 0.0, "u_star": 0.0, "reference_duration": 0.1,
                                 "source": "plan"}, "trials_this_run": 1, "parameters": {}}


def trial_rows(plan: Any, *, done: int | None = None, run: int = 1) -> list[list[str]]:
    """``trials.csv`` rows (header first) for the first ``done`` trials of ``plan`` (all by default), all flown."""
    from rollflap_ros.campaign import CSV_FIELDS, TrialRecord, csv_row, trials_of

    trials = trials_of(plan=plan)
    rows = [list(CSV_FIELDS)]
    for trial in trials[: len(trials) if done is None else done]:
        record = TrialRecord(trial_id=trial.trial_id, index=trial.index, kind=trial.kind, repeat=trial.repeat,
                             command_id=trial.index + 1, status="flown", requested_roll_deg=trial.requested_roll_deg,
                             predicted_roll_deg=1.5, flown_roll_deg=1.25, roll_error_deg=-0.25, final_roll_rate=0.01,
                             predicted_roll_rate=0.0, feasible=True, stroke_duration=trial.stroke_duration,
                             servo_model="ideal", run=run, recording=f"run-{run:03d}.mcap")
        rows.append(csv_row(record))
    return rows


def csv_text(rows: Iterable[Sequence[str]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    for row in rows:
        writer.writerow(row)
    return buffer.getvalue()


def campaign_folder(folder: Path, plan: Any, *, done: int | None = None, recording: bytes | None = None) -> Path:
    """A campaign folder as a finished (``done`` None) or interrupted run leaves it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "plan.yaml").write_text(plan_file_text(plan_document(plan, runs=[run_entry(1)])), encoding="utf-8")
    (folder / "trials.csv").write_text(csv_text(trial_rows(plan, done=done)), encoding="utf-8")
    (folder / "run-001.mcap").write_bytes(recording if recording is not None else roll_state_recording())
    return folder


@dataclass(frozen=True)
class Target:
    """A file outside the campaign folder that a planted link points at, and how it was before."""

    path: Path
    content: bytes
    mtime_ns: int

    @classmethod
    def make(cls, path: Path, name: str) -> "Target":
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(TARGET_TEXT.format(name=name).encode())
        info = os.stat(path)
        return cls(path=path, content=path.read_bytes(), mtime_ns=info.st_mtime_ns)

    def changed(self) -> str:
        """"" when the target is as it was, else what changed."""
        if not self.path.exists():
            return f"{self.path} was removed"
        content, mtime = self.path.read_bytes(), os.stat(self.path).st_mtime_ns
        if content != self.content:
            return f"{self.path} was overwritten ({len(content)} bytes now, {len(self.content)} before)"
        if mtime != self.mtime_ns:
            return f"{self.path} was written (mtime changed)"
        return ""


def plant_symlinks(folder: Path, outside: Path, names: Sequence[str] = PLANTED) -> dict[str, Target]:
    """Symbolic links ``folder/<name>`` to regular files ``outside/<name>.target``; returns the targets."""
    targets = {}
    for name in names:
        target = Target.make(outside / f"{name}.target", name)
        link = folder / name
        if os.path.lexists(link):
            os.unlink(link)
        os.symlink(target.path, link)
        targets[name] = target
    return targets


def tampered_plan_file(plan: Any, kind: str) -> str:
    """``plan.yaml`` tampered with: ``runs`` (``runs: [1, 2]``, fingerprint intact), ``plan`` (``plan: [1, 2]``,
    fingerprint intact) or ``plan-fingerprint`` (``plan: [1, 2]`` and a fingerprint that is not the plan's)."""
    if kind == "runs":
        return plan_file_text(plan_document(plan, runs=[1, 2]))
    if kind == "plan":
        return plan_file_text(plan_document(plan, runs=[run_entry(1)], plan_value=[1, 2]))
    if kind == "plan-fingerprint":
        return plan_file_text(plan_document(plan, runs=[run_entry(1)], plan_value=[1, 2], fingerprint="0" * 64))
    raise ValueError(kind)


def long_field_csv(plan: Any, *, size: int = 200_000) -> str:
    """``trials.csv`` of ``plan`` whose first row's ``reason`` is ``size`` characters (csv's own limit: 131072)."""
    from rollflap_ros.campaign import CSV_FIELDS

    rows = trial_rows(plan)
    rows[1][CSV_FIELDS.index("reason")] = "r" * size
    return csv_text(rows)


# ------------------------------------------------------------------------------------------------------ MCAP

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
ROLL_STATE = "rollflap_ros/msg/RollState"
RATE_HZ = 500.0
EPOCH_NS = 1_700_000_000 * 10**9


def u16(v: int) -> bytes:
    return struct.pack("<H", v)


def u32(v: int) -> bytes:
    return struct.pack("<I", v)


def u64(v: int) -> bytes:
    return struct.pack("<Q", v)


def string(text: str) -> bytes:
    data = text.encode()
    return u32(len(data)) + data


def record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def header_record(profile: str = "ros2", library: str = "hostile_files") -> bytes:
    return record(OP_HEADER, string(profile) + string(library))


def schema_record(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(OP_SCHEMA, u16(schema_id) + string(name) + string(encoding) + u32(len(data)) + data)


def channel_record(channel_id: int, schema_id: int, topic: str, message_encoding: str = "cdr",
                   metadata: dict[str, str] | None = None) -> bytes:
    entries = b"".join(string(k) + string(v) for k, v in (metadata or {}).items())
    return record(OP_CHANNEL, u16(channel_id) + u16(schema_id) + string(topic) + string(message_encoding)
                  + u32(len(entries)) + entries)


def message_record(channel_id: int, sequence: int, log_time: int, publish_time: int, data: bytes) -> bytes:
    return record(OP_MESSAGE, u16(channel_id) + u32(sequence) + u64(log_time) + u64(publish_time) + data)


def metadata_record(name: str, metadata: dict[str, str]) -> bytes:
    entries = b"".join(string(k) + string(v) for k, v in metadata.items())
    return record(OP_METADATA, string(name) + u32(len(entries)) + entries)


def chunk_record(records: bytes, *, compression: str = "", compressed: bytes | None = None,
                 uncompressed_size: int | None = None, start: int = EPOCH_NS, end: int = EPOCH_NS) -> bytes:
    """A Chunk record of ``records`` (compressed as ``compression`` unless ``compressed`` is given), declaring
    ``uncompressed_size`` (default: the true size) and no CRC."""
    if compressed is None:
        compressed = compress(records, compression)
    size = len(records) if uncompressed_size is None else uncompressed_size
    return record(OP_CHUNK, u64(start) + u64(end) + u64(size) + u32(0) + string(compression) + u64(len(compressed))
                  + compressed)


def data_end_record() -> bytes:
    return record(OP_DATA_END, u32(0))


def footer_record() -> bytes:
    return record(OP_FOOTER, u64(0) + u64(0) + u32(0))


def compress(data: bytes, compression: str) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor().compress(data)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress(data)
    raise ValueError(compression)


def decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=min(size, 64 << 20))
    import lz4.frame

    return lz4.frame.decompress(data)


@functools.lru_cache(maxsize=None)
def roll_state_definition(*, without: str = "") -> str:
    """The RollState ``ros2msg`` schema text (the package's ``message_definition``), a field line removed if
    ``without`` names one."""
    from rollflap_ros.recording import message_definition

    text = message_definition(ROLL_STATE)
    if without:
        lines = text.split("\n")
        kept = [line for line in lines if line.strip() != f"float64 {without}"]
        assert len(kept) == len(lines) - 1, without
        text = "\n".join(kept)
    return text


@functools.lru_cache(maxsize=None)
def _encoder(without: str = ""):
    from mcap_ros2._dynamic import serialize_dynamic

    return serialize_dynamic(ROLL_STATE, roll_state_definition(without=without))[ROLL_STATE]


@functools.lru_cache(maxsize=None)
def flight(n_strokes: int = 4) -> tuple[dict[str, float], ...]:
    """``n_strokes`` strokes of the eq.-6 truth of tests/model/test_identify.py (C* = 1.6, I* = 0.12), measured
    as the rig would (encoder counts, noise, a roll bias) on a 500 Hz clock: ``rollflap identify`` fits it."""
    model_tests = str(Path(__file__).resolve().parents[1] / "model")
    if model_tests not in sys.path:
        sys.path.insert(0, model_tests)
    from test_identify import TRUE_C, TRUE_I, measured, paper_flight, random_moves

    rec = measured(paper_flight(random_moves(n_strokes, seed=31), c_star=TRUE_C, i_star=TRUE_I), seed=32)
    return tuple({"t": float(rec.t[k]), "roll": float(rec.roll[k]), "roll_rate": float(rec.roll_rate[k]),
                  "wing_right": float(rec.wing_right[k]), "wing_left": float(rec.wing_left[k])}
                 for k in range(rec.t.size))


def roll_state_message(sample: dict[str, float], *, without: str = "") -> bytes:
    ns = EPOCH_NS + int(round(sample["t"] * 1e9))
    message = {"header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": "base_link"},
               "roll_rate": sample["roll_rate"], "wing_right": sample["wing_right"],
               "wing_left": sample["wing_left"], "source": "sim"}
    if without != "roll":
        message["roll"] = sample["roll"]
    return _encoder(without)(message)


PARAMETERS = {"planner": {"c_star": "1.0", "i_star": "0.0", "u_star": "0.0", "profile": "triangular"},
              "sim": {"c_star": "1.0", "physics_rate": "5000.0"}}


@functools.lru_cache(maxsize=None)
def roll_state_recording(*, compression: str = "zstd", chunk_size: int = 4096, chunked: bool = True,
                         n_strokes: int = 4, finished: bool = True, without: str = "") -> bytes:
    """A valid recording of /roll_state (RollState, the package's definition) with the parameter metadata
    ``rollflap record`` writes, made with ``mcap.writer.Writer``: several chunks of ``compression`` (``zstd``,
    ``lz4`` or ``""``), or none (``chunked`` False); ``finished`` False cuts it after its last message (no summary,
    as a recorder killed mid-run leaves it); ``without`` drops a field from the schema and the messages."""
    from mcap.writer import CompressionType, Writer

    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
    buffer = io.BytesIO()
    writer = Writer(buffer, chunk_size=chunk_size, compression=kinds[compression], use_chunking=chunked)
    writer.start(profile="ros2", library="hostile_files")
    schema = writer.register_schema(name=ROLL_STATE, encoding="ros2msg",
                                    data=roll_state_definition(without=without).encode())
    channel = writer.register_channel(topic="/roll_state", message_encoding="cdr", schema_id=schema,
                                      metadata={"offered_qos_profiles": "", "topic_type_hash": ""})
    for k, sample in enumerate(flight(n_strokes)):
        ns = EPOCH_NS + int(round(sample["t"] * 1e9))
        writer.add_message(channel_id=channel, log_time=ns + 300_000, publish_time=ns, sequence=k,
                           data=roll_state_message(sample, without=without))
    if not finished:
        writer.finish()
        data = buffer.getvalue()
        cut = next(r.offset for r in records_of(data) if r.opcode == OP_DATA_END)
        return data[:cut]
    writer.add_metadata("rosbag2", {"ROS_DISTRO": "jazzy"})
    for node, values in PARAMETERS.items():
        writer.add_metadata(f"rollflap_ros/parameters/{node}", values)
    writer.finish()
    return buffer.getvalue()


def _preamble(*, schema_text: str | None = None) -> bytes:
    text = roll_state_definition() if schema_text is None else schema_text
    return (MAGIC + header_record() + schema_record(1, ROLL_STATE, "ros2msg", text.encode())
            + channel_record(1, 1, "/roll_state"))


def _messages(n_strokes: int = 4) -> bytes:
    out = []
    for k, sample in enumerate(flight(n_strokes)):
        ns = EPOCH_NS + int(round(sample["t"] * 1e9))
        out.append(message_record(1, k, ns + 300_000, ns, roll_state_message(sample)))
    return b"".join(out)


def _closing() -> bytes:
    return data_end_record() + footer_record() + MAGIC


@functools.lru_cache(maxsize=4)
def zeros_zstd(size: int, *, sized: bool = True) -> bytes:
    """``size`` zero bytes as one zstd frame that declares its content size (``sized``) or not, compressed by
    streaming (4 MiB at a time at level 1: 3 GiB takes under a second and never holds more than 4 MiB of input)."""
    import zstandard

    buffer = io.BytesIO()
    writer = zstandard.ZstdCompressor(level=1, write_content_size=sized).stream_writer(
        buffer, size=size if sized else -1, closefd=False)
    block = bytes(4 << 20)
    left = size
    while left:
        step = min(left, len(block))
        writer.write(block if step == len(block) else block[:step])
        left -= step
    writer.flush(zstandard.FLUSH_FRAME)
    return buffer.getvalue()


ZSTD_BOMB_SIZE = 3 << 30     # 3 GiB of zeros in one chunk
ZSTD_BOMB_FILE = 384 << 10   # the file: ~384 KB


@functools.lru_cache(maxsize=None)
def zstd_bomb_recording(*, declared: int | None = None, size: int = ZSTD_BOMB_SIZE, sized: bool = True) -> bytes:
    """A ~384 KB recording: a valid uncompressed chunk of RollState messages (padding it to the issue's size), then a
    zstd chunk whose frame holds ``size`` (3 GiB) zeros and which declares them (``declared``: another declared
    size; ``sized`` False: the frame itself does not say how much it holds)."""
    bomb = zeros_zstd(size, sized=sized)
    head = _preamble()
    overhead = len(head) + 2 * (9 + 8 * 3 + 4 + 4 + 8) + len("zstd") + len(bomb) + len(_closing())
    messages = _messages(40)
    records = records_of(messages, 0)
    room = ZSTD_BOMB_FILE - overhead
    cut = max(r.end for r in records if r.end <= room)
    messages = messages[:cut]
    data = (head + chunk_record(messages, compression="")
            + chunk_record(b"", compression="zstd", compressed=bomb,
                           uncompressed_size=size if declared is None else declared)
            + _closing())
    return data


def declared_huge_recording(size: int = 1 << 62) -> bytes:
    """A small recording whose one (uncompressed, lz4 or zstd) chunk declares ``size`` bytes uncompressed."""
    messages = _messages(1)
    return _preamble() + chunk_record(messages, compression="zstd", uncompressed_size=size) + _closing()


SCHEMA_NAME_BOMB_BYTES = 77


def schema_name_bomb() -> bytes:
    """77 bytes: the magic, a header record, and a schema record whose name length reads 0xFFFFFFF0 (4 GiB)."""
    head = MAGIC + header_record(profile="ros2", library="")
    rest = SCHEMA_NAME_BOMB_BYTES - len(head) - 9
    body = u16(1) + u32(0xFFFFFFF0) + b"rollflap_ros/msg/RollState"
    body += b"\0" * (rest - len(body))
    data = head + struct.pack("<BQ", OP_SCHEMA, len(body)) + body
    assert len(data) == SCHEMA_NAME_BOMB_BYTES and struct.unpack_from("<I", data, len(head) + 9 + 2)[0] == 0xFFFFFFF0
    return data


def unknown_compression_recording(compression: str = "brotli") -> bytes:
    """A recording whose one chunk names a compression no reader knows."""
    messages = _messages(1)
    return _preamble() + chunk_record(messages, compression=compression, compressed=messages) + _closing()


def rollless_recording() -> bytes:
    """A valid recording whose RollState schema (and messages) have no ``roll`` field."""
    return roll_state_recording(without="roll")


# ------------------------------------------------------------------------------------------ record-level helpers

@dataclass(frozen=True)
class Record:
    """A record of an MCAP file: where it starts, its opcode, the length it declares, and where its body is."""

    offset: int
    opcode: int
    length: int

    @property
    def body(self) -> int:
        return self.offset + 9

    @property
    def end(self) -> int:
        return self.body + self.length


def records_of(data: bytes, start: int = len(MAGIC), end: int | None = None) -> list[Record]:
    """The records from ``start`` up to ``end`` (the file's end), as far as their lengths hold."""
    end = len(data) if end is None else end
    out, at = [], start
    while at + 9 <= end:
        opcode, length = struct.unpack_from("<BQ", data, at)
        if at + 9 + length > end:
            break
        out.append(Record(at, opcode, length))
        if opcode == OP_FOOTER:
            break
        at += 9 + length
    return out


def _string_fields(data: bytes, at: int, count: int) -> list[tuple[int, int]]:
    """The (offset, 4) of ``count`` consecutive length-prefixed strings starting at ``at``."""
    out = []
    for _ in range(count):
        if at + 4 > len(data):
            break
        out.append((at, 4))
        at += 4 + struct.unpack_from("<I", data, at)[0]
    return out


def length_fields(data: bytes) -> list[tuple[int, int]]:
    """(offset, width) of every length field of ``data`` a reader trusts: each record's u64 length, and inside
    headers, schemas, channels, metadata and chunks their string, map and byte-array lengths and a chunk's
    declared uncompressed size (and the same inside uncompressed chunks)."""
    out: list[tuple[int, int]] = []

    def walk(records: list[Record]) -> None:
        for rec in records:
            out.append((rec.offset + 1, 8))
            b = rec.body
            if rec.opcode == OP_HEADER:
                out.extend(_string_fields(data, b, 2))
            elif rec.opcode == OP_SCHEMA:
                fields = _string_fields(data, b + 2, 3)  # name, encoding, data (u32-prefixed bytes)
                out.extend(fields)
            elif rec.opcode == OP_CHANNEL:
                out.extend(_string_fields(data, b + 4, 3))  # topic, message encoding, metadata map
            elif rec.opcode == OP_METADATA:
                out.extend(_string_fields(data, b, 2))  # name, map
            elif rec.opcode == OP_CHUNK and rec.length >= 32:
                out.append((b + 16, 8))  # uncompressed size
                out.append((b + 28, 4))  # compression length
                (n,) = struct.unpack_from("<I", data, b + 28)
                at = b + 32 + n
                if at + 8 <= rec.end:
                    out.append((at, 8))  # records length
                    if data[b + 32:b + 32 + n] == b"":
                        walk(records_of(data, at + 8, rec.end))

    walk(records_of(data))
    return out


def chunks_of(data: bytes) -> list[Record]:
    return [r for r in records_of(data) if r.opcode == OP_CHUNK]


def chunk_parts(data: bytes, chunk: Record) -> tuple[int, str, bytes]:
    """(declared uncompressed size, compression, compressed records) of a chunk record."""
    b = chunk.body
    (size,) = struct.unpack_from("<Q", data, b + 16)
    (n,) = struct.unpack_from("<I", data, b + 28)
    compression = data[b + 32:b + 32 + n].decode()
    (m,) = struct.unpack_from("<Q", data, b + 32 + n)
    return size, compression, data[b + 40 + n:b + 40 + n + m]


def rechunk(data: bytes, chunk: Record, *, compression: str | None = None, declared: int | None = None,
            extra_zeros: int = 0, declared_factor: float | None = None) -> bytes:
    """``data`` with ``chunk`` rebuilt: its records recompressed as ``compression`` (default: as it was), followed
    by ``extra_zeros`` zero bytes (zstd: streamed), declaring ``declared`` (or the true size x ``declared_factor``,
    or the true size). Offsets after the chunk shift: the summary no longer points where it should."""
    size, old, compressed = chunk_parts(data, chunk)
    records = decompress(compressed, old, size)
    compression = old if compression is None else compression
    true_size = len(records) + extra_zeros
    if extra_zeros and compression == "zstd":
        import zstandard

        buffer = io.BytesIO()
        writer = zstandard.ZstdCompressor(level=1).stream_writer(buffer, size=true_size, closefd=False)
        writer.write(records)
        left, block = extra_zeros, bytes(1 << 22)
        while left:
            step = min(left, len(block))
            writer.write(block[:step])
            left -= step
        writer.flush(zstandard.FLUSH_FRAME)
        new = buffer.getvalue()
    else:
        new = compress(records + bytes(extra_zeros), compression)
    if declared is None:
        declared = int(true_size * declared_factor) if declared_factor is not None else true_size
    start, end = struct.unpack_from("<QQ", data, chunk.body)
    rebuilt = chunk_record(b"", compression=compression, compressed=new, uncompressed_size=declared, start=start,
                           end=end)
    return data[:chunk.offset] + rebuilt + data[chunk.end:]


def with_compression(data: bytes, chunk: Record, compression: str) -> bytes:
    """``data`` with ``chunk``'s compression string replaced (its compressed bytes and declared size kept)."""
    size, _, compressed = chunk_parts(data, chunk)
    start, end = struct.unpack_from("<QQ", data, chunk.body)
    rebuilt = chunk_record(b"", compression=compression, compressed=compressed, uncompressed_size=size, start=start,
                           end=end)
    return data[:chunk.offset] + rebuilt + data[chunk.end:]


def write(path: Path, content: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, str):
        path.write_text(content, encoding="utf-8")
    else:
        path.write_bytes(content)
    return path
