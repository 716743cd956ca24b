"""The one error of the files room."""
from __future__ import annotations

__all__ = ["FileRefused", "shown"]


class FileRefused(ValueError):
    """A file the package will not read or write; the message names the file and says why."""


def shown(value: object, *, most: int = 40) -> str:
    """``repr(value)`` when it is short, else its type and size: what an error message may show of an input.

    Parameters
    ----------
    value : object
        A value read from a file or a command line.
    most : int
        The longest repr shown [characters].
    """
    text = repr(value)
    if len(text) <= most:
        return text
    size = f" of {len(value)} entries" if isinstance(value, (list, tuple, dict, set)) else \
        f" of {len(value)} characters" if isinstance(value, (str, bytes)) else ""
    return f"a {type(value).__name__}{size}"
