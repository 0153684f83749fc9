"""One writer per output folder: every job holds an exclusive ``flock`` on a lock file in
the folder it writes, from before its first write to its end.

Job folders (``--out`` of fit_risk.py, train_rl.py, evaluate.py) are held through
:data:`JOB_LOCK`, trial folders (collect_trials.py, and the trial folder of fit_risk.py)
through ``.collect.lock``: two names, so a fit whose ``--out`` is also its ``collect.out``
holds both and never waits on itself. A second holder fails at once, naming the first's pid
(the lock file holds it). The kernel drops the lock when its holder dies, however it dies.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from training.atomic import OutDirError, prepare_out

__all__ = ["FolderLockedError", "hold", "JOB_LOCK"]

JOB_LOCK = ".job.lock"
"""Lock file of a job's output folder."""


class FolderLockedError(ValueError):
    """Another process holds the output folder; the message names its pid."""


def _missing_top(path: Path) -> Path | None:
    """The outermost folder of ``path`` that does not exist yet (None: ``path`` exists)."""
    top = None
    p = path.absolute()
    while not p.exists() and p != p.parent:
        top, p = p, p.parent
    return top


def _remove_created(path: Path, top: Path, lock: Path) -> None:
    """Remove ``path`` and its parents up to ``top`` (the folders a failed job created),
    each only if it is empty, the lock file of ``path`` not counted."""
    try:
        if [p.name for p in path.iterdir()] == [lock.name]:
            lock.unlink()
        p = path.absolute()
        while True:
            p.rmdir()  # fails on a folder that is not empty: it is kept, with its parents
            if p == top:
                break
            p = p.parent
    except OSError:
        pass


@contextlib.contextmanager
def hold(folder: str | Path, lock_file: str = JOB_LOCK, what: str = "a job", flag: str = "--out") -> Iterator[Path]:
    """Create the output folder ``folder`` and hold it for the block; yields the folder.

    Before the lock is held nothing is written in ``folder`` but the lock file. The lock file
    is left behind (removing it would race a new holder), except when the block fails in a
    folder this call created and that holds nothing else: then the folder (and any parents
    created with it) is removed, so a refused run leaves no folder behind.

    Raises
    ------
    OutDirError
        ``folder`` cannot be created or written (``cannot write FLAG PATH: why``).
    FolderLockedError
        Another process holds the lock: ``WHAT is already running in PATH (pid N, ...)``.
    """
    folder = Path(folder)
    top = _missing_top(folder)
    out = prepare_out(folder, flag=flag, probe=False)  # probed once the lock is held
    f = out / lock_file
    try:
        fd = os.open(f, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        if top is not None:
            _remove_created(out, top, f)
        raise OutDirError(f"cannot write {flag} {out}: {e.strerror or e}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise FolderLockedError(
            f"{what} is already running in {out} (pid {owner}, it holds {f}); "
            f"wait for it to finish, or use another {flag}"
        ) from None
    except BaseException:
        os.close(fd)
        raise
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        prepare_out(out, flag=flag)  # now that the folder is ours: can a new file be written?
    except (OSError, OutDirError) as e:  # a full disk, a read-only folder
        os.close(fd)
        if top is not None:
            _remove_created(out, top, f)
        if isinstance(e, OutDirError):
            raise
        raise OutDirError(f"cannot write {f}: {e.strerror or e}") from None
    try:
        yield out
    except BaseException:
        if top is not None:
            _remove_created(out, top, f)  # still holding the lock: no other job is in it
        raise
    finally:
        os.close(fd)  # releases the lock
