"""Collect labelled trials in TetheredStair: ``python training/collect_trials.py``.

Plans a deterministic set of paths (see :mod:`training.paths`), flies each one k times
with different disturbance seeds in parallel workers, and writes the outcomes in shards
(:mod:`training.shards`). ``--resume`` continues an interrupted collection (Ctrl-C, a
killed worker, a stopped machine): finished shards are kept, unfinished ones are flown
again from their own seeds, so no trial is lost and none is duplicated.

Layout of the output folder::

    plan.json          the paths (cells, family, split, trials) and the resolved config
    shard_00000.npz    trials of jobs [0, shard_trials), ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from training import atomic
from training import config as C
from training.shards import ShardError, Trials, code_version, read_shard, write_shard

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["CollectConfig", "plan_paths", "collect", "main"]


@dataclass
class CollectConfig:
    """What trials to collect."""

    scene: str = "configs/staircase.yaml"
    """Simulator/scene config (relative to the project root or absolute)."""
    out: str = "runs/trials"
    """Output folder for plan.json and shards (relative to the project root or absolute)."""
    seed: int = 0
    """Seeds the path plan and every trial's disturbances."""
    train_paths: int = 160
    """Paths used for fitting (split by path into train / validation)."""
    train_trials: int = 10
    """Trials per training path."""
    eval_paths: int = 30
    """Held-out paths for calibration (ECE, Brier); the first two go to the viewpoints."""
    eval_trials: int = 200
    """Trials per held-out path."""
    families: list[str] = field(default_factory=lambda: ["planner", "shortest", "walk"])
    """Path families (training.paths.FAMILIES), drawn in turn."""
    max_states: int = 20
    """Longest path, in states."""
    shard_trials: int = 100
    """Trials per shard (the unit of atomic writes and of resume)."""
    workers: int = 0
    """Parallel simulator processes; 0 = number of cores."""

    def validate(self) -> None:
        from training.paths import FAMILIES

        for k in ("train_paths", "train_trials", "eval_paths", "eval_trials", "shard_trials", "max_states"):
            if getattr(self, k) < (0 if k.endswith("paths") else 1):
                raise C.ConfigError(f"collect.{k} must be positive, got {getattr(self, k)}")
        if self.train_paths + self.eval_paths < 1:
            raise C.ConfigError("collect.train_paths + collect.eval_paths must be at least 1")
        if self.max_states < 2:
            raise C.ConfigError("collect.max_states must be at least 2")
        bad = [f for f in self.families if f not in FAMILIES]
        if bad or not self.families:
            raise C.ConfigError(f"collect.families: unknown or empty {bad}; known: {FAMILIES}")
        if self.workers < 0:
            raise C.ConfigError("collect.workers must be >= 0 (0 = all cores)")


def resolve(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else ROOT / p


def trial_seed(seed: int, path_id: int, k: int) -> int:
    """Seed of trial k of path ``path_id``: independent streams from one root seed."""
    return int(np.random.SeedSequence([seed, path_id, k]).generate_state(1, dtype=np.uint32)[0])


def plan_paths(cfg: CollectConfig) -> list[dict]:
    """The deterministic path plan: viewpoint paths first, then drawn families."""
    import envs
    from planners import RiskAwarePlanner
    from training.paths import random_path

    scene = envs.Scene(envs.load_config(resolve(cfg.scene)))
    ctx = scene.feature_context
    conn = scene.cfg.grid.connectivity
    rng = np.random.default_rng(cfg.seed)
    goals = list(scene.viewpoint_cells.values())
    start = scene.start_cell
    plans: list[dict] = []
    n_total = cfg.eval_paths + cfg.train_paths
    for i in range(n_total):
        split = "eval" if i < cfg.eval_paths else "train"
        if split == "eval" and i < min(2, cfg.eval_paths):
            name = sorted(scene.viewpoint_cells)[i]
            els = risk_elements_default(ctx)
            path = RiskAwarePlanner(ctx.grid, els, connectivity=conn).plan(start, scene.viewpoint_cells[name]).path
            family = f"viewpoint:{name}"
        else:
            family = cfg.families[i % len(cfg.families)]
            path = random_path(ctx, start, goals, conn, rng, family, max_states=cfg.max_states)
        plans.append(
            {
                "path_id": i,
                "split": split,
                "family": family,
                "trials": cfg.eval_trials if split == "eval" else cfg.train_trials,
                "cells": np.asarray(path).tolist(),
            }
        )
    return plans


def risk_elements_default(ctx):
    import risk

    return risk.paper_elements(ctx, names=("distance", "visibility", "action_length", "turn"))


def _jobs(plans: list[dict], seed: int) -> list[tuple[int, int, int]]:
    return [(p["path_id"], k, trial_seed(seed, p["path_id"], k)) for p in plans for k in range(p["trials"])]


# -- worker side ---------------------------------------------------------------------------------
_RUNNER = None


def _init_worker(scene_path: str) -> None:
    global _RUNNER
    from envs import TrialRunner

    _RUNNER = TrialRunner(scene_path)


def _run_shard(shard_path: str, jobs: list[tuple[int, int, int, int]], cells: dict, meta: dict) -> int:
    recs = [_RUNNER.fly_path(cells[pid], seed) for _job, pid, _k, seed in jobs]
    t = Trials.from_records([j[0] for j in jobs], [j[1] for j in jobs], [j[3] for j in jobs], recs)
    write_shard(Path(shard_path), t, meta)
    return len(recs)


def _fly_chunk(jobs: list[tuple[int, list, int]]) -> list[tuple[int, object]]:
    return [(i, _RUNNER.fly_path(path, seed)) for i, path, seed in jobs]


def fly_paths(scene: str | Path, jobs: list[tuple[list, int]], workers: int = 0, desc: str = "trials",
              chunk: int = 20, progress: bool = True) -> list:
    """Fly ``(path, seed)`` jobs in parallel simulator processes; records in job order."""
    workers = workers or os.cpu_count() or 1
    chunks = [[(i, p, s) for i, (p, s) in enumerate(jobs)][lo : lo + chunk] for lo in range(0, len(jobs), chunk)]
    out: list = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc=desc, unit="trial", disable=not progress)
    with ProcessPoolExecutor(max(1, min(workers, len(chunks))), mp_context=get_context("spawn"),
                             initializer=_init_worker, initargs=(str(resolve(str(scene))),)) as ex:
        try:
            for fut in as_completed([ex.submit(_fly_chunk, c) for c in chunks]):
                res = fut.result()
                for i, rec in res:
                    out[i] = rec
                bar.update(len(res))
        except BrokenProcessPool:
            raise RuntimeError("a trial worker died") from None
    bar.close()
    return out


# -- main side -----------------------------------------------------------------------------------
def _plan_file(out: Path, cfg: CollectConfig, resume: bool) -> list[dict]:
    f = out / "plan.json"
    ident = {"config": _identity(cfg), "code_version": code_version()}
    if f.is_file():
        try:
            saved = json.loads(f.read_text())
        except json.JSONDecodeError as e:
            raise ShardError(f"{f} is corrupt: {e}") from None
        if not resume and any(out.glob("shard_*.npz")):
            raise ShardError(f"{out} already holds trials; pass --resume to continue them or choose another --out")
        for k in ("config", "code_version"):
            if saved.get(k) != ident[k]:
                raise ShardError(
                    f"{out} holds trials from another {'config' if k == 'config' else 'code version'} "
                    f"({f}); use another --out or delete it"
                )
        return saved["paths"]
    plans = plan_paths(cfg)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(f, json.dumps(ident | {"paths": plans}))
    return plans


def collect(cfg: CollectConfig, resume: bool = True, progress: bool = True) -> Path:
    """Collect (or finish collecting) the trials of ``cfg``; returns the output folder."""
    out = resolve(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".shard_*.tmp"):
        stale.unlink()  # left by a killed worker: its shard is flown again
    plans = _plan_file(out, cfg, resume)
    cells = {p["path_id"]: p["cells"] for p in plans}
    jobs = _jobs(plans, cfg.seed)
    meta = {"code_version": code_version(), "collect_hash": C.config_hash(_identity(cfg))}
    shards = [jobs[i : i + cfg.shard_trials] for i in range(0, len(jobs), cfg.shard_trials)]
    todo, done_trials = [], 0
    for s, chunk in enumerate(shards):
        f = out / f"shard_{s:05d}.npz"
        if f.is_file():
            t, m = read_shard(f)
            if m.get("collect_hash") != meta["collect_hash"] or len(t) != len(chunk):
                raise ShardError(f"shard {f} does not belong to this collection; use another --out")
            done_trials += len(t)
        else:
            todo.append((s, [(s * cfg.shard_trials + i, *j) for i, j in enumerate(chunk)]))
    workers = cfg.workers or os.cpu_count() or 1
    bar = tqdm(total=len(jobs), initial=done_trials, desc="trials", unit="trial", disable=not progress)
    if todo:
        ctx = get_context("spawn")
        scene = str(resolve(cfg.scene))
        with ProcessPoolExecutor(min(workers, len(todo)), mp_context=ctx, initializer=_init_worker, initargs=(scene,)) as ex:
            futs = {
                ex.submit(_run_shard, str(out / f"shard_{s:05d}.npz"), chunk, cells, meta | {"shard": s}): s
                for s, chunk in todo
            }
            try:
                for fut in as_completed(futs):
                    bar.update(fut.result())
            except BrokenProcessPool:
                raise RuntimeError(
                    f"a trial worker died; finished shards are kept in {out}: rerun with --resume"
                ) from None
            except KeyboardInterrupt:
                for f in futs:
                    f.cancel()
                ex.shutdown(wait=False, cancel_futures=True)
                raise
    bar.close()
    return out


def _identity(cfg: CollectConfig) -> dict:
    """What the trials depend on: the config without where and how fast they are made."""
    d = C.to_dict(cfg)
    d.pop("workers")
    d.pop("out")
    return d


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="YAML with a 'collect:' section or collect keys at the top level")
    ap.add_argument("--out", help="output folder (overrides collect.out)")
    ap.add_argument("--workers", type=int, help="parallel workers (default: cores)")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted collection in --out")
    ap.add_argument("overrides", nargs="*", help="key=value overrides, e.g. eval_trials=50")
    a = ap.parse_args(argv)
    over = C.parse_overrides(a.overrides)
    if a.out:
        over["out"] = a.out
    if a.workers is not None:
        over["workers"] = a.workers
    data_path = a.config
    if data_path and Path(data_path).is_file():  # a missing file: C.load says so
        import yaml

        raw = yaml.safe_load(Path(data_path).read_text()) or {}
        if isinstance(raw, dict) and "collect" in raw:
            over = C._deep_update(dict(raw["collect"]), over)
            data_path = None
    cfg = C.load(CollectConfig, data_path, over)
    return collect(cfg, resume=a.resume)


if __name__ == "__main__":
    try:
        print(main())
    except (ValueError, RuntimeError) as e:
        sys.exit(f"error: {e}")
