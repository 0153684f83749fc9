"""Worker processes that never outlive their parent.

Every pool that flies trials (collection, ``fly_paths``, evaluation's RL episodes, the RL
training envs, the benchmarks' flights) calls :func:`die_with_parent` first thing in each
worker. Two mechanisms, because either alone has a gap:

- Linux ``prctl(PR_SET_PDEATHSIG, SIGTERM)``: the kernel signals the worker the moment its
  parent dies, even by SIGKILL. It fires when the parent *thread* that started the worker
  exits, and it does not exist off Linux.
- A daemon watchdog thread that polls ``os.getppid()`` once a second and exits the worker
  (``os._exit``) when the parent pid changes (the worker was re-parented to init). Portable,
  and it covers the race where the parent died before ``prctl`` ran.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
import threading
import time

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1
_started = False


def _watch(parent: int, period: float) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(period)


def die_with_parent(parent: int | None = None, period: float = 1.0) -> None:
    """Make this (worker) process exit when ``parent`` dies.

    Parameters
    ----------
    parent
        Pid of the process that must outlive this one; default the multiprocessing parent
        (or ``os.getppid()`` for a process not started by multiprocessing).
    period
        Seconds between two checks of the watchdog thread.

    Idempotent: a second call in the same process does nothing.
    """
    global _started
    if _started:
        return
    if parent is None:
        proc = multiprocessing.parent_process()
        parent = proc.pid if proc is not None and proc.pid is not None else os.getppid()
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # no libc / no prctl: the watchdog still covers it
            pass
    if os.getppid() != parent:  # the parent died before we got here
        os._exit(1)
    threading.Thread(target=_watch, args=(parent, period), name="die-with-parent", daemon=True).start()
    _started = True
