"""Trial shards: atomic .npz files of labelled trials, with metadata, and their loader.

A shard holds the trials of a fixed set of jobs (path id, trial index, seed). It is written
to a temporary file and renamed into place, so a shard on disk is always complete: an
interrupted collection loses at most the shards being written, never a finished one, and
never leaves half a shard that would be counted twice.

Arrays in a shard (T trials, N = total states):
``job`` (T,) job ids, ``path_id`` (T,), ``seed`` (T,), ``fail`` (T,) failing state or -1,
``reason`` (T,) str ("" on success), ``length`` (T,) states per path, ``cells`` (N, dim),
``features`` (N, 6), and ``meta`` (a JSON string: config hash, code version, shard index).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ShardError", "Trials", "write_shard", "read_shard", "load_trials", "code_version"]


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
    """Write ``trials`` to ``path`` atomically (temporary file + rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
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


def read_shard(path: Path) -> tuple[Trials, dict]:
    """Read one shard, checking its structure; raises :class:`ShardError` naming the file."""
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
    n = len(t.job)
    if not all(len(a) == n for a in (t.path_id, t.seed, t.fail, t.reason, t.length)):
        raise ShardError(f"shard {path} is corrupt: per-trial arrays differ in length")
    if t.length.sum() != len(t.features) or len(t.cells) != len(t.features):
        raise ShardError(f"shard {path} is corrupt: state arrays do not match the path lengths")
    if np.any(t.fail >= t.length):
        raise ShardError(f"shard {path} is corrupt: a failing state index exceeds its path")
    return t, meta


def load_trials(shard_dir: Path, expect: dict | None = None) -> tuple[Trials, list[dict]]:
    """All shards of a directory; ``expect`` keys (e.g. config_hash) must match each shard's meta."""
    shard_dir = Path(shard_dir)
    files = sorted(shard_dir.glob("shard_*.npz"))
    if not files:
        raise ShardError(f"no shards in {shard_dir}: the dataset is empty")
    parts, metas = [], []
    for f in files:
        t, meta = read_shard(f)
        for k, v in (expect or {}).items():
            if meta.get(k) != v:
                raise ShardError(f"shard {f} has {k}={meta.get(k)!r}, expected {v!r}")
        parts.append(t)
        metas.append(meta)
    return Trials.concat(parts), metas
