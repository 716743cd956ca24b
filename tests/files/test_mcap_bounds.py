"""rollflap_ros.files.mcap_bounds: the structure of an MCAP file checked before a reader allocates for it.

Valid files are written by the ``mcap`` library's own writer (every compression), so the check is tested against
an independent implementation of the format; hostile files are built record by record from the MCAP
specification (opcode u8, length u64, little-endian fields).
"""
from __future__ import annotations

import io
import struct
import tracemalloc

import pytest
import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from rollflap_ros.files import FileRefused
from rollflap_ros.files.mcap_bounds import (CHUNK_FLOOR_BYTES, CHUNK_RATIO, MAGIC, MAX_CHUNK_BYTES, BoundedStream,
                                            check_mcap, chunk_bound, open_mcap)

N = 3000


def _valid(compression: CompressionType, chunk_size: int = 1024 * 1024) -> bytes:
    out = io.BytesIO()
    writer = Writer(out, compression=compression, chunk_size=chunk_size)
    writer.start("ros2", "test")
    schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    channel = writer.register_channel("/t", "cdr", schema)
    for i in range(N):
        text = f"sample {i}".encode() + b"\x00"
        writer.add_message(channel, log_time=i, publish_time=i, sequence=i,
                           data=b"\x00\x01\x00\x00" + struct.pack("<I", len(text)) + text)
    writer.add_metadata("m", {"k": "v"})
    writer.finish()
    return out.getvalue()


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(text: bytes) -> bytes:
    return struct.pack("<I", len(text)) + text


def _chunk(*, declared: int, compression: bytes, data: bytes) -> bytes:
    return _record(0x06, struct.pack("<QQQI", 0, 0, declared, 0) + _string(compression)
                   + struct.pack("<Q", len(data)) + data)


HEADER = _record(0x01, _string(b"ros2") + _string(b"hostile"))


def _file(tmp_path, name: str, data: bytes):
    path = tmp_path / name
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD, CompressionType.LZ4])
def test_files_the_mcap_writer_makes_pass_and_read_whole(tmp_path, compression):
    data = _valid(compression, chunk_size=16 * 1024)
    path = _file(tmp_path, "ok.mcap", data)
    layout = check_mcap(stream=io.BytesIO(data), size=len(data), source="ok.mcap")
    assert layout.complete and layout.chunks > 3
    with open_mcap(path=path) as stream:
        reader = make_reader(stream)
        assert sum(1 for _ in reader.iter_messages()) == N
        assert [m.name for m in reader.iter_metadata()] == ["m"]


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD])
def test_a_file_cut_anywhere_passes_up_to_its_last_whole_record(tmp_path, compression):
    data = _valid(compression, chunk_size=16 * 1024)
    for cut in range(len(MAGIC), len(data), max(1, len(data) // 37)):
        layout = check_mcap(stream=io.BytesIO(data[:cut]), size=cut, source="cut.mcap")
        assert not layout.complete


@pytest.mark.parametrize("data, message", [
    (b"", r"is empty \(0 bytes\)"),
    (b"PK\x03\x04 not a recording", "does not start with the MCAP magic"),
    (MAGIC + HEADER + _chunk(declared=10, compression=b"brotli", data=b"0" * 10) + MAGIC,
     r"unknown compression \(a string of 6 characters\)"),
    (MAGIC + HEADER + _chunk(declared=3_200_000_000, compression=b"zstd", data=zstandard.compress(b"\x00" * 1000))
     + MAGIC, "declares 3200000000 bytes uncompressed; a chunk of this file may hold at most"),
    (MAGIC + HEADER + _chunk(declared=10, compression=b"zstd", data=zstandard.compress(b"\x00" * 1000)) + MAGIC,
     "declares 10 bytes uncompressed and holds 1000"),
    (MAGIC + HEADER + _chunk(declared=10, compression=b"zstd", data=b"not zstd at all") + MAGIC,
     r"corrupt zstd data"),
    (MAGIC + HEADER + _chunk(declared=10, compression=b"lz4", data=b"not lz4 at all") + MAGIC, r"corrupt lz4 data"),
    (MAGIC + HEADER + _record(0x06, struct.pack("<QQQI", 0, 0, 5, 0) + _string(b"") + struct.pack("<Q", 1 << 40)
                              + b"12345") + MAGIC, r"declares 1099511627776 bytes of records and holds 5"),
    (MAGIC + HEADER + _record(0x06, struct.pack("<QQQI", 0, 0, 5, 0) + struct.pack("<I", 0xFFFFFFF0)) + MAGIC,
     "a string of 4294967280 bytes runs past its record"),
    (MAGIC + HEADER + _record(0x08, struct.pack("<QQQQ", 0, 0, 8, 40) + b"\x00" * 40) + MAGIC,
     r"the chunk index at byte \d+ points at no chunk \(byte 8\)"),
])
def test_malformed_files_are_refused_with_the_file_and_the_offset(tmp_path, data, message):
    path = _file(tmp_path, "bad.mcap", data)
    with pytest.raises(FileRefused, match=message) as error:
        open_mcap(path=path).close()
    assert str(error.value).startswith(str(path)) and len(str(error.value)) < 300


def test_a_zstd_bomb_is_refused_while_it_is_measured_not_after_it_is_decompressed(tmp_path):
    # 2 GiB of zeros in a frame that does not declare its size, in a chunk that declares a size within the bound:
    # only decompressing tells the truth, and that is done in 1 MiB steps.
    compressor = zstandard.ZstdCompressor(level=1, write_content_size=False)
    out = io.BytesIO()
    with compressor.stream_writer(out, closefd=False) as stream:
        block = b"\x00" * (1 << 24)
        for _ in range(128):
            stream.write(block)
    bomb = out.getvalue()
    data = MAGIC + HEADER + _chunk(declared=1000, compression=b"zstd", data=bomb) + MAGIC
    path = _file(tmp_path, "bomb.mcap", data)
    tracemalloc.start()
    try:
        with pytest.raises(FileRefused, match=f"decompresses to more than {chunk_bound(file_size=len(data))}"):
            open_mcap(path=path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 3 * len(data) + 8 * (1 << 20), peak


def test_a_declared_frame_size_beyond_the_bound_is_refused_before_decompressing(tmp_path):
    frame = zstandard.ZstdCompressor(write_content_size=True).compress(b"\x00" * (CHUNK_FLOOR_BYTES + 1))
    data = MAGIC + HEADER + _chunk(declared=100, compression=b"zstd", data=frame) + MAGIC
    with pytest.raises(FileRefused, match=f"a zstd frame declares {CHUNK_FLOOR_BYTES + 1} bytes"):
        open_mcap(path=_file(tmp_path, "frame.mcap", data))


def test_the_chunk_bound_is_relative_to_the_file_with_a_floor_and_a_ceiling():
    assert chunk_bound(file_size=0) == CHUNK_FLOOR_BYTES
    assert chunk_bound(file_size=1 << 20) == CHUNK_RATIO << 20
    assert chunk_bound(file_size=1 << 30) == MAX_CHUNK_BYTES


def test_a_length_field_of_4_gib_reads_at_most_the_file(tmp_path):
    # A schema record whose name claims 0xFFFFFFF0 bytes: the reader's read(n) would allocate n before reading.
    schema = _record(0x03, struct.pack("<H", 1) + struct.pack("<I", 0xFFFFFFF0) + b"abc")
    data = MAGIC + HEADER + schema + b"\x00" * 10
    path = _file(tmp_path, "schema.mcap", data)
    stream = BoundedStream(open(path, "rb"), len(data))
    assert stream.read(1 << 40) == data and stream.read(10) == b""
    stream.seek(5)
    assert stream.read(-1) == data[5:]
    stream.close()
    tracemalloc.start()
    try:
        with open_mcap(path=path) as stream:
            with pytest.raises(Exception):  # noqa: B017 - the mcap library's own error for a cut record
                list(make_reader(stream).iter_messages())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20, peak
