"""Collect labelled trials in TetheredStair: ``python training/collect_trials.py``.

Plans a deterministic set of paths (see :mod:`training.paths`), flies each one k times
with different disturbance seeds in parallel workers, and writes the outcomes in shards
(:mod:`training.shards`). ``--resume`` continues an interrupted collection (Ctrl-C, a
killed worker, a stopped machine): finished shards are kept, unfinished ones are flown
again from their own seeds, so no trial is lost and none is duplicated.

Layout of the output folder::

    plan.json          the paths (cells, family, split, trials) and the resolved config
    shard_00000.npz    trials of jobs [0, shard_trials), ...
    .collect.lock      held (flock) by the running collector; holds its pid

One collector at a time per folder (:mod:`training.lock`): a second one fails at once,
naming the first's pid, before it writes anything.
Every shard found on ``--resume`` is checked against the plan (index, job ids, plan hash;
:class:`training.shards.ShardPlan`), and workers exit when the collector dies
(:func:`training.workers.die_with_parent`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from training import atomic, lock
from training import config as C
from training.executor import BACKENDS, Executor, add_arguments, tick
from training.log import add_quiet, quiet_requested, setup
from training.shards import (
    PLAN_FILE,
    ShardError,
    ShardPlan,
    Trials,
    check_unique,
    code_version,
    read_shard,
    shard_name,
    stale_temps,
    trial_seed,
    write_shard,
)

__all__ = ["CollectConfig", "CollectionLockedError", "check_scene", "scene_context", "plan_paths", "collect",
           "collect_into",
           "hold_folder", "fly_paths", "trial_seed", "main", "LOCK_FILE"]

LOCK_FILE = ".collect.lock"

CollectionLockedError = lock.FolderLockedError
"""Another collector holds the output folder; the message names its pid."""

MAX_PATHS, MAX_TRIALS, MAX_JOBS, MAX_STATES, MAX_WORKERS = 100_000, 1_000_000, 10_000_000, 1_000, 4_096
"""Upper bounds of the collection's counts: far above any study's (configs/fit_interaction.yaml
plans 830 paths and 14,000 trials), low enough that a typo fails at once, not after hours or
gigabytes."""


@dataclass
class CollectConfig:
    """What trials to collect."""

    scene: str = "configs/staircase.yaml"
    """Simulator/scene config (relative to the project root or absolute)."""
    physics: str | None = None
    """Simulator overlay merged over the scene file (``envs.load_config(scene, overlay=)``),
    e.g. a file that changes a disturbance for a study; None: the scene file's own simulator."""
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
    """Parallel simulator workers; 0 = the local cores (or a joined Ray cluster's CPUs)."""
    backend: str = "process"
    """Where trials fly: ``process`` (local processes) or ``ray`` (a local Ray, or the cluster
    at ``address``; :mod:`training.executor`). Either gives bit-identical shards."""
    address: str | None = None
    """Ray only: ``auto`` or ``HOST:PORT`` of a running cluster (``ray start --head``); None
    starts a local Ray."""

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
        for k, hi in (("train_paths", MAX_PATHS), ("eval_paths", MAX_PATHS), ("train_trials", MAX_TRIALS),
                      ("eval_trials", MAX_TRIALS), ("shard_trials", MAX_TRIALS), ("max_states", MAX_STATES),
                      ("workers", MAX_WORKERS)):
            C.check_at_most(getattr(self, k), hi, f"collect.{k}")
        C.check_at_most(self.train_paths * self.train_trials + self.eval_paths * self.eval_trials, MAX_JOBS,
                      "collect.train_paths * collect.train_trials + collect.eval_paths * collect.eval_trials")
        C.check_seed(self.seed, "collect.seed")
        if self.backend not in BACKENDS:
            raise C.ConfigError(f"collect.backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if self.address is not None and self.backend != "ray":
            raise C.ConfigError(f"collect.address ({self.address!r}) needs collect.backend=ray")
        check_scene(self.scene, self.physics)


def check_scene(scene: str, physics: str | None = None) -> Path:
    """The resolved scene file, checked to exist and to be a readable scene config."""
    import yaml

    import envs

    f = resolve(scene)
    if not f.is_file():
        raise C.ConfigError(f"collect.scene: scene file {f} does not exist" if not f.exists()
                            else f"collect.scene: {f} is not a file")
    overlay = None
    if physics is not None:
        overlay = resolve(physics)
        if not overlay.is_file():
            raise C.ConfigError(f"collect.physics: overlay file {overlay} does not exist")
    try:
        envs.load_config(f, overlay=overlay)
    except C.ConfigError as e:
        raise C.ConfigError(f"collect.scene: {e}") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError, TypeError, AttributeError) as e:
        raise C.ConfigError(f"collect.scene: {f} is not a readable scene config: {type(e).__name__}: {e}") from None
    return f


def resolve(path: str | Path) -> Path:
    """A user path (config, scene, run or trial folder): absolute as given; relative, against
    the current directory; a ``configs/NAME`` not there is the shipped config NAME
    (:func:`envs.config.resolve_config`)."""
    from envs.config import resolve_config

    return resolve_config(path).absolute()  # absolute: workers (on other nodes too) get the same file


def scene_context(scene: str | Path, physics: str | None = None):
    """The :class:`risk.FeatureContext` of a scene file under the simulator overlay
    ``physics`` (the overlay may change the UAV or cable radius, and so the grids the
    features read)."""
    import envs

    overlay = None if physics is None else resolve(str(physics))
    return envs.Scene(envs.load_config(resolve(str(scene)), overlay=overlay)).feature_context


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


# -- worker side ---------------------------------------------------------------------------------
def make_runner(scene_path: str, physics: str | None = None):
    """A worker's simulator: a ``TrialRunner`` of the scene file (with the overlay ``physics``)."""
    from envs import TrialRunner, load_config

    return TrialRunner(load_config(scene_path, overlay=physics) if physics else scene_path)


def _fly_shard(runner, task: tuple[list, dict]) -> Trials:
    """The trials of one shard's jobs ``(job, path id, k, seed)``; ``cells`` by path id."""
    jobs, cells = task
    recs = []
    for _job, pid, _k, seed in jobs:
        recs.append(runner.fly_path(cells[pid], seed))
        tick()
    return Trials.from_records([j[0] for j in jobs], [j[1] for j in jobs], [j[3] for j in jobs], recs)


def _fly_chunk(runner, jobs: list[tuple[int, list, int]]) -> list[tuple[int, object]]:
    out = []
    for i, path, seed in jobs:
        out.append((i, runner.fly_path(path, seed)))
        tick()
    return out


def executor(scene: str | Path, workers: int = 0, physics: str | Path | None = None, backend: str = "process",
             address: str | None = None) -> Executor:
    """The trial pool of a scene file (:class:`training.executor.Executor` of
    :func:`make_runner` workers)."""
    args = (str(resolve(str(scene))), None if physics is None else str(resolve(str(physics))))
    return Executor(make_runner, args, backend=backend, workers=workers, address=address)


def fly_paths(scene: str | Path, jobs: list[tuple[list, int]], workers: int = 0, desc: str = "trials",
              chunk: int = 20, progress: bool = True, physics: str | Path | None = None,
              backend: str = "process", address: str | None = None) -> list:
    """Fly ``(path, seed)`` jobs in parallel simulator workers (the scene file with the
    simulator overlay ``physics``, if given); records in job order."""
    indexed = [(i, p, s) for i, (p, s) in enumerate(jobs)]
    chunks = [indexed[lo : lo + chunk] for lo in range(0, len(jobs), chunk)]
    out: list = [None] * len(jobs)
    workers = min(workers or os.cpu_count() or 1, max(1, len(chunks)))
    with tqdm(total=len(jobs), desc=desc, unit="trial", disable=not progress) as bar, \
            executor(scene, workers, physics, backend, address) as ex:
        for _, res in ex.run(_fly_chunk, chunks, progress=bar):
            for i, rec in res:
                out[i] = rec
    return out


# -- main side -----------------------------------------------------------------------------------
def hold_folder(cfg: CollectConfig, flag: str = "collect.out"):
    """Context manager: the trial folder of ``cfg``, created and held by this collector
    (:func:`training.lock.hold` on :data:`LOCK_FILE`) for the block; a second collector on the
    folder fails at once (CollectionLockedError naming this one's pid)."""
    return lock.hold(resolve(cfg.out), LOCK_FILE, "a collection", flag)


def _plan_file(out: Path, cfg: CollectConfig, resume: bool) -> dict:
    """The plan of ``out`` (``plan.json``, written now for a new collection), as read back."""
    f = out / PLAN_FILE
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
        if "paths" not in saved:
            raise ShardError(f"{f} is corrupt: it has no paths")
        return saved
    plans = plan_paths(cfg)
    atomic.write_text(f, json.dumps(ident | {"paths": plans}))
    return json.loads(f.read_text())


def _done_shards(out: Path, plan: ShardPlan, meta: dict) -> set[int]:
    """Indices of the finished shards in ``out``, each checked against the plan; any shard
    file that is not the planned one under its name is refused, naming it."""
    done, owner = set(), {}
    for f in sorted(out.glob("shard_*.npz")):
        t, m = read_shard(f)
        if m.get("collect_hash") != meta["collect_hash"]:
            raise ShardError(f"shard {f} does not belong to this collection; use another --out")
        done.add(plan.check(f, t, m))
        check_unique(f, t.job, owner)
    return done


def collect(cfg: CollectConfig, resume: bool = True, progress: bool = True, flag: str = "collect.out",
            pool: Executor | None = None) -> Path:
    """Collect (or finish collecting) the trials of ``cfg``; returns the output folder.

    ``flag`` names the output folder's setting in errors (``--out`` from the command line).
    ``pool``: an :class:`~training.executor.Executor` to fly on (closed on return); default
    one of ``cfg.backend`` / ``cfg.workers`` / ``cfg.address``. A worker that dies costs only
    the shards it was flying: they are flown again.

    Raises
    ------
    ConfigError
        The scene file is missing or not a scene config (nothing is written then).
    OutDirError
        The output folder cannot be written.
    CollectionLockedError
        Another collector is running in the output folder (nothing is written then).
    ShardError
        The folder holds another collection's trials, or a shard that is not the planned one.
    """
    scene = str(check_scene(cfg.scene, cfg.physics))
    physics = None if cfg.physics is None else str(resolve(cfg.physics))
    # The pool first: a Ray cluster that cannot be reached fails before anything is written.
    with (pool if pool is not None else executor(scene, cfg.workers, physics, cfg.backend, cfg.address)) as ex, \
            hold_folder(cfg, flag) as out:
        collect_into(out, cfg, ex, resume, progress)
    return out


def collect_into(out: Path, cfg: CollectConfig, ex: Executor, resume: bool = True, progress: bool = True) -> None:
    """Fly the shards of ``out``'s plan that are not there yet; the driver writes each one
    (atomically) as it arrives. ``out`` must be held (:func:`hold_folder`); :func:`collect`
    does both. A write the disk refuses is an OutDirError naming the file."""
    for stale in stale_temps(out):
        stale.unlink(missing_ok=True)  # its writer died: the shard is flown again
    saved = _plan_file(out, cfg, resume)
    plan = ShardPlan.from_plan(saved)
    cells = {p["path_id"]: p["cells"] for p in saved["paths"]}
    meta = {"code_version": code_version(), "collect_hash": C.config_hash(_identity(cfg)), "plan_hash": plan.hash}
    done = _done_shards(out, plan, meta)
    todo = [(s, [tuple(int(x) for x in row) for row in jobs]) for s, jobs in enumerate(plan.shards) if s not in done]
    n_jobs = sum(len(j) for j in plan.shards)
    tasks = [(jobs, {pid: cells[pid] for pid in {j[1] for j in jobs}}) for _, jobs in todo]
    with tqdm(total=n_jobs, initial=n_jobs - sum(len(j) for _, j in todo), desc="trials", unit="trial",
              disable=not progress) as bar:
        for i, trials in ex.run(_fly_shard, tasks, progress=bar):
            s, jobs = todo[i]
            f = out / shard_name(s)
            try:
                write_shard(f, trials, meta | {"shard": s, "jobs": [j[0] for j in jobs]})  # removes its temp on failure
            except OSError as e:
                raise atomic.write_failed(f, e) from None


def _identity(cfg: CollectConfig) -> dict:
    """What the trials depend on: the config without where and how fast they are made."""
    d = C.to_dict(cfg)
    for k in ("workers", "out", "backend", "address"):
        d.pop(k)
    return d


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="YAML with a 'collect:' section or collect keys at the top level")
    ap.add_argument("--out", help="output folder (overrides collect.out)")
    ap.add_argument("--workers", type=int, help="parallel workers (default: cores)")
    ap.add_argument("--resume", action="store_true", help="continue an interrupted collection in --out")
    add_arguments(ap)
    add_quiet(ap)
    ap.add_argument("overrides", nargs="*", help="key=value overrides, e.g. eval_trials=50")
    a = ap.parse_args(argv)
    over = C.parse_overrides(a.overrides)
    if a.out:
        over["out"] = a.out
    if a.workers is not None:
        over["workers"] = a.workers
    for k in ("backend", "address"):
        if getattr(a, k) is not None:
            over[k] = getattr(a, k)
    data: dict = {}
    if a.config:
        data = C.read_yaml(a.config)  # the strict loader; a missing or broken file: one line naming it
        if "collect" in data:
            data = data["collect"] if data["collect"] is not None else {}
            if not isinstance(data, dict):
                raise C.ConfigError(f"{a.config}: section 'collect' must be a mapping, got {C.short_repr(data)}")
    cfg = C.load(CollectConfig, None, C._deep_update(dict(data), over))
    return collect(cfg, resume=a.resume, progress=not a.quiet, flag="--out" if a.out else "collect.out")


if __name__ == "__main__":
    setup(quiet_requested())
    try:
        print(main())
    except (ValueError, RuntimeError) as e:
        sys.exit(f"error: {e}")
