"""Atomic file writes for job outputs: a temporary sibling, then ``os.replace``, so an
interrupted job leaves either the old file or the new one, never half of one.

A write that fails (a full disk, a quota, a read-only mount) removes its temporary file and
raises :class:`OutDirError`, one line naming the file (``cannot write PATH: No space left on
device``), which the scripts print after ``error:``. Each job writes one file last, its
finish mark (fit_risk.py ``metrics.json``, train_rl.py ``train.json``, evaluate.py
``results.json``), and removes an earlier run's mark before it writes anything else: a folder
without the mark is unfinished, whatever else it holds.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator
from pathlib import Path

__all__ = ["write_text", "replacing", "write_errors", "write_failed", "OutDirError", "prepare_out", "WRITE_ERRNOS"]

WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})
"""``errno`` of a write the disk refused (full, over quota, too large, read-only, failing)."""


class OutDirError(ValueError):
    """An output folder or file that cannot be written; one line, ``cannot write X: why``."""


def write_failed(path: str | Path, e: OSError, flag: str | None = None) -> OutDirError:
    """The one-line error of a failed write of ``path`` (``cannot write [FLAG ]PATH: why``)."""
    return OutDirError(f"cannot write {flag + ' ' if flag else ''}{path}: {e.strerror or e}")


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (the temporary file is ``.<name>.tmp`` beside it).

    Raises
    ------
    OutDirError
        The write failed (e.g. no space left); the temporary file is removed and ``path`` is
        as it was.
    """
    with replacing(path, tmp_name=f".{Path(path).name}.tmp") as tmp:
        tmp.write_text(text)


@contextlib.contextmanager
def replacing(path: str | Path, tmp_name: str | None = None) -> Iterator[Path]:
    """A temporary sibling of ``path`` to write to, renamed onto ``path`` when the block ends.

    The temporary name keeps the suffix (``.<stem>.tmp<suffix>``) so that writers that read
    the format from it (``savefig``, ``np.savez``, SB3's ``save``) write the same bytes. A
    block that fails removes the temporary file and leaves ``path`` as it was; an OSError
    becomes :class:`OutDirError` naming ``path``. ``tmp_name`` overrides the temporary name.
    """
    path = Path(path)
    tmp = path.with_name(tmp_name or f".{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise write_failed(path, e) from None
        raise


@contextlib.contextmanager
def write_errors(folder: str | Path) -> Iterator[None]:
    """Inside the block, an OSError of a refused write (:data:`WRITE_ERRNOS`) raised by code
    that writes on its own (SB3's logs and checkpoints, ...) becomes :class:`OutDirError`
    naming the file, or ``folder`` when the error does not say which file."""
    try:
        yield
    except OSError as e:
        if e.errno not in WRITE_ERRNOS:
            raise
        raise write_failed(e.filename or f"in {folder}", e) from None


def prepare_out(path: str | Path, flag: str = "--out", probe: bool = True) -> Path:
    """Create the output folder ``path`` (and its parents) and check it can be written.

    ``probe=False`` skips the check that writes (and removes) a probe file: for a caller
    that creates a file in the folder next anyway (:func:`training.lock.hold` its lock file).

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
        if probe:
            p = path / f".write-probe-{os.getpid()}"
            p.write_bytes(b"")
            p.unlink()
    except OutDirError:
        raise
    except OSError as e:
        raise write_failed(path, e, flag) from None
    return path
