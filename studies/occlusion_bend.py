"""Can a scene's trials tell line of sight from the tether's bend?

    python studies/occlusion_bend.py [--paths 150] [--seed 0] SCENE [SCENE ...]

For each scene file: ``--paths`` collection paths drawn as fit_risk.py draws its training
paths (:func:`training.paths.random_path`, the three families in turn, up to 20 states, from
the scene's start towards its viewpoints or random cells), and over their states the share
out of the camera's view (visibility < 0.5), the share of those with the taut tether bent
by more than 0.2 rad, and the correlation of visibility with the bend. Where every occluded
state is a bent one, no fit can put the risk on one element rather than the other. No trial
is flown; one JSON line.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def occlusion_and_bend(scene_file: str, paths: int, seed: int) -> dict:
    """The figures of the module docstring for one scene file."""
    import envs
    import risk
    from training.collect_trials import resolve
    from training.paths import FAMILIES, random_path

    scene = envs.Scene(envs.load_config(resolve(scene_file)))
    ctx = scene.feature_context
    rng = np.random.default_rng(seed)
    goals = list(scene.viewpoint_cells.values())
    vis, bend = [], []
    for i in range(paths):
        p = random_path(ctx, scene.start_cell, goals, scene.cfg.grid.connectivity, rng, FAMILIES[i % len(FAMILIES)],
                        max_states=20)
        vis.append(risk.path_features(ctx, p)[:, 1])
        bend.append(risk.features.tether_bend_column(ctx, p))
    v, b = np.concatenate(vis), np.concatenate(bend)
    occ = v < 0.5
    return {"scene": scene_file, "states": int(len(v)), "occluded": float(occ.mean()),
            "occluded_bent": float((b[occ] > 0.2).mean()) if occ.any() else None,
            "occluded_straight_share": float((occ & (b < 0.05)).mean()),
            "corr_visibility_bend": float(np.corrcoef(v, b)[0, 1])}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--paths", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.paths < 2:
        raise ValueError(f"--paths must be >= 2, got {a.paths}")
    out = {"paths": a.paths, "seed": a.seed, "scenes": [occlusion_and_bend(s, a.paths, a.seed) for s in a.scenes]}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main)
