"""Throughput of the TetheredStair simulator; last line: JSON with physics_steps_per_s,
realtime_factor, trials_per_s (10-state path, full scene, tether on) and env_steps_per_s.

    python benchmarks/bench_env.py [--trials 20] [--env-steps 60]
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers TetheredStair-v0)
from envs.trial import TrialRunner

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


def main(trials: int = 20, env_steps: int = 60) -> dict:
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
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--env-steps", type=int, default=60)
    a = ap.parse_args()
    print(json.dumps(main(a.trials, a.env_steps)))
