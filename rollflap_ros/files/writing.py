"""Writing an output: never through a symbolic link, never over an existing file unless asked.

Every file the package writes goes through :func:`write_file` (whole files: written to a temporary file created
exclusively in the target's folder, then moved into place, so that a crash leaves the old file or the new one) or
:func:`create_file` (a file written as it grows, e.g. a recording: created exclusively, so that a planted link or an
existing file is never opened). An existing output is replaced only with ``overwrite`` (the command line's
``--overwrite``), and only when it is a regular file: a symbolic link, even a dangling one, is refused whatever
``overwrite`` says, so that a planted link never redirects a write.
"""
from __future__ import annotations

import errno
import os
import stat
import tempfile
from pathlib import Path
from typing import Any, BinaryIO

from .errors import FileRefused

__all__ = ["check_output", "create_file", "write_figure", "write_file"]

_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


def check_output(*, path: str | os.PathLike[str], overwrite: bool, what: str = "output") -> Path:
    """Check that ``path`` may be written, and return it.

    Parameters
    ----------
    path : path-like
        The file to write.
    overwrite : bool
        Whether an existing regular file may be replaced.
    what : str
        What the file is, for the message.

    Raises
    ------
    FileRefused
        ``path`` is a symbolic link (dangling or not), a folder or another non-regular file; exists and
        ``overwrite`` is false (the message says to give ``--overwrite``); or its folder does not exist.
    """
    path = Path(path)
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        info = None
    except OSError as error:
        raise FileRefused(f"cannot write {what} {path}: {error.strerror}") from None
    if info is not None:
        if stat.S_ISLNK(info.st_mode):
            raise FileRefused(f"{what} {path} is a symbolic link; refusing to write through or replace it")
        if stat.S_ISDIR(info.st_mode):
            raise FileRefused(f"{what} {path} is a folder; give a file name")
        if not stat.S_ISREG(info.st_mode):
            raise FileRefused(f"{what} {path} exists and is not a regular file")
        if not overwrite:
            raise FileRefused(f"{what} {path} exists (give --overwrite to replace it)")
    parent = path.parent
    if not parent.is_dir():
        raise FileRefused(f"cannot write {what} {path}: no folder {parent}")
    return path


def write_file(*, path: str | os.PathLike[str], data: bytes | str, overwrite: bool, what: str = "output") -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically, without following a link (see :func:`check_output`).

    The data goes to a temporary file created exclusively (``O_EXCL``, ``O_NOFOLLOW``) in ``path``'s folder, is
    flushed to disk, and is then moved into place: without ``overwrite`` by a hard link that fails if ``path``
    appeared meanwhile (so that nothing is replaced), with it by a rename that replaces a regular file (a rename
    replaces a link itself, never its target).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    FileRefused
        As :func:`check_output`, or the write failed (the temporary file is removed).
    """
    path = check_output(path=path, overwrite=overwrite, what=what)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")  # O_EXCL | O_NOFOLLOW
    os.fchmod(fd, 0o644)  # mkstemp makes it 0600; an output is as readable as any other file the user writes
    try:
        with os.fdopen(fd, "wb") as stream:
            stream.write(payload)
            stream.flush()
            os.fsync(stream.fileno())
        if overwrite:
            check_output(path=path, overwrite=True, what=what)  # a link planted since the first check
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise FileRefused(f"{what} {path} exists (give --overwrite to replace it)") from None
            os.unlink(tmp)
    except OSError as error:
        raise FileRefused(f"cannot write {what} {path}: {error.strerror or type(error).__name__}") from None
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    return path


def create_file(*, path: str | os.PathLike[str], overwrite: bool, what: str = "output") -> BinaryIO:
    """Create ``path`` for writing as it grows, exclusively (``O_EXCL``, ``O_NOFOLLOW``); the caller closes it.

    With ``overwrite`` an existing regular file is removed first; a symbolic link is refused either way.

    Raises
    ------
    FileRefused
        As :func:`check_output`, or the file appeared (or became a link) between the check and the creation.
    """
    path = check_output(path=path, overwrite=overwrite, what=what)
    if overwrite and os.path.lexists(path):
        os.unlink(path)
    try:
        fd = os.open(path, _CREATE, 0o644)
    except OSError as error:
        if error.errno in (errno.EEXIST, errno.ELOOP):
            raise FileRefused(f"{what} {path} appeared while it was being created; not written") from None
        raise FileRefused(f"cannot write {what} {path}: {error.strerror}") from None
    return os.fdopen(fd, "wb")


def write_figure(*, figure: Any, path: str | os.PathLike[str], overwrite: bool, dpi: int = 110,
                 what: str = "figure") -> Path:
    """Write a matplotlib ``figure`` as PNG to ``path`` through :func:`write_file` (no link followed).

    Parameters
    ----------
    figure : matplotlib.figure.Figure
        The figure; rendered into memory with ``figure.savefig``, then written.
    path : path-like
        The PNG file.
    overwrite : bool
        Whether an existing regular file may be replaced.
    dpi : int
        Resolution [dots per inch].
    """
    import io

    image = io.BytesIO()
    figure.savefig(image, format="png", dpi=dpi)
    return write_file(path=path, data=image.getvalue(), overwrite=overwrite, what=what)
