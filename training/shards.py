"""Trial shards: atomic .npz files of labelled trials, with metadata, and their loader.

A shard holds the trials of a fixed set of jobs (path id, trial index, seed). It is written
to a temporary file and renamed into place, so a shard on disk is always complete: an
interrupted collection loses at most the shards being written, never a finished one, and
never leaves half a shard that would be counted twice.

Arrays in a shard (T trials, N = total states):
``job`` (T,) job ids, ``path_id`` (T,), ``seed`` (T,), ``fail`` (T,) failing state or -1,
``reason`` (T,) str ("" on success), ``length`` (T,) states per path, ``cells`` (N, dim),
``features`` (N, 6), and ``meta`` (a JSON string: config hash, code version, and what ties
the shard to its place in the plan: ``shard`` its index, ``jobs`` its job ids, ``plan_hash``
the hash of the folder's ``plan.json``). :func:`read_shard` checks every array's dtype, shape
and range (integers; ``fail`` in -1..length-1; a reason of :data:`envs.FAILURE_REASONS` for
each failure and none for a success; cells non-negative; features finite, one column per
:data:`risk.FEATURE_NAMES`) and names the shard and the field of the first that is not.

A collection folder holds ``plan.json`` (written by :mod:`training.collect_trials`): the
paths, their trial counts and the config, from which the jobs of every shard follow (job
``j`` is the j-th (path, trial) pair of the plan, shard ``s`` holds jobs
``[s * shard_trials, (s + 1) * shard_trials)``). :class:`ShardPlan` checks each shard
against it (its jobs, and each trial's cells against its path's), so a copied, renamed,
extra or foreign shard is refused by name, and no trial is ever counted twice;
:func:`load_trials` also refuses a folder that lacks a planned shard.

A shard being written is ``.shard_NNNNN.npz.<pid>.tmp``: unique to its writer, removed by it
on failure, and by a later collector only once that pid is dead (:func:`stale_temps`).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import reprlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "ShardError", "Trials", "ShardPlan", "write_shard", "read_shard", "load_trials", "code_version",
    "trial_seed", "shard_name", "plan_hash", "stale_temps", "check_unique", "PLAN_FILE",
]

PLAN_FILE = "plan.json"
"""The plan of a collection folder: ``{"config": ..., "code_version": ..., "paths": [...]}``."""
_SHARD_RE = re.compile(r"shard_(\d{5})\.npz")
_TMP_RE = re.compile(r"\.shard_\d+\.npz\.(\d+)\.tmp")
_PLAN_KEYS = ("shard", "jobs", "plan_hash")
_short = reprlib.Repr()
_short.maxstring = _short.maxother = 40


class ShardError(ValueError):
    """A missing, corrupt or incompatible shard; the message names the file."""


def code_version() -> str:
    """Hash of the source of ``risk`` and ``envs``: trials depend on both."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pkg in ("risk", "envs"):
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


def trial_seed(seed: int, path_id: int, k: int) -> int:
    """Seed of trial k of path ``path_id``: independent streams from one root seed."""
    return int(np.random.SeedSequence([seed, path_id, k]).generate_state(1, dtype=np.uint32)[0])


def shard_name(index: int) -> str:
    return f"shard_{index:05d}.npz"


def plan_hash(plan: dict) -> str:
    """Short stable hash of a plan (the content of ``plan.json``)."""
    return hashlib.sha256(json.dumps(plan, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def _is_count(x) -> bool:
    """An int >= 0 (a bool is not one)."""
    return type(x) is int and x >= 0


def _check_plan(plan) -> tuple[int, int, list[dict]]:
    """``(seed, shard_trials, paths)`` of a plan, every field type- and range-checked;
    ShardError naming the first bad one."""

    def bad(where: str, want: str, got) -> ShardError:
        return ShardError(f"plan is corrupt: {where} must be {want}, got {_short.repr(got)}")

    if not isinstance(plan, dict):
        raise bad("the plan", "a JSON object", plan)
    config = plan.get("config")
    if not isinstance(config, dict):
        raise bad("config", "an object", config)
    seed, size = config.get("seed"), config.get("shard_trials")
    if not _is_count(seed):
        raise bad("config.seed", "an int >= 0", seed)
    if not _is_count(size) or size < 1:
        raise bad("config.shard_trials", "an int >= 1", size)
    paths = plan.get("paths")
    if not isinstance(paths, list):
        raise bad("paths", "a list", paths)
    seen: set[int] = set()
    for i, p in enumerate(paths):
        if not isinstance(p, dict):
            raise bad(f"paths[{i}]", "an object", p)
        pid, trials, cells = p.get("path_id"), p.get("trials"), p.get("cells")
        if not _is_count(pid) or pid in seen:
            raise bad(f"paths[{i}].path_id", "an int >= 0 that no other path has", pid)
        seen.add(pid)
        if not _is_count(trials):
            raise bad(f"paths[{i}].trials", "an int >= 0", trials)
        ok = isinstance(cells, list) and cells and all(isinstance(c, list) and c for c in cells)
        if not ok or len({len(c) for c in cells}) != 1 or not all(_is_count(x) for c in cells for x in c):
            raise bad(f"paths[{i}].cells", "a non-empty list of cells (lists of ints >= 0, one length)", cells)
    return seed, size, paths


@dataclass(frozen=True)
class ShardPlan:
    """The shards a plan calls for: per shard, its jobs as (job id, path id, trial k, seed) rows;
    ``cells`` the planned cells of each path id."""

    hash: str
    shards: tuple[np.ndarray, ...]
    cells: dict[int, np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_plan(cls, plan: dict) -> ShardPlan:
        """From the content of ``plan.json``: ``config.seed`` (an int >= 0),
        ``config.shard_trials`` (an int >= 1) and ``paths``, each with a distinct ``path_id``
        (int >= 0), ``trials`` (int >= 0) and ``cells`` (a non-empty list of cells of one
        dimension, ints >= 0). Raises :class:`ShardError` naming the first bad field."""
        seed, size, paths = _check_plan(plan)
        pairs = [(p["path_id"], k) for p in paths for k in range(p["trials"])]
        jobs = np.array([(j, pid, k, trial_seed(seed, pid, k)) for j, (pid, k) in enumerate(pairs)],
                        dtype=np.int64).reshape(-1, 4)
        cells = {p["path_id"]: np.asarray(p["cells"], dtype=np.int64) for p in paths}
        return cls(plan_hash(plan), tuple(jobs[lo : lo + size] for lo in range(0, len(jobs), size)), cells)

    @classmethod
    def load(cls, folder: Path) -> ShardPlan | None:
        """The plan of a collection folder, or None if it has no ``plan.json``."""
        f = Path(folder) / PLAN_FILE
        if not f.is_file():
            return None
        try:
            plan = json.loads(f.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ShardError(f"{f} is corrupt: {e}") from None
        try:
            return cls.from_plan(plan)
        except ShardError as e:
            raise ShardError(f"{f}: {e}") from None

    def __len__(self) -> int:
        return len(self.shards)

    def check(self, path: Path, trials: Trials, meta: dict) -> int:
        """Check that ``path`` is the shard the plan puts under its name; returns its index.

        Raises :class:`ShardError` naming the file for a shard that is not planned (name or
        index), is misplaced (its metadata names another index: a copy or a renamed file), is
        a duplicate of another shard, belongs to another plan, or holds other trials than the
        planned ones.
        """
        path = Path(path)
        fix = "delete it and rerun the collection with --resume"
        m = _SHARD_RE.fullmatch(path.name)
        if m is None:
            raise ShardError(f"shard {path} is not planned: not a shard_NNNNN.npz name of this collection; {fix}")
        index = int(m.group(1))
        if index >= len(self):
            raise ShardError(
                f"shard {path} is not planned: the plan has shards {shard_name(0)} to "
                f"{shard_name(len(self) - 1)} (an extra or copied shard?); {fix}"
            )
        missing = [k for k in _PLAN_KEYS if k not in meta]
        if missing:
            raise ShardError(f"shard {path} has no {'/'.join(missing)} in its metadata: written by an older "
                             f"collector or not a shard of this folder; {fix}")
        if meta["shard"] != index:
            other = meta["shard"]
            dup = ""
            if isinstance(other, int) and 0 <= other < len(self) and (path.with_name(shard_name(other))).is_file():
                dup = f", a duplicate of {shard_name(other)}"
            raise ShardError(f"shard {path} is misplaced: its metadata says it is shard {other!r}, not {index}"
                             f" (a copied or renamed file{dup}); {fix}")
        if meta["plan_hash"] != self.hash:
            raise ShardError(f"shard {path} belongs to another plan (plan hash {meta['plan_hash']!r}, "
                             f"{PLAN_FILE} here has {self.hash!r}); {fix}")
        want = self.shards[index]
        if list(meta["jobs"]) != want[:, 0].tolist():
            raise ShardError(f"shard {path} is misplaced: its metadata lists other jobs than the plan's jobs "
                             f"{_span(want[:, 0])} of shard {index}; {fix}")
        got = np.stack([trials.job, trials.path_id, trials.seed]) if len(trials.job) == len(want) else None
        if got is None or not np.array_equal(got, want[:, [0, 1, 3]].T):
            raise ShardError(f"shard {path} holds other trials than the planned jobs {_span(want[:, 0])} "
                             f"(job id, path id, seed) of shard {index}; {fix}")
        o = trials.offsets
        for t, pid in enumerate(trials.path_id.tolist()):
            planned, flown = self.cells.get(pid), trials.cells[o[t] : o[t + 1]]
            if planned is not None and (flown.shape != planned.shape or not np.array_equal(flown, planned)):
                raise ShardError(f"shard {path} is corrupt: cells of trial {t} (job {int(trials.job[t])}, "
                                 f"{len(flown)} states) are not the {len(planned)} cells of path {pid} in "
                                 f"{PLAN_FILE}; {fix}")
        return index


def _span(jobs: np.ndarray) -> str:
    return f"{jobs[0]}..{jobs[-1]}" if len(jobs) else "(none)"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    try:  # a zombie is dead: it only waits to be reaped
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat[stat.rindex(")") + 2] != "Z"
    except (OSError, ValueError, IndexError):
        return True


def stale_temps(folder: Path) -> list[Path]:
    """Temporary shard files of ``folder`` whose writer (the pid in the name) is dead."""
    out = []
    for f in Path(folder).glob(".shard_*.tmp"):
        m = _TMP_RE.fullmatch(f.name)
        if m is not None and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
            out.append(f)
    return out


@dataclass
class Trials:
    """Trials in memory (concatenated shards); see the module docstring for the fields."""

    job: np.ndarray
    path_id: np.ndarray
    seed: np.ndarray
    fail: np.ndarray
    reason: np.ndarray
    length: np.ndarray
    cells: np.ndarray
    features: np.ndarray

    def __len__(self) -> int:
        return len(self.job)

    @property
    def offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.length)])

    def trial_features(self, t: int) -> np.ndarray:
        o = self.offsets
        return self.features[o[t] : o[t + 1]]

    def trial_cells(self, t: int) -> np.ndarray:
        o = self.offsets
        return self.cells[o[t] : o[t + 1]]

    def select(self, mask) -> Trials:
        idx = np.flatnonzero(np.asarray(mask))
        o = self.offsets
        rows = np.concatenate([np.arange(o[t], o[t + 1]) for t in idx]) if len(idx) else np.zeros(0, int)
        return Trials(
            self.job[idx], self.path_id[idx], self.seed[idx], self.fail[idx], self.reason[idx],
            self.length[idx], self.cells[rows], self.features[rows],
        )

    @classmethod
    def from_records(cls, jobs, path_ids, seeds, records) -> Trials:
        """Trials from flown :class:`envs.TrialRecord`-like records (``path``, ``features``,
        ``failed_state``, ``failure_reason``), one per (job, path id, seed)."""
        recs, jobs, path_ids, seeds = list(records), list(jobs), list(path_ids), list(seeds)
        if not recs:
            raise ShardError("no trials: the dataset is empty")
        if not len(jobs) == len(path_ids) == len(seeds) == len(recs):
            raise ValueError(f"{len(recs)} records need as many jobs, path ids and seeds, "
                             f"got {len(jobs)}, {len(path_ids)} and {len(seeds)}")
        return cls(
            job=np.asarray(jobs, dtype=np.int64),
            path_id=np.asarray(path_ids, dtype=np.int64),
            seed=np.asarray(seeds, dtype=np.int64),
            fail=np.array([-1 if r.failed_state is None else r.failed_state for r in recs], dtype=np.int64),
            reason=np.array([r.failure_reason or "" for r in recs]),
            length=np.array([len(r.path) for r in recs], dtype=np.int64),
            cells=np.concatenate([r.path for r in recs]).astype(np.int64),
            features=np.concatenate([r.features for r in recs]).astype(np.float64),
        )

    @classmethod
    def concat(cls, parts: list[Trials]) -> Trials:
        if not parts:
            raise ShardError("no trials: the dataset is empty")
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in cls.__dataclass_fields__))


def write_shard(path: Path, trials: Trials, meta: dict) -> None:
    """Write ``trials`` to ``path`` atomically (temporary file + rename).

    The temporary file ``.<name>.<pid>.tmp`` is unique to this process; it is removed here if
    the write fails, and otherwise only by a later collector once this pid is dead.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                meta=np.array(json.dumps(meta)),
                job=trials.job, path_id=trials.path_id, seed=trials.seed, fail=trials.fail,
                reason=trials.reason.astype(str), length=trials.length, cells=trials.cells,
                features=trials.features,
            )
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_shard(path: Path) -> tuple[Trials, dict]:
    """Read one shard, checking every array (see the module docstring); raises
    :class:`ShardError` naming the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise ShardError(f"shard {path} is missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            t = Trials(
                z["job"], z["path_id"], z["seed"], z["fail"], z["reason"], z["length"], z["cells"], z["features"]
            )
    except Exception as e:  # noqa: BLE001 - zip/JSON/key errors all mean a corrupt file
        raise ShardError(f"shard {path} is corrupt: {type(e).__name__}: {e}") from None
    if not isinstance(meta, dict):
        raise ShardError(f"shard {path} is corrupt: meta must be a JSON object, got {type(meta).__name__}")
    _check_arrays(path, t)
    return t, meta


def _check_arrays(path: Path, t: Trials) -> None:
    """Dtype, shape and range of every array of a shard: what a fit would otherwise count
    wrongly (``fail=-7`` as a success) or fail on far from the file (a numpy traceback)."""
    from envs.failure import FAILURE_REASONS  # training may import envs; lazily, it loads the simulator
    from risk.features import FEATURE_NAMES

    bad = f"shard {path} is corrupt"
    for name in ("job", "path_id", "seed", "fail", "length"):
        a = getattr(t, name)
        if a.ndim != 1 or a.dtype.kind != "i":
            raise ShardError(f"{bad}: {name} must be a 1-D integer array, got {a.dtype} of shape {a.shape}")
    if t.reason.ndim != 1 or t.reason.dtype.kind != "U":
        raise ShardError(f"{bad}: reason must be a 1-D str array, got {t.reason.dtype} of shape {t.reason.shape}")
    n = len(t.job)
    if not all(len(a) == n for a in (t.path_id, t.seed, t.fail, t.reason, t.length)):
        raise ShardError(f"{bad}: per-trial arrays differ in length")
    for name in ("job", "path_id", "seed"):
        a = getattr(t, name)
        if n and a.min() < 0:
            raise ShardError(f"{bad}: {name} of trial {int(np.argmin(a))} is {int(a.min())}, must be >= 0")
    if n and t.length.min() < 1:
        i = int(np.argmin(t.length))
        raise ShardError(f"{bad}: length of trial {i} is {int(t.length[i])}, a path has at least 1 state")
    out = np.flatnonzero((t.fail < -1) | (t.fail >= t.length))
    if len(out):
        i = int(out[0])
        raise ShardError(f"{bad}: fail of trial {i} is {int(t.fail[i])}, outside -1..{int(t.length[i]) - 1} "
                         f"(-1 for a success, else the index of the failing state of its {int(t.length[i])})")
    for i, (j, r) in enumerate(zip(t.fail.tolist(), t.reason.tolist())):
        if j == -1 and r != "":
            raise ShardError(f"{bad}: reason of trial {i} is {r!r}, but the trial succeeded (fail = -1)")
        if j >= 0 and r not in FAILURE_REASONS:
            raise ShardError(f"{bad}: reason of trial {i} is {_short.repr(r)}, not one of {FAILURE_REASONS}")
    if t.cells.ndim != 2 or t.cells.dtype.kind != "i" or t.cells.shape[1] < 1:
        raise ShardError(f"{bad}: cells must be a 2-D integer array (states x grid dimensions), got "
                         f"{t.cells.dtype} of shape {t.cells.shape}")
    k = len(FEATURE_NAMES)
    if t.features.ndim != 2 or t.features.dtype.kind != "f" or t.features.shape[1] != k:
        raise ShardError(f"{bad}: features must be a 2-D float array of {k} columns ({', '.join(FEATURE_NAMES)}), "
                         f"got {t.features.dtype} of shape {t.features.shape}")
    if t.length.sum() != len(t.features) or len(t.cells) != len(t.features):
        raise ShardError(f"{bad}: state arrays do not match the path lengths (cells {len(t.cells)} and features "
                         f"{len(t.features)} rows, lengths sum to {int(t.length.sum())})")
    if len(t.cells) and t.cells.min() < 0:
        raise ShardError(f"{bad}: cells hold a negative index ({int(t.cells.min())}) in row "
                         f"{int(np.argmin(t.cells.min(axis=1)))}")
    finite = np.isfinite(t.features).all(axis=1)
    if not finite.all():
        raise ShardError(f"{bad}: features hold NaN or inf in row {int(np.argmin(finite))}")


def load_trials(shard_dir: Path, expect: dict | None = None, *, allow_partial: bool = False
                ) -> tuple[Trials, list[dict]]:
    """All shards of a directory; ``expect`` keys (e.g. config_hash) must match each shard's meta.

    In a collection folder (one with ``plan.json``) every planned shard must be there: a
    missing one raises :class:`ShardError` naming it (finish the collection with
    ``--resume``), unless ``allow_partial=True``, which loads the shards that are there. Every
    shard is checked against the plan (:meth:`ShardPlan.check`): a duplicate, misplaced,
    foreign or unplanned shard raises :class:`ShardError` naming it. A folder without a plan
    cannot be checked for completeness. In any folder, a job id held by two shards raises
    too, so no trial is counted twice. Shards are returned in file-name order.
    """
    shard_dir = Path(shard_dir)
    files = sorted(shard_dir.glob("shard_*.npz"))
    if not files:
        raise ShardError(f"no shards in {shard_dir}: the dataset is empty")
    plan = ShardPlan.load(shard_dir)
    parts, metas = [], []
    owner: dict[int, Path] = {}
    for f in files:
        t, meta = read_shard(f)
        for k, v in (expect or {}).items():
            if meta.get(k) != v:
                raise ShardError(f"shard {f} has {k}={meta.get(k)!r}, expected {v!r}")
        if plan is not None:
            plan.check(f, t, meta)
        elif "plan_hash" in meta:
            raise ShardError(f"shard {f} belongs to a plan, but {shard_dir / PLAN_FILE} is missing: "
                             "its trials cannot be checked against it")
        elif "shard" in meta:
            m = _SHARD_RE.fullmatch(f.name)
            if m is None or int(m.group(1)) != meta["shard"]:
                raise ShardError(f"shard {f} is misplaced: its metadata says it is shard {meta['shard']!r}")
        check_unique(f, t.job, owner)
        parts.append(t)
        metas.append(meta)
    if plan is not None and not allow_partial:  # after the shards' own checks, whose errors are more specific
        have = {f.name for f in files}
        missing = [shard_name(i) for i in range(len(plan)) if shard_name(i) not in have]
        if missing:
            names = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            raise ShardError(f"{shard_dir} is incomplete: {len(missing)} of its {len(plan)} planned shards are "
                             f"missing ({names}); finish the collection with --resume, or load the rest with "
                             "load_trials(..., allow_partial=True)")
    return Trials.concat(parts), metas


def check_unique(path: Path, jobs: np.ndarray, owner: dict[int, Path]) -> None:
    """Refuse a shard whose job ids are already held by another (``owner``: job id -> file,
    updated in place) or repeated within it."""
    ids = [int(j) for j in jobs]
    if len(set(ids)) != len(ids):
        raise ShardError(f"shard {path} holds some job ids twice: its trials would be counted twice")
    clash = [j for j in ids if j in owner]
    if clash:
        raise ShardError(f"shard {path} repeats job ids {clash[:5]}{'...' if len(clash) > 5 else ''} of "
                         f"{owner[clash[0]]}: a duplicate shard, its trials would be counted twice")
    owner.update(dict.fromkeys(ids, path))
