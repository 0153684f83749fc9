"""Session-wide guards: the test run ends when its tests end.

A CI run once printed its summary ("721 passed") and then did not exit for 80 minutes; the
same commit exits at once here. Whatever held it (a process a test left behind holding the
output pipe, or a thread the interpreter joins at exit, e.g. a process pool whose worker was
killed), these two guards make such a run end, and say what held it:

- at the end of the session, every process this run started that is still alive (pytest's
  descendants, and orphans of its session started after it) is named on stderr and killed;
- then a daemon timer: if the interpreter has not exited ``EXIT_GRACE_S`` seconds later, the
  stacks of all threads go to stderr and the process exits with the session's own status.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
from pathlib import Path

EXIT_GRACE_S = float(os.environ.get("RISK_TESTS_EXIT_GRACE_S", "60"))  # s; a test of this guard sets 2
_START_TICKS: int | None = None


def _stat(pid: int) -> list[str] | None:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _left_behind() -> list[tuple[int, str]]:
    """Processes this run started that are still alive: pytest's descendants, and orphans of its
    session (parent 1) started after it. Never pytest's ancestors or siblings (a ``| tail``)."""
    if not sys.platform.startswith("linux") or _START_TICKS is None:
        return []
    me, sid = os.getpid(), os.getsid(0)
    procs = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != me:
            st = _stat(int(d.name))
            # after the command: state ppid pgrp session ...; starttime is stat field 22 (index 19 here)
            if st is not None and st[0] != "Z":
                procs[int(d.name)] = (int(st[1]), int(st[3]), int(st[19]))

    def descends(pid: int) -> bool:
        seen = set()
        while pid in procs and pid not in seen:
            seen.add(pid)
            pid = procs[pid][0]
            if pid == me:
                return True
        return False

    out = []
    for pid, (ppid, psid, start) in procs.items():
        if descends(pid) or (ppid == 1 and psid == sid and start >= _START_TICKS):
            try:
                cmd = (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            cmd = cmd.decode(errors="replace").strip()
            if "multiprocessing.resource_tracker" not in cmd:  # ends by itself when pytest exits
                out.append((pid, cmd))
    return out


def pytest_sessionstart(session) -> None:
    global _START_TICKS
    st = _stat(os.getpid())
    _START_TICKS = int(st[19]) if st is not None else None


def pytest_sessionfinish(session, exitstatus) -> None:
    try:
        import ray
    except ImportError:
        ray = None
    if ray is not None and ray.is_initialized():
        os.write(2, b"conftest: a test left Ray initialised; shutting it down\n")
        ray.shutdown()
    for pid, cmd in _left_behind():
        os.write(2, f"conftest: killing process {pid} left behind by the tests: {cmd[:200]}\n".encode())
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass

    status = int(exitstatus)

    def _stuck() -> None:
        try:  # fd 2 itself: pytest's capture may still stand in for sys.stderr here
            os.write(2, f"conftest: the interpreter did not exit {EXIT_GRACE_S:.0f} s after the session; "
                        "its threads:\n".encode())
            faulthandler.dump_traceback(file=sys.__stderr__, all_threads=True)
        finally:
            os._exit(status)

    t = threading.Timer(EXIT_GRACE_S, _stuck)
    t.daemon = True
    t.start()
