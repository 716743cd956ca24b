"""MCAP recordings checked before a reader allocates for them: record lengths, declared sizes, chunk expansion.

The ``mcap`` reader trusts the lengths a file declares: a 77-byte file whose schema name claims 4 GiB makes it
allocate 4 GiB, and a chunk of a few hundred KiB that declares (and holds) a few GiB of zstd output is
decompressed whole. :func:`open_mcap` opens a recording so that neither can happen:

* the file is a regular file of at most :data:`MAX_RECORDING_BYTES`;
* every read the reader makes is capped at the end of the file (:class:`BoundedStream`), so that no declared
  length makes it allocate more than the file holds;
* one pass over the file's records (:func:`check_mcap`) checks each record's length against the file, and each
  chunk's compression (``""``, ``zstd`` or ``lz4``), its declared uncompressed size and the size it really
  decompresses to (decompressed in bounded steps, never whole) against :func:`chunk_bound`:
  ``min(MAX_CHUNK_BYTES, max(CHUNK_FLOOR_BYTES, CHUNK_RATIO x file size))``; every chunk index must point at a
  chunk that was checked. A reader of the file therefore allocates at most about one file size per record read
  and one chunk bound per chunk decompressed.

A file cut short (its recorder killed) passes the check up to its last whole record; the reader then reads what
is there. Anything else malformed is a :class:`~.errors.FileRefused` naming the file and the byte offset.
"""
from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass
from typing import Any, BinaryIO

from .errors import FileRefused
from .reading import open_regular

__all__ = ["CHUNK_FLOOR_BYTES", "CHUNK_RATIO", "MAX_CHUNK_BYTES", "MAX_RECORDING_BYTES", "BoundedStream",
           "McapLayout", "check_mcap", "chunk_bound", "open_mcap"]

MAGIC = b"\x89MCAP0\r\n"
MAX_RECORDING_BYTES = 4 << 30   # 4 GiB: about ten hours of a rig's default topics
MAX_CHUNK_BYTES = 256 << 20     # the most one chunk may decompress to (rosbag2 and mcap write 0.75-1 MiB chunks)
CHUNK_FLOOR_BYTES = 4 << 20     # a small file's chunk may still decompress to this much
CHUNK_RATIO = 64                # ... or to this multiple of the whole file's size
COMPRESSIONS = ("", "zstd", "lz4")
_CHUNK, _CHUNK_INDEX = 0x06, 0x08
_STEP = 1 << 20                 # decompressed bytes taken per step when a chunk's real size is measured


def chunk_bound(*, file_size: int) -> int:
    """The most a chunk of a file of ``file_size`` bytes may decompress to [bytes]."""
    return min(MAX_CHUNK_BYTES, max(CHUNK_FLOOR_BYTES, CHUNK_RATIO * file_size))


class BoundedStream:
    """A seekable binary file whose reads never ask for more than is left before the file's end.

    ``read(n)`` of a buffered file allocates ``n`` bytes before it reads; a length field of a hostile file can be
    4 GiB. Here ``n`` is first capped at the bytes left, so a read allocates at most the file's size.
    """

    def __init__(self, raw: BinaryIO, size: int) -> None:
        self._raw, self._size = raw, size

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._raw.seek(offset, whence)

    def tell(self) -> int:
        return self._raw.tell()

    def read(self, size: int | None = -1) -> bytes:
        left = max(0, self._size - self._raw.tell())
        return self._raw.read(left if size is None or size < 0 else min(size, left))

    def fileno(self) -> int:
        return self._raw.fileno()

    @property
    def closed(self) -> bool:
        return self._raw.closed

    def close(self) -> None:
        self._raw.close()

    def __enter__(self) -> BoundedStream:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass(frozen=True)
class McapLayout:
    """What :func:`check_mcap` found: ``complete`` (the file ends in a footer and the closing magic), ``chunks``."""

    complete: bool
    chunks: int


def _string(body: bytes, at: int, where: str) -> tuple[str, int]:
    if at + 4 > len(body):
        raise FileRefused(f"{where}: a string runs past its record")
    (n,) = struct.unpack_from("<I", body, at)
    if at + 4 + n > len(body):
        raise FileRefused(f"{where}: a string of {n} bytes runs past its record")
    try:
        return body[at + 4:at + 4 + n].decode("utf-8"), at + 4 + n
    except UnicodeDecodeError:
        raise FileRefused(f"{where}: a string that is not UTF-8") from None


def _decompressed_size(compression: str, data: bytes, bound: int, where: str) -> int:
    """How many bytes ``data`` decompresses to, measured in steps; refused past ``bound`` or when corrupt."""
    if compression == "":
        return len(data)
    try:
        if compression == "zstd":
            import zstandard

            declared = zstandard.frame_content_size(data)
            if declared > bound:
                raise FileRefused(f"{where}: a zstd frame declares {declared} bytes; at most {bound}")
            reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True)
            total = 0
            while True:
                step = reader.read(_STEP)
                if not step:
                    return total
                total += len(step)
                if total > bound:
                    raise FileRefused(f"{where}: decompresses to more than {bound} bytes")
        import lz4.frame

        declared = lz4.frame.get_frame_info(data).get("content_size") or 0
        if declared > bound:
            raise FileRefused(f"{where}: an lz4 frame declares {declared} bytes; at most {bound}")
        decompressor, total, rest = lz4.frame.LZ4FrameDecompressor(), 0, data
        while True:
            step = decompressor.decompress(rest, max_length=_STEP)
            total += len(step)
            if total > bound:
                raise FileRefused(f"{where}: decompresses to more than {bound} bytes")
            if decompressor.eof or (not step and not decompressor.needs_input and not rest):
                return total
            if not step and decompressor.needs_input:
                raise FileRefused(f"{where}: the lz4 data ends early")
            rest = b""
    except FileRefused:
        raise
    except Exception as error:  # noqa: BLE001 - zstandard.ZstdError, RuntimeError (lz4): corrupt data
        raise FileRefused(f"{where}: corrupt {compression} data ({type(error).__name__})") from None


def _check_chunk(body: bytes, offset: int, bound: int, source: str) -> None:
    where = f"{source}: the chunk at byte {offset}"
    if len(body) < 28:
        raise FileRefused(f"{where} is shorter than a chunk's header")
    (uncompressed_size,) = struct.unpack_from("<Q", body, 16)
    compression, at = _string(body, 28, where)
    if compression not in COMPRESSIONS:
        raise FileRefused(f"{where}: unknown compression (a string of {len(compression)} characters); "
                          "recordings use none, zstd or lz4")
    if at + 8 > len(body):
        raise FileRefused(f"{where}: its records run past the chunk")
    (n,) = struct.unpack_from("<Q", body, at)
    data = body[at + 8:]
    if n != len(data):
        raise FileRefused(f"{where}: declares {n} bytes of records and holds {len(data)}")
    if uncompressed_size > bound:
        raise FileRefused(f"{where} declares {uncompressed_size} bytes uncompressed; a chunk of this file may "
                          f"hold at most {bound}")
    actual = _decompressed_size(compression, data, bound, where)
    if actual != uncompressed_size:
        raise FileRefused(f"{where} declares {uncompressed_size} bytes uncompressed and holds {actual}")


def check_mcap(*, stream: BinaryIO, size: int, source: str) -> McapLayout:
    """Check the structure of the MCAP file open as ``stream`` (``size`` bytes) before it is read.

    Parameters
    ----------
    stream : BinaryIO
        The open file, seekable; left at an unspecified position.
    size : int
        Its size [bytes].
    source : str
        What to call it in messages (its path).

    Returns
    -------
    McapLayout

    Raises
    ------
    FileRefused
        Not an MCAP file (empty, or no magic), a chunk with an unknown compression, with records longer than
        itself, declaring more than :func:`chunk_bound` or decompressing to other than it declares, corrupt
        compressed data, or a chunk index that points at no chunk.
    """
    if size == 0:
        raise FileRefused(f"{source} is empty (0 bytes), not an MCAP recording")
    stream.seek(0)
    if stream.read(len(MAGIC)) != MAGIC:
        raise FileRefused(f"{source} is not an MCAP recording (it does not start with the MCAP magic)")
    bound = chunk_bound(file_size=size)
    offset, chunks, indexed, complete = len(MAGIC), {}, [], False
    while offset + 9 <= size:
        stream.seek(offset)
        opcode, length = struct.unpack("<BQ", stream.read(9))
        if length > size - offset - 9:
            break  # cut short: the reader reads up to here
        if opcode in (_CHUNK, _CHUNK_INDEX):
            body = stream.read(length)
            if opcode == _CHUNK:
                _check_chunk(body, offset, bound, source)
                chunks[offset] = length
            elif len(body) >= 36:
                start, chunk_length = struct.unpack_from("<QQ", body, 16)
                indexed.append((offset, start, chunk_length))
        elif opcode == 0x02:  # the footer, then the closing magic
            stream.seek(offset + 9 + length)
            complete = stream.read(len(MAGIC)) == MAGIC
            break
        offset += 9 + length
    for at, start, chunk_length in indexed:
        if chunks.get(start) is None or chunk_length != chunks[start] + 9:
            raise FileRefused(f"{source}: the chunk index at byte {at} points at no chunk (byte {start})")
    return McapLayout(complete=complete, chunks=len(chunks))


def open_mcap(*, path: str | os.PathLike[str]) -> BoundedStream:
    """Open the recording ``path`` for an MCAP reader, once :func:`check_mcap` passed; the caller closes it.

    Raises
    ------
    FileRefused
        Not a regular file, larger than :data:`MAX_RECORDING_BYTES`, or refused by :func:`check_mcap`.
    """
    raw = open_regular(path=path, max_bytes=MAX_RECORDING_BYTES, what="the recording")
    try:
        size = os.fstat(raw.fileno()).st_size
        stream = BoundedStream(raw, size)
        check_mcap(stream=stream, size=size, source=str(path))
        stream.seek(0)
        return stream
    except BaseException:
        raw.close()
        raise
