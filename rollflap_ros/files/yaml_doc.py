"""YAML a user hands the package, read strictly: no aliases, no tags, no duplicate keys, no deep nesting.

PyYAML's ``safe_load`` builds whatever the document describes: a few hundred bytes of nested aliases expand to
gigabytes, a deep nesting overflows the stack, and a repeated key silently keeps the last value. The loader here
refuses all three while it composes the document, before anything is built, so the work and the memory are
bounded by the file's size. Error messages name the file, the line and the column (and a key when there is one),
and never quote the document.
"""
from __future__ import annotations

import re
from typing import Any

import yaml

from .errors import FileRefused, shown

__all__ = ["MAX_DEPTH", "dump_yaml", "load_yaml", "yaml_error_text"]

# The deepest nesting accepted, counting every level down to a value (``a: {b: [c]}`` is 4 deep): a campaign's
# plan.yaml is 6 deep, a calibration 5.
MAX_DEPTH = 32


def yaml_error_text(error: yaml.YAMLError) -> str:
    """Where and what a PyYAML error is, without the text around it (PyYAML's message quotes the line)."""
    mark = getattr(error, "problem_mark", None) or getattr(error, "context_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    problem = getattr(error, "problem", None) or ""
    # Quoted parts of the problem are text from the file (a character, an alias, a tag): leave them out.
    problem = re.sub(r"'[^']*'|\"[^\"]*\"", "...", problem)
    return f"not valid YAML ({type(error).__name__}{where}{': ' + problem if problem else ''})"


def _where(node_or_event: Any) -> str:
    mark = node_or_event.start_mark
    return f"line {mark.line + 1}, column {mark.column + 1}"


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses aliases, merge keys, duplicate keys and nesting deeper than :data:`MAX_DEPTH`."""

    source = "the file"
    max_depth = MAX_DEPTH

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            raise FileRefused(f"{self.source}, {_where(self.peek_event())}: an alias (*name); this file takes no "
                              "anchors or aliases")
        if getattr(self.peek_event(), "tag", None) is not None:
            raise FileRefused(f"{self.source}, {_where(self.peek_event())}: a tag (!name); this file takes none, "
                              "its values are plain")
        self._depth += 1
        try:
            if self._depth > self.max_depth:
                raise FileRefused(f"{self.source}, {_where(self.peek_event())}: nested more than {self.max_depth} "
                                  "deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_object(self, node: Any, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep=deep)
        except (FileRefused, yaml.YAMLError):
            raise
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as error:
            # A value that resolves to a type it does not make (an implicit timestamp 2001-13-45): PyYAML's
            # message may quote it, so only its kind is told.
            kind = node.tag.rsplit(":", 1)[-1]
            raise FileRefused(f"{self.source}, {_where(node)}: a value that does not read as a {kind} "
                              f"({type(error).__name__})") from None

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if not isinstance(node, yaml.MappingNode):
            raise FileRefused(f"{self.source}, {_where(node)}: a mapping was expected")
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                raise FileRefused(f"{self.source}, {_where(key_node)}: a merge key (<<); this file takes none")
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node)
            except TypeError:
                raise FileRefused(f"{self.source}, {_where(key_node)}: a key must be a plain value, got a "
                                  f"{type(key).__name__}") from None
            if first is not key_node:
                raise FileRefused(f"{self.source}, {_where(key_node)}: key {shown(key)} given twice (first at "
                                  f"{_where(first)})")
        return super().construct_mapping(node, deep=deep)


def load_yaml(*, text: str, source: str, max_depth: int = MAX_DEPTH) -> Any:
    """Parse one YAML document strictly (safe types only; see the module docstring).

    Parameters
    ----------
    text : str
        The document.
    source : str
        What to call it in messages (its path).
    max_depth : int
        The deepest nesting accepted, counting every level down to a value (``a: {b: [c]}`` is 4 deep).

    Returns
    -------
    Any
        The document's value (None for an empty document).

    Raises
    ------
    FileRefused
        Not YAML (with line and column), a non-printable character, more than one document, an alias or merge key,
        a tag (``!!float``, ``!!python/...``), a key given twice, a non-scalar key, nesting deeper than
        ``max_depth``, or a plain value that does not read as the type it resolves to (``2001-13-45``).
    """
    loader = None
    try:
        loader = _StrictLoader(text)  # PyYAML refuses a non-printable character here already
        loader.source, loader.max_depth = source, max_depth
        return loader.get_single_data()
    except FileRefused:
        raise
    except yaml.reader.ReaderError as error:
        raise FileRefused(f"{source}: not valid YAML (a non-printable character at character {error.position})") \
            from None
    except yaml.YAMLError as error:
        raise FileRefused(f"{source}: {yaml_error_text(error)}") from None
    except RecursionError:  # cannot happen within max_depth; kept so that no input ends in a traceback
        raise FileRefused(f"{source}: nested too deep") from None
    finally:
        if loader is not None:
            loader.dispose()


class _PlainDumper(yaml.SafeDumper):
    """SafeDumper that writes a value seen twice in full instead of as an anchor and an alias."""

    def ignore_aliases(self, data: Any) -> bool:  # noqa: ARG002 - PyYAML's signature
        return True


def dump_yaml(data: Any) -> str:
    """``data`` as YAML that :func:`load_yaml` reads back: safe types, keys in their order, no anchors or aliases."""
    return yaml.dump(data, Dumper=_PlainDumper, sort_keys=False, allow_unicode=True)
