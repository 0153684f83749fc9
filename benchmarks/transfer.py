"""Transfer: does a fitted risk model stay calibrated in a scene it never saw?

    python benchmarks/transfer.py [--scene configs/stairwell_wide.yaml] [--model runs/default/model.pt]
        [--paths 20] [--trials 100] [--workers 0] [--seed 0] [--out runs/transfer]

Scores a fitted :class:`risk.learned.LearnedRisk` (``training/fit_risk.py``, fitted in
``configs/staircase.yaml``) on held-out paths of another scene. The paths are drawn as the
default fit draws its held-out paths (:func:`training.collect_trials.plan_paths` with the
``collect`` settings of ``configs/fit_risk.yaml``, the scene and seed replaced: the planned
paths to the scene's viewpoints first, then the planner / shortest / walk families), keeping
the first ``--paths`` distinct ones. Each is flown ``--trials`` times
(:func:`training.collect_trials.fly_paths`, trial k of path i seeded with
``trial_seed(seed, i, k)``).

Measured, over all trials pooled: ECE and Brier score of the predicted path risk (Eq. 3)
against the outcomes, for the learned model, the hand-set curves (``risk.paper_elements``
with ``configs/risk_curves.yaml``) and a constant predictor at the observed base rate (its
Brier score is base_rate * (1 - base_rate), its ECE 0). Per path: the learned predicted risk,
the hand-set one, the observed failure rate with its Wilson 95% CI, and whether the learned
prediction is inside the CI and within 0.03 of it (``training.evaluate``'s tolerance), with
the counts of such paths. Prints the result as one JSON line, writes it to
``OUT/transfer.json`` and a figure of predicted vs observed risk to ``OUT/transfer.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np

import envs
import risk
from risk.learned import LearnedRisk
from training import atomic
from training import config as C
from training.collect_trials import fly_paths, plan_paths, resolve, trial_seed
from training.evaluate import CALIBRATION_TOLERANCE
from training.fit_risk import FitConfig
from training.metrics import brier, ci_gap, ece, per_path

FIT_CONFIG = "configs/fit_risk.yaml"
CURVES = "configs/risk_curves.yaml"


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="configs/stairwell_wide.yaml", help="scene config the model never saw")
    ap.add_argument("--physics", default=None,
                    help="simulator overlay (default: the one the model's trials were flown with, collect.physics)")
    ap.add_argument("--model", default="runs/default/model.pt", help="LearnedRisk model file (fit_risk.py)")
    ap.add_argument("--paths", type=int, default=20, help="distinct held-out paths")
    ap.add_argument("--trials", type=int, default=100, help="trials per path")
    ap.add_argument("--workers", type=int, default=0, help="simulator processes (0 = cores)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the paths and the trials")
    ap.add_argument("--out", default="runs/transfer", help="output folder")
    return ap.parse_args(argv)


def check_args(a: argparse.Namespace) -> tuple[Path, LearnedRisk]:
    """The scene file and the model; ValueError naming the bad argument."""
    for flag, v, lo in (("--paths", a.paths, 1), ("--trials", a.trials, 1), ("--workers", a.workers, 0)):
        if v < lo:
            raise ValueError(f"{flag} must be >= {lo}, got {v}")
    scene = resolve(a.scene)
    if not scene.is_file():
        raise ValueError(f"--scene: scene file {scene} does not exist")
    return scene, LearnedRisk.load(resolve(a.model))  # ValueError: "model file ... does not exist"


def held_out_paths(scene: Path, n: int, seed: int) -> list[dict]:
    """The first ``n`` distinct held-out paths of the default fit's plan in ``scene``. The plan
    draws its paths in order, so a longer plan only appends: it grows until ``n`` are distinct."""
    base = C.load_section(FitConfig, resolve(FIT_CONFIG), "fit").collect
    m = n
    while True:
        cfg = dataclasses.replace(base, scene=str(scene), seed=seed, eval_paths=m, train_paths=0)
        seen, plans = set(), []
        for p in plan_paths(cfg):
            key = tuple(map(tuple, p["cells"]))
            if key not in seen:
                seen.add(key)
                plans.append(p)
        if len(plans) >= n:
            return plans[:n]
        if m >= 5 * n:
            raise RuntimeError(f"only {len(plans)} distinct paths among {m} drawn in {scene}")
        m += n - len(plans)


def fly(scene: Path, plans: list[dict], trials: int, seed: int, workers: int, physics: str | None = None) -> np.ndarray:
    """(paths, trials) bool array: did trial k of path i fail (simulator overlay ``physics``)."""
    jobs = [(p["cells"], trial_seed(seed, p["path_id"], k)) for p in plans for k in range(trials)]
    recs = fly_paths(scene, jobs, workers, desc="transfer trials", physics=physics)
    return np.array([not r.success for r in recs]).reshape(len(plans), trials)


def predictions(scene: Path, model: LearnedRisk, plans: list[dict]) -> dict[str, np.ndarray]:
    """Predicted path risk (Eq. 3) per path: learned model and hand-set curves."""
    ctx = envs.Scene(envs.load_config(scene)).feature_context
    hand = risk.paper_elements(ctx, risk.load_curves(resolve(CURVES)))
    cols = [risk.FEATURE_NAMES.index(n) for n in model.feature_names]
    learned, default = [], []
    for p in plans:
        feats = risk.path_features(ctx, p["cells"])
        learned.append(risk.path_risk(model.risk(feats[:, cols])))
        default.append(risk.path_risk(risk.risk_table(p["cells"], hand)))
    return {"learned": np.array(learned), "default_curves": np.array(default)}


def score(pred: dict[str, np.ndarray], failed: np.ndarray) -> dict[str, dict]:
    """ECE and Brier per predictor, over all trials pooled; adds the constant predictor."""
    y = failed.ravel().astype(float)
    pred = pred | {"constant": np.full(len(failed), y.mean())}
    per_trial = {k: np.repeat(v, failed.shape[1]) for k, v in pred.items()}
    return {k: {"ece": ece(v, y), "brier": brier(v, y)} for k, v in per_trial.items()}


def path_rows(plans: list[dict], pred: dict[str, np.ndarray], failed: np.ndarray) -> list[dict]:
    """Per path: predictions, observed failure rate, Wilson 95% CI, inside / within tolerance."""
    n, t = failed.shape
    stats = per_path(np.repeat(np.arange(n), t), np.repeat(pred["learned"], t), failed.ravel())
    rows = []
    for i, p in enumerate(plans):
        s = stats[i]
        gap = ci_gap(s["predicted"], (s["ci_low"], s["ci_high"]))
        rows.append({"path_id": p["path_id"], "family": p["family"], "states": len(p["cells"]),
                     "predicted": s["predicted"], "predicted_default_curves": float(pred["default_curves"][i]),
                     "trials": s["trials"], "failures": s["failures"], "observed": s["observed"],
                     "ci": [s["ci_low"], s["ci_high"]], "inside_ci": gap == 0.0,
                     "within_tolerance": abs(gap) <= CALIBRATION_TOLERANCE})
    return rows


def figure(path: Path, rows: list[dict], title: str) -> None:
    """Predicted vs observed failure rate per path, Wilson 95% CIs, both predictors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    o = np.array([r["observed"] for r in rows])
    ci = np.array([r["ci"] for r in rows])
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="perfect calibration")
    for key, fmt, label in (("predicted", "o", "learned r_k"), ("predicted_default_curves", "x", "hand-set curves")):
        ax.errorbar([r[key] for r in rows], o, yerr=[o - ci[:, 0], ci[:, 1] - o], fmt=fmt, ms=4, capsize=2,
                    label=f"{label} (95% CI)")
    ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="predicted path risk (Eq. 3)", ylabel="observed failure rate", title=title)
    ax.legend(loc="upper left")
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark; returns the result (also printed and written to --out)."""
    a = parse(argv)
    scene, model = check_args(a)
    out = atomic.prepare_out(resolve(a.out))
    plans = held_out_paths(scene, a.paths, a.seed)
    physics = a.physics if a.physics is not None else model.config.get("run", {}).get("collect", {}).get("physics")
    failed = fly(scene, plans, a.trials, a.seed, a.workers, physics)
    pred = predictions(scene, model, plans)
    rows = path_rows(plans, pred, failed)
    result = {"scene": str(scene), "model": str(resolve(a.model)),
              "model_scene": model.config.get("run", {}).get("collect", {}).get("scene"), "physics": physics,
              "seed": a.seed, "paths": len(rows), "trials_per_path": a.trials, "trials": int(failed.size),
              "failures": int(failed.sum()), "base_rate": float(failed.mean()), **score(pred, failed),
              "tolerance": CALIBRATION_TOLERANCE, "inside_ci": sum(r["inside_ci"] for r in rows),
              "within_tolerance": sum(r["within_tolerance"] for r in rows), "per_path": rows}
    line = json.dumps(result)
    atomic.write_text(out / "transfer.json", line + "\n")
    figure(out / "transfer.png", rows, f"{Path(a.model).name} in {scene.stem}: {len(rows)} paths x {a.trials}")
    print(line)
    return result


if __name__ == "__main__":
    try:
        main()
    except (ValueError, RuntimeError) as e:  # ConfigError, bad arguments, a dead worker
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
