"""Reading the project's YAML files: ``yaml.safe_load`` with two things refused.

* Anchors and aliases (``&a`` / ``*a``): none of our config files uses them, and a few
  hundred bytes of nested aliases ("billion laughs") expand to gigabytes once a value is
  walked or printed. They are refused while the file is composed, before anything expands.
* Duplicate keys in a mapping: PyYAML keeps the last value silently, so ``name:`` given
  twice would quietly drop the first.

Both are errors with the line and column (:func:`problem`). Everything else is parsed
exactly as ``yaml.safe_load`` parses it (the loader is a :class:`yaml.SafeLoader`).
This module imports nothing of the project, so every package can use it.
"""

from __future__ import annotations

import reprlib
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode

__all__ = ["StrictLoader", "load", "read", "problem", "short_repr", "YAMLFileError"]


class YAMLFileError(ValueError):
    """A YAML file that is missing, unreadable or not valid (strict) YAML; one line naming it."""


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` refusing anchors, aliases and duplicate mapping keys."""

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            kind = "alias" if isinstance(event, yaml.AliasEvent) else "anchor"
            raise ComposerError(None, None, f"YAML {kind} {short_repr(event.anchor, 40)} found: anchors and "
                                "aliases (&name, *name) are not allowed in config files; write the value out",
                                event.start_mark)
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        if isinstance(node, MappingNode):
            first: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = first.setdefault(key, key_node)
                except TypeError:  # an unhashable key: SafeConstructor says so below
                    continue
                if seen is not key_node:
                    raise ConstructorError(None, None, f"duplicate key {short_repr(key, 60)} (first at line "
                                           f"{seen.start_mark.line + 1}, column {seen.start_mark.column + 1})",
                                           key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


def load(text: str) -> Any:
    """Parse ``text`` like ``yaml.safe_load``, with :class:`StrictLoader`.

    Raises
    ------
    yaml.YAMLError
        Invalid YAML, an anchor or alias, or a duplicate key (:func:`problem` says where).
    """
    loader = StrictLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def problem(e: yaml.YAMLError) -> str:
    """One line on what is wrong in a YAML text, with line and column when yaml knows them."""
    if isinstance(e, yaml.reader.ReaderError):  # a character YAML does not allow (binary data)
        return f"{e.reason} at character {e.position}"
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = getattr(e, "problem", None) or getattr(e, "context", None)
    if what is None:
        what = str(e).splitlines()[0] if str(e) else type(e).__name__
    return f"line {mark.line + 1}, column {mark.column + 1}: {what}" if mark is not None else what


def read(path: str | Path, what: str = "config file", error: type[Exception] = YAMLFileError) -> Any:
    """The content of the YAML file ``path`` (None for an empty file), read with :func:`load`.

    Raises
    ------
    error
        (:class:`YAMLFileError` by default) The file is missing, unreadable, not UTF-8 text or
        not valid YAML; one line naming ``what`` and the file, with line and column.
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} {path} does not exist" if not path.exists() else f"{what} {path} is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    try:
        return load(text)
    except yaml.YAMLError as exc:
        raise error(f"{what} {path} is not valid YAML: {problem(exc)}") from None


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother = 3, 200, 200
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = _REPR.maxfrozenset = 16


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to at most ``limit`` characters, for error messages that echo a
    value: a nested or huge value costs bounded time (``reprlib``: a few items per level,
    three levels) and the message stays one short line. Equal to ``repr`` for short values."""
    r = _REPR.repr(value).replace("\n", "\\n")
    return r if len(r) <= limit else r[: max(0, limit - 3)] + "..."
