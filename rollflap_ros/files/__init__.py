"""Files in and out: the one way the package reads a file a user hands it and the one way it writes one.

* :mod:`.reading`: a regular file of bounded size, opened without blocking (:func:`~.reading.read_bytes`,
  :func:`~.reading.read_text`, :func:`~.reading.open_regular`);
* :mod:`.yaml_doc`: YAML without aliases, duplicate keys or deep nesting (:func:`~.yaml_doc.load_yaml`);
* :mod:`.mcap_bounds`: the structure of an MCAP file checked before a reader allocates for it
  (:func:`~.mcap_bounds.check_mcap`);
* :mod:`.writing`: outputs created without following a symbolic link, never replacing a file unless asked
  (:func:`~.writing.write_file`, :func:`~.writing.create_file`, :func:`~.writing.check_output`).

Every refusal is a :class:`FileRefused` (a ``ValueError``): its message names the file and, where there is one, the
line and the key, and never quotes the file's content.
"""
from __future__ import annotations

from .errors import FileRefused

__all__ = ["FileRefused"]
