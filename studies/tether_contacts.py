"""The taut-tether contact feature against the simulated cable: agreement and exposure.

    python studies/tether_contacts.py [--paths 150] [--workers 2] [--seed 0]
        [--results runs/evaluate/results.json] [--planned-trials 60] [--model M]

1. Agreement. Flies ``--paths`` paths drawn like the training paths of ``fit_risk.py``
   (the families of :func:`training.paths.random_path`, in turn), one trial each. At every
   state the UAV reaches, the simulated cable (a link touching the scene when the move
   ends) is compared with the ``tether_contacts`` feature of two taut-tether models: on
   the UAV's grid (obstacles grown by the UAV radius, the model before the tether had
   its own grid) and on the tether's grid (grown by the cable radius, what
   ``Scene.feature_context`` uses).
2. Exposure. Over the states where the feature (tether's grid) says one contact or more:
   the mean move time [s], the mean time with the cable on the scene
   (``MoveResult.contact_time`` [s]), the mean cable exposure (``MoveResult.link_seconds``
   [link s]: touching links integrated over the move, what the snag hazard scales with),
   the charged failures per link second, and the share of such states where the flight
   failed with ``tether_contact`` or ``stuck`` (the failures the contact element is
   charged with), for the training-like paths and, when ``--results`` exists, for every
   planned path of ``evaluate.py`` (``--planned-trials`` trials each); with a model
   (``--model``, default: the one the results file planned with) also the learned contact
   head's mean r at those states.

Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

import envs
import risk
from envs.trial import TrialRunner
from training.collect_trials import trial_seed
from training.evaluate import planning_model
from training.executor import Executor, tick
from training.paths import FAMILIES, random_path

ROOT = Path(__file__).resolve().parents[1]
K_CONTACTS = risk.FEATURE_NAMES.index("tether_contacts")
CHARGED = ("tether_contact", "stuck")


def _fly(runner: TrialRunner, jobs: list[tuple[list, int]]) -> list[list[tuple[int, float, float, float, str | None]]]:
    """Per job and reached state s_1, s_2, ...: (cable touching at the end 0/1, move time [s],
    contact time [s], exposure [link s], failure reason or None); the list stops at the
    failing state."""
    out = []
    sim = runner.sim
    for cells, seed in jobs:
        p = runner.scene.grid.check_path(cells)
        moves = []
        if sim.reset(p[0], np.random.default_rng(seed)) is None:
            for cell in p[1:]:
                res = sim.fly_to(cell)
                moves.append((int(sim.n_contacts > 0), res.time, res.contact_time, res.link_seconds, res.reason))
                if res.reason is not None:
                    break
        out.append(moves)
        tick()
    return out


def fly_all(jobs: list[tuple[list, int]], workers: int, desc: str = "flights") -> list:
    """``_fly`` over ``jobs`` (cells, seed) on ``workers`` processes, in order, with a
    progress bar. Each flight is seeded by its own job, so the chunking does not change it."""
    size = max(1, min(25, -(-len(jobs) // workers)))
    chunks = [jobs[i : i + size] for i in range(0, len(jobs), size)]
    out: list = [None] * len(chunks)
    with tqdm(total=len(jobs), desc=desc, unit="flight") as bar, Executor(TrialRunner, (), workers=workers) as ex:
        for i, res in ex.run(_fly, chunks, progress=bar):
            out[i] = res
    return [m for res in out for m in res]


def agreement(ctx: risk.FeatureContext, paths: list[np.ndarray], flown: list) -> dict:
    """Cable touching vs the contact feature at the end of every completed move."""
    feat, touch = [], []
    for p, moves in zip(paths, flown):
        done = [m for m in moves if m[-1] is None]
        c = risk.path_features(ctx, p)[1 : 1 + len(done), K_CONTACTS]
        feat += (c > 0).tolist()
        touch += [m[0] for m in done]
    f, t = np.asarray(feat, bool), np.asarray(touch, bool)
    return {
        "states": int(len(t)),
        "touching_when_feature_0": round(float(t[~f].mean()), 4) if (~f).any() else None,
        "touching_when_feature_ge1": round(float(t[f].mean()), 4) if f.any() else None,
        "agreement": round(float((f == t).mean()), 4),
    }


def exposure(ctx: risk.FeatureContext, paths: list[np.ndarray], flown: list, model=None) -> dict:
    """Move time, cable contact time, exposure and charged failures over the states in contact."""
    dt, ct, ls, fail, r = [], [], [], [], []
    for p, moves in zip(paths, flown):
        f = risk.path_features(ctx, p)
        rc = model.risk(model.rows(ctx, p, f))[:, model.feature_names.index("tether_contacts")] if model is not None else None
        for i, (_, t, c, links, reason) in enumerate(moves, start=1):
            if f[i, K_CONTACTS] < 1:
                continue
            dt.append(t)
            ct.append(c)
            ls.append(links)
            fail.append(reason in CHARGED)
            if rc is not None:
                r.append(rc[i])
    if not dt:
        return {"contact_states": 0}
    out = {
        "contact_states": len(dt),
        "move_time_s": round(float(np.mean(dt)), 3),
        "cable_contact_s": round(float(np.mean(ct)), 3),
        "exposure_link_s": round(float(np.mean(ls)), 3),
        "charged_failures_per_state": round(float(np.mean(fail)), 4),
        "charged_failures_per_link_s": round(float(np.sum(fail) / np.sum(ls)), 4) if np.sum(ls) > 0 else None,
    }
    if r:
        out["learned_contact_r_per_state"] = round(float(np.mean(r)), 4)
    return out


def main(n_paths: int = 150, workers: int = 2, seed: int = 0, results: Path | None = None,
         planned_trials: int = 60, model_path: Path | None = None) -> dict:
    if n_paths < 1 or workers < 1 or planned_trials < 1:
        raise ValueError("--paths, --workers and --planned-trials must be >= 1")
    scene = envs.Scene(envs.load_config())
    ctx = scene.feature_context
    model = None
    if model_path is not None and Path(model_path).is_file():
        from risk.learned import load_model

        model = load_model(model_path)
    rng = np.random.default_rng(seed)
    goals = list(scene.viewpoint_cells.values())
    conn = scene.cfg.grid.connectivity
    paths = [np.asarray(random_path(ctx, scene.start_cell, goals, conn, rng, FAMILIES[i % len(FAMILIES)], max_states=20))
             for i in range(n_paths)]
    flown = fly_all([(p.tolist(), trial_seed(seed, i, 0)) for i, p in enumerate(paths)], workers, "training-like paths")
    uav_ctx = risk.FeatureContext(ctx.grid, camera=ctx.camera, anchor=ctx.anchor)
    out: dict = {
        "paths": n_paths,
        "seed": seed,
        "agreement": {"uav_grid": agreement(uav_ctx, paths, flown), "tether_grid": agreement(ctx, paths, flown)},
        "exposure": {"training_like": exposure(ctx, paths, flown, model)},
    }
    if results is not None and Path(results).is_file():
        planned = [(f"{t}/{m}", np.asarray(d["path"]))
                   for t, per in json.loads(Path(results).read_text())["tasks"].items()
                   for m, d in per.items() if d.get("path")]
        jobs = [(p.tolist(), trial_seed(seed + 1, j, k)) for j, (_, p) in enumerate(planned) for k in range(planned_trials)]
        flown_p = fly_all(jobs, workers, "planned paths")
        for j, (label, p) in enumerate(planned):
            runs = flown_p[j * planned_trials : (j + 1) * planned_trials]
            out["exposure"][label] = exposure(ctx, [p] * planned_trials, runs, model)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--results", type=Path, default=ROOT / "runs/evaluate/results.json")
    ap.add_argument("--planned-trials", type=int, default=60)
    ap.add_argument("--model", type=Path, help="default: the model the results file planned with")
    a = ap.parse_args()
    model = a.model or (planning_model(a.results) if Path(a.results).is_file() else None)
    print(json.dumps(main(a.paths, a.workers, a.seed, a.results, a.planned_trials, model)))
