"""Atomic file writes for job outputs: a temporary sibling, then ``os.replace``, so an
interrupted job leaves either the old file or the new one, never half of one."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["write_text", "OutDirError", "prepare_out"]


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (the temporary file is ``.<name>.tmp`` beside it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class OutDirError(ValueError):
    """An output folder that cannot be written; the message is ``cannot write --out X: why``."""


def prepare_out(path: str | Path, flag: str = "--out") -> Path:
    """Create the output folder ``path`` (and its parents) and check it can be written.

    Raises
    ------
    OutDirError
        ``path`` is a file, lies under a file, or is not writable; the message has one line,
        ``cannot write --out PATH: reason``, which the scripts print after ``error:``.
    """
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise OutDirError(f"cannot write {flag} {path}: it exists and is not a folder")
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OutDirError:
        raise
    except OSError as e:
        raise OutDirError(f"cannot write {flag} {path}: {e.strerror or e}") from None
    return path
