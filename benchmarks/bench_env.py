"""Throughput of the TetheredStair simulator; last line: JSON.

Keys:

- ``physics_steps_per_s``, ``realtime_factor``, ``trials_per_s``, ``mean_trial_sim_time_s``:
  ``--trials`` flights of a 10-state straight path in the full scene, tether on (the
  cheapest case; kept for comparison with earlier runs).
- ``env_steps_per_s``: random actions in ``TetheredStair-v0``.
- ``collect_trials_per_s``: the first ``--collect-jobs`` jobs of the main job's plan
  (``configs/fit_risk.yaml``: the paths and seeds ``python training/fit_risk.py`` flies, in
  its order), flown on one core in this process.
- ``collect_sim_time_s``, ``collect_realtime_factor``: their mean simulated time [s] per
  trial, and simulated seconds per wall second (what a physics change that makes trials
  longer or shorter does to ``collect_trials_per_s`` without costing more per step).
- ``engine_share``: the share of those trials' wall time spent inside
  ``pybullet.stepSimulation``, measured in the same flights (two ``perf_counter`` calls
  around each step; their cost, well under 1 us a step, counts as outside the engine).

    python benchmarks/bench_env.py [--trials 20] [--env-steps 60] [--collect-jobs 200]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
import types
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet

import envs  # noqa: F401  (registers TetheredStair-v0)
import envs.sim
from envs.trial import TrialRunner

ROOT = Path(__file__).resolve().parents[1]
PATH10 = [(2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 18), (6, 8, 18), (7, 8, 18), (8, 8, 18), (9, 8, 18), (10, 8, 18), (11, 8, 18)]


def _trials(cfg, trials: int) -> tuple[float, float, float]:
    """Physics steps, simulated time [s] and wall time [s] of ``trials`` flights of PATH10."""
    runner = TrialRunner(cfg)
    runner.fly_path(PATH10, seed=0)  # warm-up (numba, caches)
    steps = sim_time = 0.0
    t0 = time.perf_counter()
    for s in range(trials):
        rec = runner.fly_path(PATH10, seed=s)
        steps += rec.physics_steps
        sim_time += rec.sim_time
    wall = time.perf_counter() - t0
    runner.close()
    return steps, sim_time, wall


def collect_jobs(n: int, config: Path = ROOT / "configs" / "fit_risk.yaml") -> tuple[str, list[tuple[list, int]]]:
    """The scene file and the first ``n`` (cells, seed) jobs of the collection ``config``
    plans, in the order the collector flies them."""
    from training.collect_trials import CollectConfig, plan_paths, resolve
    from training.config import read_yaml, to_dict
    from training.shards import ShardPlan

    raw = read_yaml(config)  # the project's strict loader (risk.yamlio)
    cfg = CollectConfig(**raw.get("collect", {}))
    paths = plan_paths(cfg)
    plan = ShardPlan.from_plan({"config": to_dict(cfg), "paths": paths})
    cells = {p["path_id"]: p["cells"] for p in paths}
    jobs = [(cells[int(pid)], int(seed)) for shard in plan.shards for _j, pid, _k, seed in shard][:n]
    return str(resolve(cfg.scene)), jobs


@contextlib.contextmanager
def engine_clock():
    """Time every ``stepSimulation`` the simulator makes while active; yields a one-item
    list holding the seconds spent inside it so far."""
    spent = [0.0]
    step = pybullet.stepSimulation
    clock = time.perf_counter

    def timed(*args, **kw):
        t = clock()
        out = step(*args, **kw)
        spent[0] += clock() - t
        return out

    proxy = types.SimpleNamespace(**vars(pybullet))
    proxy.stepSimulation = timed
    saved = envs.sim.p
    envs.sim.p = proxy
    try:
        yield spent
    finally:
        envs.sim.p = saved


def collect_speed(n: int) -> tuple[float, float, float]:
    """``collect_trials_per_s``, ``engine_share`` and the mean simulated time [s] per trial
    of the first ``n`` collection jobs."""
    scene, jobs = collect_jobs(n)
    runner = TrialRunner(scene)
    runner.fly_path(*jobs[0])  # warm-up
    sim_time = 0.0
    with engine_clock() as spent:
        t0 = time.perf_counter()
        for cells, seed in jobs:
            sim_time += runner.fly_path(cells, seed).sim_time
        wall = time.perf_counter() - t0
    runner.close()
    return len(jobs) / wall, spent[0] / wall, sim_time / len(jobs)


def main(trials: int = 20, env_steps: int = 60, collect: int = 200) -> dict:
    steps, sim_time, wall = _trials(None, trials)
    env = gym.make("TetheredStair-v0")
    env.reset(seed=0)
    n = 0
    rng = np.random.default_rng(0)
    t1 = time.perf_counter()
    while n < env_steps:
        _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        n += 1
        if term or trunc:
            env.reset(seed=n)
    env_wall = time.perf_counter() - t1
    env.close()
    out = {
        "physics_steps_per_s": round(steps / wall, 1),
        "realtime_factor": round(sim_time / wall, 2),
        "trials_per_s": round(trials / wall, 3),
        "env_steps_per_s": round(env_steps / env_wall, 2),
        "trials": trials,
        "mean_trial_sim_time_s": round(sim_time / trials, 2),
    }
    if collect:
        rate, share, per_trial = collect_speed(collect)
        out |= {"collect_trials_per_s": round(rate, 3), "engine_share": round(share, 3), "collect_jobs": collect,
                "collect_sim_time_s": round(per_trial, 2), "collect_realtime_factor": round(rate * per_trial, 2)}
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--env-steps", type=int, default=60)
    ap.add_argument("--collect-jobs", type=int, default=200,
                    help="jobs of the main job's plan to fly for collect_trials_per_s (0: skip)")
    a = ap.parse_args()
    for k in ("trials", "env_steps", "collect_jobs"):
        if getattr(a, k) < 0 or (k != "collect_jobs" and getattr(a, k) < 1):
            ap.error(f"--{k.replace('_', '-')} must be positive, got {getattr(a, k)}")
    print(json.dumps(main(a.trials, a.env_steps, a.collect_jobs)))
