"""Fitting speed of risk.learned: ``python benchmarks/bench_fit.py``.

Draws N synthetic trials from known curves (the hand-set defaults) with the paper's model
(independent per-state, per-element failures), fits LearnedRisk to early stopping, and
prints one JSON line: trials, seconds, trials_per_s, epochs, max curve error.
Target (issue 5): >= 10,000 trials fitted in under a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from risk import DEFAULT_CURVES, FEATURE_NAMES
from risk.learned import TrialBatch, fit_learned_risk


def synthetic(n_trials: int, seed: int) -> TrialBatch:
    rng = np.random.default_rng(seed)
    feats, fails, causes = [], [], []
    for _ in range(n_trials):
        n = int(rng.integers(3, 16))
        f = np.column_stack([
            rng.uniform(0.2, 2.5, n), rng.uniform(0, 1, n), rng.uniform(0, 2.0, n),
            rng.uniform(0, np.pi, n), np.linspace(0, rng.uniform(2, 25), n), rng.integers(0, 3, n).astype(float),
        ])
        r = np.column_stack([DEFAULT_CURVES[k](f[:, i]) for i, k in enumerate(FEATURE_NAMES)])
        hit = rng.random(r.shape) < r
        rows = np.flatnonzero(hit.any(axis=1))
        feats.append(f)
        if len(rows):
            fails.append(int(rows[0]))
            causes.append([int(k) for k in np.flatnonzero(hit[rows[0]])])
        else:
            fails.append(None)
            causes.append(None)
    return TrialBatch.from_trials(feats, fails, causes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    train = synthetic(a.trials, a.seed)
    val = synthetic(max(500, a.trials // 5), a.seed + 1)
    torch.set_num_threads(2)
    t = time.perf_counter()
    res = fit_learned_risk(train, val, seed=a.seed)
    sec = time.perf_counter() - t
    x = np.linspace(0.3, 2.0, 50)
    err = max(float(np.abs(res.model.curve(k)(x) - DEFAULT_CURVES[k](x)).max()) for k in FEATURE_NAMES)
    print(json.dumps({"trials": a.trials, "seconds": round(sec, 2), "trials_per_s": round(a.trials / sec, 1),
                      "epochs": res.epochs, "val_nll": round(res.val_nll, 4), "max_curve_error": round(err, 4),
                      "target_seconds": 60}))


if __name__ == "__main__":
    main()
