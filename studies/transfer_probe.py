"""Can one more tether feature, or more wrapped stops in training, fix the second scene's planned paths?

    python studies/transfer_probe.py [--variants control angle bias wrapped] [--wrapped-paths 60]
        [--wrapped-trials 5] [--wrapped-seed 4242] [--config configs/fit_risk.yaml]
        [--model runs/default/model.pt] [--transfer runs/transfer_200x10/transfer.json ...]
        [--planners runs/transfer_planners/transfer.json runs/transfer_planners_seed1/transfer.json]

A probe for issue 29's second-scene miss, not part of the framework. It refits the default
decomposed model (``--config``'s model settings) on the main job's trials once per variant:

* ``control``: the default's columns, as the main job fits them (so it reproduces the main
  job's model: the check that the probe's refit is the project's);
* ``angle``: column ``tether_bend`` replaced by the taut tether's tether-angle error [m]:
  how far the tether-angle localisation would put the UAV from its cell if the cable lay on
  the taut tether (anchor plus the first segment's direction times the straight distance,
  minus the cell; 0 with no contact). The simulator's localisation leans on the simulated
  cable's angle as far as the camera is occluded (envs.disturbances), so this is the taut
  model's account of that bias;
* ``bias``: the same error times the occlusion, (1 - visibility) x it [m]: the localisation
  bias itself, as the taut tether and the grid's line of sight would have it;
* ``wrapped``: the default's columns, with ``--wrapped-paths`` more training paths flown
  ``--wrapped-trials`` times each (seeds from ``--wrapped-seed``): to random free cells of the
  training scene where the shortest path's last state has the taut tether on two or more
  contacts at a clearance of at least 0.45 m (half of them flown on the planner family's
  route instead), the stops the staircase's collection rarely has (21 of 840 paths).

Each variant is scored on the held-out in-scene trials (ECE, Brier), on the stored random
paths of the wider stairwell (``--transfer``: transfer.py's 200 x 10 files; ECE, Brier), and
on the second scene's planned routes of ``--planners`` (transfer.py --planners files of the
main job's model: each planner's route re-planned with ``--model``, predicted by the variant,
against each file's observed rate; ``within``: inside the Wilson CI or within 0.03). One JSON
line; about 1 min a variant, plus the wrapped paths' flights.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import envs  # noqa: E402
import risk  # noqa: E402
from risk.features import TETHER_BEND  # noqa: E402
import risk.decomposed_fit as F  # noqa: E402
from training import config as C  # noqa: E402
from training.collect_trials import fly_paths, resolve  # noqa: E402
from training.fit_risk import FitConfig, input_rows, load_plans, split_trials, trial_batch  # noqa: E402
from planned_floor import right  # noqa: E402
from training.evaluate import CALIBRATION_TOLERANCE  # noqa: E402
from training.metrics import brier, ece  # noqa: E402
from training.shards import Trials, load_trials  # noqa: E402

VARIANTS = ("control", "angle", "bias", "wrapped")
PLANNERS = ("risk_aware_learned", "risk_aware_default", "additive", "shortest")


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="+", default=["control", "angle", "wrapped"], choices=VARIANTS)
    ap.add_argument("--wrapped-paths", type=int, default=60)
    ap.add_argument("--wrapped-trials", type=int, default=5)
    ap.add_argument("--wrapped-seed", type=int, default=4242)
    ap.add_argument("--config", default="configs/fit_risk.yaml")
    ap.add_argument("--model", default="runs/default/model.pt")
    ap.add_argument("--transfer", nargs="*", default=["runs/transfer_200x10/transfer.json",
                                                      "runs/transfer_200x10_seed1/transfer.json"])
    ap.add_argument("--planners", nargs="*", default=["runs/transfer_planners/transfer.json",
                                                      "runs/transfer_planners_seed1/transfer.json"])
    a = ap.parse_args(argv)
    if a.wrapped_paths < 1 or a.wrapped_trials < 1:
        ap.error("--wrapped-paths and --wrapped-trials must be >= 1")
    return a


def angle_error(ctx: risk.FeatureContext, cells: np.ndarray) -> np.ndarray:
    """Per state, the taut tether's tether-angle error [m]: |anchor + d u - s| with d the
    straight anchor-UAV distance and u the direction of the tether's first segment (towards
    its first contact, or the UAV with none)."""
    a = np.asarray(ctx.anchor, float)
    out = []
    for st in ctx.tether.run(cells):
        poly = ctx.tether.polyline(st)
        p, first = poly[-1], poly[1]
        d, u = np.linalg.norm(p - a), first - a
        nu = np.linalg.norm(u)
        out.append(0.0 if nu < 1e-9 or d < 1e-9 else float(np.linalg.norm(a + d * u / nu - p) * ctx.grid.resolution))
    return np.asarray(out)


def rows_fn(variant: str, ctx, names: tuple[str, ...]):
    """(features, cells) -> the variant's model rows in scene ``ctx``."""
    base = input_rows(names, ctx)
    col = names.index(TETHER_BEND)

    def f(feats, cells):
        r = base(feats, cells)
        if variant in ("angle", "bias"):
            r = r.copy()
            r[:, col] = angle_error(ctx, np.asarray(cells))
            if variant == "bias":
                r[:, col] *= 1.0 - r[:, names.index("visibility")]
        return r
    return f


def wrapped_trials(a, scene_file: Path) -> tuple[Trials, dict]:
    """The ``wrapped`` variant's extra training trials and a summary of them."""
    from planners import NoPathError, ShortestPathPlanner
    from training.paths import planner_path

    scene = envs.Scene(envs.load_config(scene_file))
    ctx, conn, start = scene.feature_context, scene.cfg.grid.connectivity, scene.start_cell
    rng = np.random.default_rng(a.wrapped_seed)
    free = np.argwhere(ctx.grid.viable)
    sp = ShortestPathPlanner(ctx.grid, connectivity=conn)
    paths = []
    for _ in range(200 * a.wrapped_paths):
        if len(paths) == a.wrapped_paths:
            break
        g = tuple(int(v) for v in free[int(rng.integers(len(free)))])
        if g == tuple(start):
            continue
        try:
            p = sp.plan(start, g).path
        except NoPathError:
            continue
        f = risk.path_features(ctx, p)
        if not (f[-1, 5] >= 2 and f[-1, 0] >= 0.45 and len(p) <= 20):
            continue
        if rng.random() < 0.5:
            q = planner_path(ctx, start, g, conn, rng, 20)
            p = q if q is not None and len(q) >= 2 else p
        paths.append(np.asarray(p))
    if len(paths) < a.wrapped_paths:
        raise ValueError(f"--wrapped-paths: found only {len(paths)} such goals in {scene_file}")
    jobs = [(p.tolist(), int(a.wrapped_seed) * 1000 + 10 * i + k) for i, p in enumerate(paths)
            for k in range(a.wrapped_trials)]
    recs = fly_paths(scene_file, jobs, desc="wrapped stops")
    base = 10**7  # path ids of no collection
    t = Trials.from_records(range(base, base + len(jobs)), [base + i // a.wrapped_trials for i in range(len(jobs))],
                            [s for _, s in jobs], recs)
    last = t.fail == t.length - 1
    arrived = (t.fail < 0) | last
    return t, {"paths": len(paths), "trials": len(t), "failed": float((t.fail >= 0).mean()),
               "reached_stop": int(arrived.sum()), "failed_at_stop": int(last.sum())}


def score_transfer(m, variant, names, files) -> list[dict]:
    import transfer as T

    wide = resolve("configs/stairwell_wide.yaml")
    ctx = envs.Scene(envs.load_config(wide)).feature_context
    rf = rows_fn(variant, ctx, names)
    out = []
    for f in files:
        t = json.loads(Path(f).read_text())
        plans = T.held_out_paths(wide, t["paths"], t["seed"])
        pp = t["per_path"]
        if [q["path_id"] for q in plans] != [r["path_id"] for r in pp]:
            raise ValueError(f"{f}: its paths are not transfer.py's draw for seed {t['seed']}")
        failed = np.zeros((len(pp), t["trials_per_path"]), bool)
        for i, r in enumerate(pp):
            failed[i, : r["failures"]] = True
        pred = np.array([risk.path_risk(m.risk(rf(risk.path_features(ctx, q["cells"]), np.asarray(q["cells"]))))
                         for q in plans])
        y = failed.ravel().astype(float)
        p = np.repeat(pred, t["trials_per_path"])
        out.append({"file": f, "seed": t["seed"], "ece": ece(p, y), "brier": brier(p, y)})
    return out


def score_planned(m, variant, names, model_file, files) -> list[dict]:
    from risk.learned import load_model
    from training.evaluate import plan_task

    scene = envs.Scene(envs.load_config(resolve("configs/stairwell_wide.yaml")))
    ctx = scene.feature_context
    rf = rows_fn(variant, ctx, names)
    planning = load_model(resolve(model_file))
    observed = {}
    for f in files:
        for r in json.loads(Path(f).read_text())["per_path"]:
            observed.setdefault((r["task"], r["family"]), []).append((r["failures"], r["trials"]))
    out = []
    for task in sorted(scene.viewpoint_cells):
        for meth in PLANNERS:
            path, _ = plan_task(meth, scene, planning, scene.start_cell, scene.viewpoint_cells[task], 0.0)
            c = np.asarray(path)
            pred = float(risk.path_risk(m.risk(rf(risk.path_features(ctx, c), c))))
            obs = observed.get((task, meth), [])
            within = [right(pred, k, n, CALIBRATION_TOLERANCE) for k, n in obs]
            out.append({"task": task, "method": meth, "states": len(c), "predicted": pred,
                        "observed": [k / n for k, n in obs], "within": within})
    return out


def main(argv: list[str] | None = None) -> dict:
    a = parse(argv)
    cfg = C.load_section(FitConfig, resolve(a.config), "fit", {})
    if cfg.extra_train:
        raise ValueError(f"{a.config} trains on extra_train collections too; this probe refits on collect's trials "
                         "alone (the single-scene default it was written for, commit 61becdf's parent)")
    folder = resolve(cfg.collect.out)
    trials, _ = load_trials(folder)
    is_train, is_val, is_eval = split_trials(trials, load_plans(folder), cfg.seed, cfg.model.val_fraction)
    names = tuple(cfg.feature_names)
    if TETHER_BEND not in names:
        raise ValueError(f"{a.config}: the probe needs the default's tether-bend column (model.tether_bend: true)")
    ctx0 = cfg.scene_context()
    causes = cfg.element_causes()
    out = {"config": a.config, "variants": {}}
    for v in a.variants:
        rows = rows_fn(v, ctx0, names)
        fit_t = trials.select(is_train)
        if v == "wrapped":
            extra, out["wrapped"] = wrapped_trials(a, resolve(cfg.collect.scene))
            fit_t = Trials.concat([fit_t, extra])
        tr = trial_batch(fit_t, causes, names, rows)
        va, ev = (trial_batch(trials.select(k), causes, names, rows) for k in (is_val, is_eval))
        fit = F.fit_decomposed(F.path_set(tr, fit_t.path_id), F.path_set(va, trials.path_id[is_val]), names,
                               cfg.model.decomposed(cfg.seed))
        m = fit.model
        with torch.no_grad():
            p = np.asarray(m.path_risk(ev))
        y = ev.failed.numpy().astype(float)
        planned = score_planned(m, v, names, a.model, a.planners)
        out["variants"][v] = {"pairs": list(m.pair_names), "val_nll": fit.val_nll, "ece": ece(p, y), "brier": brier(p, y),
                              "transfer": score_transfer(m, v, names, a.transfer), "planned": planned,
                              "planned_within": sum(sum(r["within"]) for r in planned),
                              "planned_checks": sum(len(r["within"]) for r in planned)}
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(lambda argv=None: print(json.dumps(main(argv))))
