"""Reading a file a user names: a regular file of bounded size, opened without blocking.

A FIFO, a device (``/dev/zero``), a socket or a folder is refused before a byte is read, and so is a file larger
than the bound of its kind; a symbolic link is followed to what it names, which must itself be a regular file.
"""
from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

from .errors import FileRefused

__all__ = ["open_regular", "read_bytes", "read_text"]


def _size_text(n: int) -> str:
    return f"{n} bytes"


def open_regular(*, path: str | os.PathLike[str], max_bytes: int, what: str) -> BinaryIO:
    """Open ``path`` for reading in binary mode, after checking that it is a regular file of at most ``max_bytes``.

    Parameters
    ----------
    path : path-like
        The file.
    max_bytes : int
        The largest file accepted [bytes].
    what : str
        What the file is, for the message (``"the plan"``, ``"the recording"``).

    Returns
    -------
    BinaryIO
        The open file (the caller closes it), positioned at its start.

    Raises
    ------
    FileRefused
        The file cannot be opened, is not a regular file, or is larger than ``max_bytes``.
    """
    try:
        # O_NONBLOCK: opening a FIFO that nobody writes would otherwise block the caller for ever.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as error:
        raise FileRefused(f"cannot read {what} {path}: {error.strerror or type(error).__name__}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = "a folder" if stat.S_ISDIR(info.st_mode) else "a FIFO" if stat.S_ISFIFO(info.st_mode) else \
                "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode) else "not a regular file"
            raise FileRefused(f"cannot read {what} {path}: {kind}, not a regular file")
        if info.st_size > max_bytes:
            raise FileRefused(f"cannot read {what} {path}: {_size_text(info.st_size)}; {what} has at most "
                              f"{_size_text(max_bytes)}")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(*, path: str | os.PathLike[str], max_bytes: int, what: str) -> bytes:
    """The whole content of the regular file ``path``, of at most ``max_bytes`` (see :func:`open_regular`).

    A file that grows past the bound while it is read is refused too.
    """
    with open_regular(path=path, max_bytes=max_bytes, what=what) as stream:
        data = stream.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise FileRefused(f"cannot read {what} {path}: more than {_size_text(max_bytes)}")
    return data


def read_text(*, path: str | os.PathLike[str], max_bytes: int, what: str) -> str:
    """The content of the regular file ``path`` as UTF-8 text (see :func:`read_bytes`).

    Raises
    ------
    FileRefused
        As :func:`read_bytes`, or the content is not UTF-8 (the message gives the byte offset, not the byte).
    """
    data = read_bytes(path=path, max_bytes=max_bytes, what=what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise FileRefused(f"cannot read {what} {Path(path)}: not UTF-8 text (byte {error.start})") from None
