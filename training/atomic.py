"""Atomic file writes for job outputs: a temporary sibling, then ``os.replace``, so an
interrupted job leaves either the old file or the new one, never half of one."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["write_text"]


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (the temporary file is ``.<name>.tmp`` beside it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
