"""Does the taut-tether contact feature say what the simulated cable does?

    python benchmarks/tether_contact_agreement.py [--paths 150] [--workers 2] [--seed 0]

Flies ``--paths`` paths drawn like the training paths of ``fit_risk.py`` (the families of
:func:`training.paths.random_path`, in turn), one trial
each, and at every state the UAV reaches compares the simulated cable (any link touching
the scene when the move ends) with the ``tether_contacts`` feature of two taut-tether
models: on the UAV's grid (obstacles grown by the UAV radius, the model before the
tether had its own grid) and on the tether's grid (grown by the cable radius, what
``Scene.feature_context`` uses). Last line: JSON with, per model, the share of states
with the cable touching when the feature says 0 and when it says >= 1, and the share of
states where the two agree.
"""

from __future__ import annotations

import argparse
import json
from multiprocessing import Pool

import numpy as np

import envs
import risk
from envs.trial import TrialRunner
from training.collect_trials import trial_seed
from training.paths import FAMILIES, random_path


def _models(scene: envs.Scene) -> dict[str, risk.FeatureContext]:
    ctx = scene.feature_context
    return {
        "uav_grid": risk.FeatureContext(ctx.grid, camera=ctx.camera, anchor=ctx.anchor),
        "tether_grid": ctx,
    }


def _fly(jobs: list[tuple[list, int]]) -> list[list[int]]:
    """Per job, the cable-touching flag (0/1) at the end of each move (s_1, s_2, ...)."""
    out = []
    with TrialRunner() as runner:
        sim = runner.sim
        for cells, seed in jobs:
            p = runner.scene.grid.check_path(cells)
            touch: list[int] = []
            if sim.reset(p[0], np.random.default_rng(seed)) is None:
                for cell in p[1:]:
                    res = sim.fly_to(cell)
                    if res.reason is not None:
                        break
                    touch.append(int(sim.n_contacts > 0))
            out.append(touch)
    return out


def main(n_paths: int = 150, workers: int = 2, seed: int = 0) -> dict:
    if n_paths < 1 or workers < 1:
        raise ValueError("--paths and --workers must be >= 1")
    scene = envs.Scene(envs.load_config())
    ctx = scene.feature_context
    rng = np.random.default_rng(seed)
    goals = list(scene.viewpoint_cells.values())
    paths = [
        np.asarray(random_path(ctx, scene.start_cell, goals, scene.cfg.grid.connectivity, rng, FAMILIES[i % len(FAMILIES)], max_states=20))
        for i in range(n_paths)
    ]
    jobs = [(p.tolist(), trial_seed(seed, i, 0)) for i, p in enumerate(paths)]
    chunks = [jobs[w::workers] for w in range(workers)]
    with Pool(workers) as pool:
        flown = pool.map(_fly, chunks)
    touch_by_job = {}
    for w, res in enumerate(flown):
        for j, t in zip(range(w, len(jobs), workers), res):
            touch_by_job[j] = t
    out: dict = {"paths": n_paths, "seed": seed}
    for name, mctx in _models(scene).items():
        feat, touch = [], []
        for j, p in enumerate(paths):
            t = touch_by_job[j]
            c = risk.path_features(mctx, p)[1 : 1 + len(t), risk.FEATURE_NAMES.index("tether_contacts")]
            feat += (c > 0).tolist()
            touch += t
        f, t = np.asarray(feat, bool), np.asarray(touch, bool)
        out[name] = {
            "states": int(len(t)),
            "touching_when_feature_0": round(float(t[~f].mean()), 4) if (~f).any() else None,
            "touching_when_feature_ge1": round(float(t[f].mean()), 4) if f.any() else None,
            "agreement": round(float((f == t).mean()), 4),
        }
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    print(json.dumps(main(a.paths, a.workers, a.seed)))
