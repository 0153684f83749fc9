"""Transfer: does a fitted risk model stay calibrated in a scene it never saw?

    python benchmarks/transfer.py [--scene configs/stairwell_wide.yaml] [--model runs/default/model.pt]
        [--paths 20] [--trials 100] [--workers 0] [--seed 0] [--out runs/transfer] [--free-width]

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

``--planners`` scores the paths the planners pick instead (issue 29): every viewpoint of the
scene planned from its start by each of :data:`PLANNERS` (the learned ones on the model, the
pessimistic one with ``--kappa``), each flown ``--trials`` times with the viewpoint's trial
seeds (the same for every planner); ``per_path`` rows carry ``task`` and ``family`` (the
planner) and ``planners`` counts, per planner, the paths inside the CI / within tolerance.

``--free-width`` also refits the model with one more element beyond its own, the free
width (:func:`risk.features.free_width_field`: the narrowest free width [m] through a cell,
which the simulator's gap turbulence depends on and no paper feature sees), and scores it
beside the model on the same held-out paths and trials. The refit uses the model's OWN
training trials (``collect.out`` of the ``fit_risk.py`` run config stored in the model file,
checked to be complete and of the model's collection hash), fit_risk's train / validation
split, hyper-parameters, seed and model kind (a joint head sees the free width too; a
decomposed model gets a free-width curve and the pair selection may pick pairs with it, by
the same test as the model's own pairs)
(:func:`training.fit_risk.split_trials`, :func:`training.fit_risk.trial_batch`), the free
width computed in the training scene (its grid under the collection's simulator overlay)
and, for the held-out paths, in the new scene. So the refit differs from the model in that
column alone. The failure reasons whose cause sets the free width joins are
:data:`TURBULENCE_REASONS` (what confined-flow turbulence does to the UAV). Results under
``free_width``: ``learned`` (ECE, Brier), ``inside_ci`` / ``within_tolerance`` path counts,
``in_scene`` (ECE, Brier on the training scene's held-out eval trials, for the model and the
refit), the fit's epochs and losses; per path ``predicted_free_width``,
``inside_ci_free_width`` and ``within_tolerance_free_width``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

import envs
import risk
from risk.decomposed import check_kappa
from risk.decomposed_fit import fit_decomposed, path_set
from risk.features import FREE_WIDTH
from risk.learned import LearnedRisk, fit_learned_risk, load_model
from training import atomic
from training import config as C
from training.collect_trials import fly_paths, plan_paths, resolve, scene_context, trial_seed
from training.evaluate import CALIBRATION_TOLERANCE
from training.fit_risk import FitConfig, model_trials, route_ids, split_trials, trial_batch
from training.metrics import brier, ci_gap, ece, ece_null, per_path

FIT_CONFIG = "configs/fit_risk.yaml"
CURVES = "configs/risk_curves.yaml"
TURBULENCE_REASONS = ("collision_wall", "collision_railing", "near_collision", "loss_of_control", "oscillation")
"""Failure reasons the free width joins the cause sets of: gap turbulence pushes the UAV into
a surface (a collision or a near-collision abort) or shakes it past its tilt limit (loss of
control, or a sustained oscillation when that detector is on)."""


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
    ap.add_argument("--planners", action="store_true",
                    help="score the paths the planners pick (every viewpoint x PLANNERS) instead of held-out paths")
    ap.add_argument("--kappa", type=float, default=1.0, help="--planners: kappa of risk_aware_pessimistic")
    ap.add_argument("--free-width", action="store_true",
                    help="also refit the model with a seventh element, the free width, on its own training trials")
    return ap.parse_args(argv)


def check_args(a: argparse.Namespace) -> tuple[Path, Any]:
    """The scene file and the model; ValueError naming the bad argument."""
    for flag, v, lo in (("--paths", a.paths, 1), ("--trials", a.trials, 1), ("--workers", a.workers, 0)):
        if v < lo:
            raise ValueError(f"{flag} must be >= {lo}, got {v}")
    scene = resolve(a.scene)
    if not scene.is_file():
        raise ValueError(f"--scene: scene file {scene} does not exist")
    model = load_model(resolve(a.model))  # ValueError: "model file ... does not exist"
    if a.planners and a.free_width:
        raise ValueError("--planners and --free-width: the free-width refit is scored on held-out paths; "
                         "run them separately")
    try:
        check_kappa(a.kappa)
    except ValueError as e:
        raise ValueError(f"--kappa: {e}") from None
    if a.free_width and FREE_WIDTH in model.feature_names:
        raise ValueError(f"--free-width: {a.model} has a {FREE_WIDTH!r} column already; refit a model without it")
    return scene, model


PLANNERS = ("risk_aware_learned", "risk_aware_pessimistic", "risk_aware_default", "additive", "shortest")
"""The planners of ``--planners`` (``training.evaluate``'s planner methods)."""


def planned_paths(scene: Path, physics: str | None, model, kappa: float) -> list[dict]:
    """Every viewpoint of ``scene`` planned from its start by each of :data:`PLANNERS` (the
    learned ones with ``model``), in the scene's grid under the simulator overlay
    ``physics``. ``path_id`` is the viewpoint's index, so every planner's path to a viewpoint
    is flown with the same trial seeds."""
    from training.evaluate import plan_task

    overlay = None if physics is None else resolve(str(physics))
    sc = envs.Scene(envs.load_config(resolve(str(scene)), overlay=overlay))
    plans = []
    for i, (task, goal) in enumerate(sc.viewpoint_cells.items()):
        for method in PLANNERS:
            cells, secs = plan_task(method, sc, model, sc.start_cell, goal, kappa)
            plans.append({"path_id": i, "task": task, "family": method, "cells": np.asarray(cells),
                          "plan_seconds": secs})
    return plans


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


def model_rows(names: tuple[str, ...], ctx: risk.FeatureContext):
    """``(features, cells) -> rows`` of a model's input columns ``names`` from a trial's
    paper features and cells in ``ctx`` (:func:`risk.feature_rows`)."""
    return lambda features, cells: risk.feature_rows(ctx, cells, names, features)


def predictions(ctx: risk.FeatureContext, model: LearnedRisk, plans: list[dict],
                refits: dict[str, LearnedRisk] | None = None) -> dict[str, np.ndarray]:
    """Predicted path risk (Eq. 3) per path: learned model, hand-set curves and each of
    ``refits`` (by its key)."""
    hand = risk.paper_elements(ctx, risk.load_curves(resolve(CURVES)))
    models = {"learned": model} | (refits or {})
    out: dict[str, list] = {k: [] for k in (*models, "default_curves")}
    for p in plans:
        feats = risk.path_features(ctx, p["cells"])
        for k, m in models.items():
            out[k].append(risk.path_risk(m.risk(m.rows(ctx, p["cells"], feats))))
        out["default_curves"].append(risk.path_risk(risk.risk_table(p["cells"], hand)))
    return {k: np.array(v) for k, v in out.items()}


# -- the free-width refit ------------------------------------------------------------------------
def fit_config(model, model_path: Path) -> FitConfig:
    """The ``fit_risk.py`` run config stored in the model file (``config["run"]``)."""
    run = model.config.get("run")
    if not isinstance(run, dict) or not isinstance(run.get("collect"), dict):
        raise ValueError(f"--free-width: model file {model_path} holds no fit_risk.py run config (config['run']), "
                         "so its training trials are unknown; refit it with python training/fit_risk.py")
    return C.load(FitConfig, None, run)


def cause_sets(causes: dict[str, list[str]], names: tuple[str, ...]) -> dict[str, list[str]]:
    """The run's cause sets (failure reason -> element names) for a model of heads ``names``:
    restricted to ``names``, and with the free width, if it is one of them, added to the sets
    of :data:`TURBULENCE_REASONS`. A set left empty is dropped: that reason then points to
    any element (the paper's generic term)."""
    out = {}
    for reason, els in causes.items():
        els = [e for e in els if e in names and e != FREE_WIDTH]
        els += [FREE_WIDTH] if FREE_WIDTH in names and reason in TURBULENCE_REASONS else []
        if els:
            out[reason] = els
    return out


def refit(model, model_path: Path) -> dict:
    """Refit the model's kind on its own training trials with the free width as one more
    column.

    Returns ``{"models": {"free_width": model}, "info": {...}}``, the refit of the model's
    class (``LearnedRisk`` or ``DecomposedRisk``). ``info`` is what the JSON reports of the
    fit: feature names, interaction, trials folder, trial counts, cause sets, ``fit`` (epochs
    and losses; for a decomposed model its pairs, validation NLL, pair selection and the
    held-out shares) and ``in_scene``: ECE / Brier on the training scene's held-out eval
    trials of the model and of the refit."""
    cfg = fit_config(model, model_path)
    if cfg.extra_train:
        raise ValueError(f"--free-width: the model in {model_path} also trained on {len(cfg.extra_train)} "
                         "extra_train collection(s); this refit reads its main collection only, so it would not "
                         "be the model's fit with one more column")
    trials, plans = model_trials(cfg, model, model_path, "--free-width")
    ctx = scene_context(cfg.collect.scene, cfg.collect.physics)
    masks = split_trials(trials, plans, cfg.seed, cfg.model.val_fraction)
    own_names = tuple(model.feature_names)
    names = own_names + (FREE_WIDTH,)
    run_causes = cfg.element_causes()
    m = cfg.model
    info: dict = {"feature_names": list(names), "interaction": getattr(model, "interaction", "pairs"),
                  "trials_folder": str(resolve(cfg.collect.out)),
                  "trials": {k: int(v.sum()) for k, v in zip(("train", "val", "eval"), masks)},
                  "causes": cause_sets(run_causes, names)}
    own = trial_batch(trials.select(masks[2]), cause_sets(run_causes, own_names), own_names,
                      model_rows(own_names, ctx))
    with torch.no_grad():
        info["in_scene"] = {"model": _ece_brier(np.asarray(model.path_risk(own)), own)}
    causes = cause_sets(run_causes, names)
    tb, vb, eb = (trial_batch(trials.select(k), causes, names, model_rows(names, ctx)) for k in masks)
    if isinstance(model, LearnedRisk):
        fit = fit_learned_risk(tb, vb, feature_names=names, hidden=m.hidden, lr=m.lr, max_epochs=m.max_epochs,
                               patience=m.patience, batch_size=m.batch_size, seed=cfg.seed,
                               interaction=model.interaction)
        new = fit.model
        info["fit"] = {"epochs": fit.epochs, "train_nll": fit.train_nll, "val_nll": fit.val_nll}
    else:  # curves and pair elements: fit_risk's decomposed fit, the free width one more curve
        routes = route_ids(trials)  # the bootstrap and z-test unit, as in fit_risk's fit
        dfit = fit_decomposed(path_set(tb, routes[masks[0]]), path_set(vb, routes[masks[1]]),
                              names, m.decomposed(cfg.seed))
        new = dfit.model
        info["fit"] = {"pairs": list(new.pair_names), "val_nll": dfit.val_nll,
                       "curves_val_nll": dfit.curves_val_nll, "pair_selection": dfit.selection,
                       "seconds": dfit.seconds["total"]}
        ev, conv = trials.select(masks[2]), model_rows(names, ctx)  # fit_risk's shares: held-out paths, per trial
        shares = risk.element_shares(new, [conv(ev.trial_features(t), ev.trial_cells(t)) for t in range(len(ev))])
        info["fit"] |= {"shares": shares, "one_feature_share": risk.one_feature_share(new, shares)}
    with torch.no_grad():
        info["in_scene"][FREE_WIDTH] = _ece_brier(np.asarray(new.path_risk(eb)), eb)
    return {"models": {FREE_WIDTH: new}, "info": info}


def _ece_brier(pred: np.ndarray, batch) -> dict[str, float]:
    y = batch.failed.numpy().astype(float)
    return {"ece": ece(pred, y), "brier": brier(pred, y)}


def score(pred: dict[str, np.ndarray], failed: np.ndarray) -> dict[str, dict]:
    """ECE and Brier per predictor, over all trials pooled; adds the constant predictor."""
    y = failed.ravel().astype(float)
    pred = pred | {"constant": np.full(len(failed), y.mean())}
    per_trial = {k: np.repeat(v, failed.shape[1]) for k, v in pred.items()}
    return {k: {"ece": ece(v, y), "brier": brier(v, y)} for k, v in per_trial.items()}


def ci_checks(predicted: np.ndarray, failed: np.ndarray) -> list[dict]:
    """Per path (row of ``failed``, (paths, trials)): :func:`training.metrics.per_path`'s
    stats of ``predicted`` (one path risk per path) and whether it is inside the observed
    failure rate's Wilson 95% CI and within ``CALIBRATION_TOLERANCE`` of it."""
    n, t = failed.shape
    stats = per_path(np.repeat(np.arange(n), t), np.repeat(predicted, t), failed.ravel())
    out = []
    for i in range(n):
        s = stats[i]
        gap = ci_gap(s["predicted"], (s["ci_low"], s["ci_high"]))
        out.append(s | {"inside_ci": gap == 0.0, "within_tolerance": abs(gap) <= CALIBRATION_TOLERANCE})
    return out


def path_rows(plans: list[dict], pred: dict[str, np.ndarray], failed: np.ndarray) -> list[dict]:
    """Per path: predictions, observed failure rate, Wilson 95% CI, inside / within tolerance;
    with a ``free_width`` prediction also its own inside / within tolerance."""
    rows = []
    fw = ci_checks(pred[FREE_WIDTH], failed) if FREE_WIDTH in pred else None
    for i, (p, s) in enumerate(zip(plans, ci_checks(pred["learned"], failed))):
        row = {"path_id": p["path_id"], "family": p["family"], "states": len(p["cells"]),
               **{k: p[k] for k in ("task", "plan_seconds") if k in p},
               **({"cells": np.asarray(p["cells"]).tolist()} if "task" in p else {}),  # a planned route's own cells
               "predicted": s["predicted"], "predicted_default_curves": float(pred["default_curves"][i]),
               "trials": s["trials"], "failures": s["failures"], "observed": s["observed"],
               "ci": [s["ci_low"], s["ci_high"]], "inside_ci": s["inside_ci"],
               "within_tolerance": s["within_tolerance"]}
        if fw is not None:
            row |= {"predicted_free_width": fw[i]["predicted"], "inside_ci_free_width": fw[i]["inside_ci"],
                    "within_tolerance_free_width": fw[i]["within_tolerance"]}
        rows.append(row)
    return rows


def intervals(ctx, model, plans: list[dict], rows: list[dict]) -> dict | None:
    """For an ensemble model: each path's 90% interval of the members (added to its row) and
    the coverage, as ``training/fit_risk.py`` reports it in-scene (``ci``: the observed
    rate's Wilson 95% CI overlaps the interval; ``plain``: the rate lies inside it)."""
    if getattr(model, "members", 1) < 2:
        return None
    for p, r in zip(plans, rows):
        x = model.rows(ctx, p["cells"])
        _, r["interval_low"], r["interval_high"] = model.interval(x)
        _, r["members_low"], r["members_high"] = model.interval(x, dispersion=False)
    out: dict = {"members": model.members, "dispersion": model.dispersion}
    for key, lo, hi in (("", "interval_low", "interval_high"), ("members_", "members_low", "members_high")):
        out[key + "ci"] = float(np.mean([r[hi] >= r["ci"][0] and r[lo] <= r["ci"][1] for r in rows]))
        out[key + "plain"] = float(np.mean([r[lo] <= r["observed"] <= r[hi] for r in rows]))
        out[key + "median_width"] = float(np.median([r[hi] - r[lo] for r in rows]))
    return out


def calibration(predicted: np.ndarray, failed: np.ndarray) -> dict:
    """``learned``: ECE and Brier of one path risk per path over the pooled trials of
    ``failed`` (paths, trials); ``inside_ci`` / ``within_tolerance``: path counts."""
    y = failed.ravel().astype(float)
    per_trial = np.repeat(predicted, failed.shape[1])
    checks = ci_checks(predicted, failed)
    return {"learned": {"ece": ece(per_trial, y), "brier": brier(per_trial, y)},
            "inside_ci": sum(c["inside_ci"] for c in checks),
            "within_tolerance": sum(c["within_tolerance"] for c in checks)}


def free_width_result(pred: dict[str, np.ndarray], failed: np.ndarray, info: dict) -> dict:
    """The ``free_width`` entry of the JSON: the refit's ``info`` with its :func:`calibration`."""
    return info | calibration(pred[FREE_WIDTH], failed)


def figure(path: Path, rows: list[dict], title: str) -> None:
    """Predicted vs observed failure rate per path, Wilson 95% CIs, per predictor (with the
    free-width refit when the rows have it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    o = np.array([r["observed"] for r in rows])
    ci = np.array([r["ci"] for r in rows])
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="perfect calibration")
    series = [("predicted", "o", "learned r_k"), ("predicted_default_curves", "x", "hand-set curves")]
    if rows and "predicted_free_width" in rows[0]:
        series.append(("predicted_free_width", "s", "learned r_k + free width"))
    for key, fmt, label in series:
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
    model_path = resolve(a.model)
    fits = refit(model, model_path) if a.free_width else None  # before flying: a missing folder fails fast
    out = atomic.prepare_out(resolve(a.out))
    physics = a.physics if a.physics is not None else model.config.get("run", {}).get("collect", {}).get("physics")
    plans = planned_paths(scene, physics, model, a.kappa) if a.planners else held_out_paths(scene, a.paths, a.seed)
    failed = fly(scene, plans, a.trials, a.seed, a.workers, physics)
    pred = predictions(scene_context(scene, physics), model, plans, fits["models"] if fits else None)
    rows = path_rows(plans, pred, failed)
    coverage = intervals(scene_context(scene, physics), model, plans, rows)
    result = {"scene": str(scene), "model": str(model_path),
              "model_scene": model.config.get("run", {}).get("collect", {}).get("scene"), "physics": physics,
              "seed": a.seed, "paths": len(rows), "trials_per_path": a.trials, "trials": int(failed.size),
              "failures": int(failed.sum()), "base_rate": float(failed.mean()),
              **score({k: pred[k] for k in ("learned", "default_curves")}, failed),
              "tolerance": CALIBRATION_TOLERANCE, "inside_ci": sum(r["inside_ci"] for r in rows),
              "within_tolerance": sum(r["within_tolerance"] for r in rows), "per_path": rows}
    if coverage is not None:
        result["interval"] = coverage
    trials = np.full(len(rows), failed.shape[1])
    result["ece_null_binomial"] = ece_null(pred["learned"], trials, 0.0, observed=result["learned"]["ece"], seed=a.seed)
    if getattr(model, "dispersion", None) is not None:
        result["ece_null"] = ece_null(pred["learned"], trials, float(model.dispersion),
                                      observed=result["learned"]["ece"], seed=a.seed)
    if a.planners:
        result["mode"] = "planners"
        result["kappa"] = a.kappa
        result["planners"] = {m: {"inside_ci": sum(r["inside_ci"] for r in rows if r["family"] == m),
                                  "within_tolerance": sum(r["within_tolerance"] for r in rows if r["family"] == m),
                                  "paths": sum(r["family"] == m for r in rows),
                                  "success": {r["task"]: 1.0 - r["observed"] for r in rows if r["family"] == m}}
                              for m in PLANNERS}
    if fits is not None:
        result["free_width"] = free_width_result(pred, failed, fits["info"])
    line = json.dumps(result)
    atomic.write_text(out / "transfer.json", line + "\n")
    what = "planned paths" if a.planners else "paths"
    figure(out / "transfer.png", rows, f"{Path(a.model).name} in {scene.stem}: {len(rows)} {what} x {a.trials}")
    print(line)
    return result


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main, (ValueError, RuntimeError))  # ConfigError, bad arguments, a dead worker
