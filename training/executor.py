"""One pool for everything that flies trials: local processes or a Ray cluster.

Every job that flies trials in parallel (collection, :func:`training.collect_trials.fly_paths`,
evaluation's RL episodes, the studies' flights) runs through :class:`Executor`::

    with Executor(init=make_runner, initargs=(scene,), backend="process", workers=2) as ex:
        for index, result in ex.run(fly_chunk, chunks, progress=bar):
            ...

- ``init(*initargs)`` runs once per worker and returns the worker's state (a
  ``TrialRunner``, an agent and its env); ``fn(state, chunk)`` runs one chunk there. The
  state is handed over explicitly, so ``fn`` may be pickled by value (a script's own
  function on Ray) without losing it.
- ``fn`` may call :func:`tick` after each trial: the driver's ``progress`` bar then moves per
  trial, not per chunk.
- A worker that dies (killed, out of memory, a lost node) loses only the chunks it was running:
  they are run again on a fresh worker, at most ``retries`` times in one run, and each
  chunk's result is yielded exactly once.

Backends
--------
``process``
    Spawned local processes (``concurrent.futures.ProcessPoolExecutor``), each of which exits
    when the driver dies (:func:`training.workers.die_with_parent`).
``ray``
    One Ray actor per worker (``pip install -e ".[ray]"``). ``address=None`` starts a local
    Ray with ``workers`` CPUs; ``"auto"`` or ``"HOST:PORT"`` joins a running cluster
    (``ray start --head`` ...), whose every node must hold the same checkout: each actor
    reports the code version (:func:`training.shards.code_version`) of the ``risk`` and
    ``envs`` it imported, and a result from another version is refused. Results come back
    to the driver, which alone writes files, so resume, locking and atomic writes stay as
    they are.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any

__all__ = ["BACKENDS", "Executor", "ExecutorError", "WorkerVersionError", "tick", "add_arguments", "check_address",
           "ray_runtime_env"]

BACKENDS = ("process", "ray")
CONNECT_TIMEOUT = 10.0
"""Seconds to wait for a Ray cluster's address to accept a connection."""


class ExecutorError(RuntimeError):
    """The pool cannot run: an unknown backend, ray missing, a cluster that cannot be
    reached, or workers that keep dying."""


class WorkerVersionError(ExecutorError):
    """A worker imported other ``risk`` / ``envs`` code than the driver."""


# -- worker side ---------------------------------------------------------------------------------
_STATE: Any = None
_TICKS = None  # where tick() reports: a multiprocessing queue or a Ray queue
_CHUNK = -1  # the chunk this worker runs now


def tick(n: int = 1) -> None:
    """Advance the driver's progress bar by ``n`` (call in ``fn`` after each trial); a no-op
    outside a pool."""
    if _TICKS is not None and n:
        try:
            # A blocking put: the tick is in the driver's queue before the chunk's result
            # leaves the worker, so the bar has every tick of a chunk when the chunk is done.
            _TICKS.put((_CHUNK, n))
        except Exception:  # a closed queue never fails a trial  # noqa: BLE001
            pass


def _process_init(ticks, init, initargs) -> None:
    from training.workers import die_with_parent

    die_with_parent()  # first: a worker never outlives the driver, even a SIGKILLed one
    global _STATE, _TICKS
    _TICKS = ticks
    _STATE = init(*initargs) if init is not None else None


def _process_call(fn, index: int, chunk):
    global _CHUNK
    _CHUNK = index
    try:
        return fn(_STATE, chunk)
    finally:
        _CHUNK = -1


class _RayWorker:
    """The Ray actor: the worker state, and the code version it imported."""

    def __init__(self, init, initargs, ticks):
        global _STATE, _TICKS
        from training.shards import code_version

        _TICKS = ticks
        _STATE = init(*initargs) if init is not None else None
        self.version = code_version()

    def run(self, fn, index: int, chunk):
        global _CHUNK
        _CHUNK = index
        try:
            return self.version, fn(_STATE, chunk)
        finally:
            _CHUNK = -1


# -- driver side ---------------------------------------------------------------------------------
def add_arguments(ap) -> None:
    """Add ``--backend`` and ``--address`` to an ``argparse`` parser."""
    ap.add_argument("--backend", choices=BACKENDS, help="where trials fly: local processes or Ray (default: config)")
    ap.add_argument("--address", help="Ray cluster to join: auto or HOST:PORT (default: start a local Ray)")


def check_address(address: str | None, timeout: float = CONNECT_TIMEOUT) -> None:
    """Raise :class:`ExecutorError` unless ``address`` (``HOST:PORT``) accepts a TCP
    connection within ``timeout`` seconds; ``None`` and ``"auto"`` pass."""
    if address in (None, "auto"):
        return
    host, sep, port = str(address).rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ExecutorError(f"Ray address {address!r} is not auto or HOST:PORT")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as e:
        raise ExecutorError(f"cannot reach the Ray cluster at {address}: {e}; start it with "
                            "`ray start --head` there, or leave --address out for a local Ray") from None


def ray_runtime_env() -> dict:
    """Ray's ``runtime_env`` for trial workers: the driver's ``sys.path`` as ``PYTHONPATH``,
    so that actors import what the driver imports (the project, a script's helpers) from the
    same paths; on a cluster those paths must hold the same checkout on every node."""
    import sys

    return {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))}}


class Executor:
    """A pool of ``workers`` trial workers (see the module docstring).

    Parameters
    ----------
    init, initargs
        ``init(*initargs)`` builds a worker's state (None: state None).
    backend : "process" or "ray"
    workers : int
        Parallel workers; 0 = the local cores (process, local Ray) or the cluster's CPUs
        (a joined Ray cluster).
    address : str, optional
        Ray only: ``"auto"`` or ``"HOST:PORT"`` of a running cluster; None starts a local Ray.
    retries : int
        Worker deaths tolerated in one :meth:`run` before it gives up.

    Raises
    ------
    ExecutorError
        An unknown backend, ray not installed, or a cluster that cannot be reached (within
        :data:`CONNECT_TIMEOUT` s; nothing has run then).
    """

    def __init__(self, init: Callable | None = None, initargs: tuple = (), backend: str = "process",
                 workers: int = 0, address: str | None = None, retries: int = 3):
        if backend not in BACKENDS:
            raise ExecutorError(f"unknown backend {backend!r}; choose one of {list(BACKENDS)}")
        if address is not None and backend != "ray":
            raise ExecutorError(f"an address ({address!r}) needs backend 'ray', not {backend!r}")
        if workers < 0 or retries < 0:
            raise ExecutorError(f"workers and retries must be >= 0, got {workers}, {retries}")
        self.init, self.initargs, self.backend = init, tuple(initargs), backend
        self.address, self.retries = address, retries
        self.workers = workers
        self._pool = None  # process backend: the ProcessPoolExecutor, made on the first run
        self._actors: dict | None = None  # ray backend: worker key -> actor, made on the first run
        self._ray_started = False
        if backend == "ray":
            self._connect()
        else:
            self.workers = workers or os.cpu_count() or 1

    # -- lifecycle -------------------------------------------------------------------------------
    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.backend == "process":
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
        else:
            import ray

            for a in (self._actors or {}).values():
                ray.kill(a)
            self._actors = None
            if self._ray_started and ray.is_initialized():
                ray.shutdown()
            self._ray_started = False

    def _connect(self) -> None:
        try:
            import ray
        except ImportError:
            raise ExecutorError('backend "ray" needs ray: pip install -e ".[ray]"') from None
        check_address(self.address)
        if not ray.is_initialized():
            kw = {"include_dashboard": False, "logging_level": "ERROR", "log_to_driver": False,
                  "runtime_env": ray_runtime_env()}
            try:
                if self.address is None:
                    ray.init(num_cpus=self.workers or os.cpu_count() or 1, **kw)
                else:
                    ray.init(address=self.address, **kw)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise ExecutorError(f"cannot join the Ray cluster at {self.address}: {e}") from None
            self._ray_started = True
        if not self.workers:
            self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))

    # -- running ---------------------------------------------------------------------------------
    def run(self, fn: Callable, chunks: Iterable, progress=None) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, fn(state, chunks[index]))`` as chunks finish, each index once.

        ``progress``: a tqdm bar (or anything with ``update(n)``) moved by the workers'
        :func:`tick` calls; the ticks of a chunk lost with its worker are taken back.
        """
        chunks = list(chunks)
        if not chunks:
            return
        runner = self._run_process if self.backend == "process" else self._run_ray
        yield from runner(fn, chunks, _Ticks(progress))

    def _run_process(self, fn, chunks, ticks: _Ticks):
        todo = list(range(len(chunks)))
        deaths = 0
        while todo:
            if self._pool is None:
                ctx = get_context("spawn")
                self._queue = ctx.SimpleQueue()
                self._pool = ProcessPoolExecutor(min(self.workers, len(todo)), mp_context=ctx,
                                                 initializer=_process_init,
                                                 initargs=(self._queue, self.init, self.initargs))
            futs = {self._pool.submit(_process_call, fn, i, chunks[i]): i for i in todo}
            pending = set(futs)
            lost: list[int] = []
            try:
                while pending:
                    done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                    ticks.drain(self._queue)
                    for f in done:
                        i = futs[f]
                        try:
                            res = f.result()
                        except BrokenProcessPool:
                            lost.append(i)
                            continue
                        ticks.finish(i)
                        yield i, res
            except BaseException:
                for f in pending:
                    f.cancel()
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
                raise
            if lost:  # a worker died: the pool is broken; every unfinished chunk goes again
                lost += [futs[f] for f in pending]
                deaths += 1
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
                if deaths > self.retries:
                    raise ExecutorError(f"trial workers died {deaths} times; giving up "
                                        f"({len(lost)} chunk(s) not run)")
                for i in lost:
                    ticks.forget(i)
            todo = sorted(lost)

    def _run_ray(self, fn, chunks, ticks: _Ticks):
        import ray
        from ray.exceptions import RayActorError, WorkerCrashedError
        from ray.util.queue import Queue

        from training.shards import code_version

        mine = code_version()
        if self._actors is None:
            self._ticks = Queue()
            actor = ray.remote(num_cpus=1, max_restarts=0)(_RayWorker)
            self._new_actor = lambda: actor.remote(self.init, self.initargs, self._ticks)
            self._actors = {k: self._new_actor() for k in range(self.workers)}
        todo = list(range(len(chunks)))[::-1]
        idle = list(self._actors)
        running: dict = {}  # ref -> (actor key, chunk index)
        deaths = 0
        while todo or running:
            while todo and idle:
                k, i = idle.pop(), todo.pop()
                running[self._actors[k].run.remote(fn, i, chunks[i])] = (k, i)
            done, _ = ray.wait(list(running), num_returns=1, timeout=0.2)
            ticks.drain_ray(self._ticks)
            for ref in done:
                k, i = running.pop(ref)
                try:
                    version, res = ray.get(ref)
                except (RayActorError, WorkerCrashedError):
                    deaths += 1
                    if deaths > self.retries:
                        raise ExecutorError(f"Ray trial workers died {deaths} times; giving up") from None
                    ticks.forget(i)
                    self._actors[k] = self._new_actor()
                    todo.append(i)
                    idle.append(k)
                    continue
                if version != mine:
                    raise WorkerVersionError(
                        f"a Ray worker runs risk/envs code version {version}, the driver {mine}: "
                        "every node needs the same checkout (and scene file)")
                ticks.drain_ray(self._ticks)
                ticks.finish(i)
                idle.append(k)
                yield i, res


class _Ticks:
    """Per-chunk tick counts on the driver, so that a lost chunk's ticks can be taken back."""

    def __init__(self, bar):
        self.bar = bar
        self.count: dict[int, int] = {}

    def _add(self, i: int, n: int) -> None:
        if self.bar is None or i < 0:
            return
        self.count[i] = self.count.get(i, 0) + n
        self.bar.update(n)

    def drain(self, q) -> None:
        try:
            while not q.empty():
                i, n = q.get()
                self._add(i, n)
        except (OSError, EOFError, ValueError):  # a queue of a pool that is gone
            return

    def drain_ray(self, q) -> None:
        try:
            items = q.get_nowait_batch(q.qsize())
        except Exception:  # noqa: BLE001 - an empty or closing queue
            return
        for i, n in items:
            self._add(i, n)

    def finish(self, i: int) -> None:
        self.count.pop(i, None)

    def forget(self, i: int) -> None:
        n = self.count.pop(i, 0)
        if n and self.bar is not None:
            self.bar.update(-n)

