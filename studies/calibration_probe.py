"""Can a seventh element, or the planner's own trials, fix the calibration miss? ``python studies/calibration_probe.py``.

    python studies/calibration_probe.py [--seeds 0 1 ...] [--models six span bend motion interaction]
        [--onpolicy N] [--descents N] [--onpolicy-seed 77] [--trials runs/trials/default]
        [--results runs/evaluate/results.json] [--model runs/default/model.pt]

A probe for the follow-up of issue 6, not part of the framework. It refits the learned risk
on the trials of ``fit_risk.py`` once per fit seed and element set:

* ``six``: the paper's six elements, the cause mapping of ``fit_risk.py``;
* ``span``: the same plus a seventh, traverse element, the tether-contact span: path length
  [cells] flown since the tether last had no contact, each state counting at least one cell
  (0 while the tether is free);
* ``bend``: the same plus the taut tether's total bend at its contacts [rad]
  (:meth:`risk.TautTether.bend`): how far the cable wraps the edges, not only how many;
* ``motion``: the same plus, in tether contact, how far from gentle the move is (turn [rad]
  + step length beyond one cell [cells] + occlusion 1 - visibility; 0 without contact): the
  contact and the motion together, which separate heads cannot express.
* ``interaction``: the six heads plus one joint head that sees all six features of the state
  at once (``LearnedRisk(interaction=True)``): an interaction element, in every failure's
  cause set, for what a product of one-feature elements cannot express.

``--trials runs/trials/interaction`` refits on the trials of ``configs/fit_interaction.yaml``
instead: five times the training paths (the plan draws its paths in order, so the first 160
and every trial's seed are the default run's, and the held-out trials are the same).

With a seventh element, tether-contact failures point to the contact count and it.
``--onpolicy N`` first flies each of the learned planner's planned paths in the results file
N times (seeds from ``--onpolicy-seed``, a stream independent of evaluate's) and adds those
trials to the fitting set: does more data on the very paths that are off fix them?
``--descents N`` adds N flights of each straight descent elsewhere in the stairwell that
meets the rail the way the learned green path does (:func:`gentle_descents`): does data on
such contacts, not on that path, fix it?

Prints one JSON line. ``contact_hazards``: the per-state failure hazard of the states in
tether contact beside the ``--model``'s mean state risk there, in the fit's training trials
(gentle states, in full view with no turn and a minimum step, early or late in a contact
span, and the rest) and per contact state of the learned planner's paths. Per model and
seed: held-out ECE and Brier, and for every planned path of the results file the predicted
risk, the observed failure rate's Wilson CI and the gap (0 = inside). ``summary``: per
model, the spread over the seeds (ECE min / median / max, Brier and paths within 0.03
min / max, each planned path's predicted risk min / max). ``onpolicy`` / ``descents``: per
added path, its flights' failure rate and the share of its failures in tether contact. The
seed only changes the heads' initialisation (the split is fit_risk's default), so the spread
is the fit's own variability. Needs those two runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

import envs
import risk
from risk.learned import fit_learned_risk, load_model
from training.collect_trials import fly_paths, trial_seed
from training.fit_risk import DEFAULT_CAUSES, load_plans, split_trials, trial_batch
from training.metrics import brier, ci_gap, ece
from training.shards import Trials, load_trials

ROOT = Path(__file__).resolve().parents[1]
EXTRA = {"span": "tether_contact_span", "bend": "tether_bend", "motion": "contact_motion"}
ONPOLICY_PATH_ID = 1_000_000  # path ids of the added trials: past any plan's
DESCENT_PATH_ID = 2_000_000


def contact_span(features: np.ndarray, resolution: float) -> np.ndarray:
    """Per state, the path length [cells] flown since the tether last had no contact."""
    f = np.asarray(features, float)
    k_len, k_con = risk.FEATURE_NAMES.index("action_length"), risk.FEATURE_NAMES.index("tether_contacts")
    step = np.maximum(f[:, k_len], resolution) / resolution
    span = np.zeros(len(f))
    for i in range(len(f)):
        if f[i, k_con] > 0:
            span[i] = step[i] + (span[i - 1] if i > 0 else 0.0)
    return span


def _motion(f: np.ndarray, resolution: float) -> np.ndarray:
    """Per state, how far from gentle the move is: turn [rad] + step length off one axis cell
    [cells] + occlusion (1 - visibility); 0 = in full view, no turn, a minimum axis step."""
    k = {n: risk.FEATURE_NAMES.index(n) for n in ("visibility", "turn", "action_length")}
    return f[:, k["turn"]] + np.abs(f[:, k["action_length"]] / resolution - 1.0) + (1.0 - f[:, k["visibility"]])


def contact_motion(features: np.ndarray, resolution: float) -> np.ndarray:
    """Per state in tether contact, :func:`_motion`; 0 without contact."""
    f = np.asarray(features, float)
    return np.where(f[:, risk.FEATURE_NAMES.index("tether_contacts")] >= 1, _motion(f, resolution), 0.0)


def extend(ctx: risk.FeatureContext, extra: str | None):
    """A ``trial_batch`` transform: (n, 6) features and (n, ndim) cells -> (n, 6 or 7) rows."""
    if extra is None:
        return None
    if extra == "motion":
        return lambda f, cells: np.column_stack([f, contact_motion(f, ctx.grid.resolution)])
    if extra == "span":
        return lambda f, cells: np.column_stack([f, contact_span(f, ctx.grid.resolution)])
    return lambda f, cells: np.column_stack([f, [ctx.tether.bend(s) for s in ctx.tether.run(cells)]])


def added_trials(paths: list[tuple[str, np.ndarray]], n: int, seed: int, scene_path: str, first_id: int,
                 desc: str) -> tuple[Trials, dict]:
    """``paths`` (label, cells) flown ``n`` times each as extra fitting trials; per path the
    failure rate and the share of the failures at a state with the tether in contact."""
    jobs = [(path.tolist(), trial_seed(seed, j, k)) for j, (_, path) in enumerate(paths) for k in range(n)]
    recs = fly_paths(scene_path, jobs, desc=desc)
    ids = [first_id + j for j in range(len(paths)) for _ in range(n)]
    kc = risk.FEATURE_NAMES.index("tether_contacts")
    rates = {}
    for j, (label, _) in enumerate(paths):
        failed = [r for r in recs[j * n:(j + 1) * n] if not r.success]
        in_contact = [r.features[r.failed_state, kc] >= 1 for r in failed]
        rates[label] = {"failure_rate": round(len(failed) / n, 4),
                        "failures_in_contact": round(float(np.mean(in_contact)), 4) if failed else None}
    return Trials.from_records(range(len(recs)), ids, [s for _, s in jobs], recs), rates


def gentle_descents(ctx: risk.FeatureContext, start, avoid: list[np.ndarray], min_gentle: int = 4) -> list:
    """Straight descents like the learned green path's, elsewhere: from ``start`` along x, then
    y, at its height to a column (x, y), then straight down, cut 5 states after the taut
    tether's first contact. Kept when at least ``min_gentle`` of its contact states are gentle
    (:func:`_gentle`) and its column is more than one cell (4-neighbourhood) from every
    contact state of the paths in ``avoid``."""
    g, kc = ctx.grid, risk.FEATURE_NAMES.index("tether_contacts")
    near = set()
    for path in avoid:
        f = risk.path_features(ctx, path)
        for c in np.asarray(path)[f[:, kc] >= 1]:
            near |= {(int(c[0]) + dx, int(c[1]) + dy) for dx, dy in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))}
    x0, y0, z0 = (int(v) for v in start)
    out = []
    for xd in range(x0, g.shape[0]):
        for yd in range(g.shape[1]):
            if (xd, yd) in near:
                continue
            cells = [(x, y0, z0) for x in range(x0, xd + 1)]
            step = 1 if yd > y0 else -1
            cells += [(xd, y, z0) for y in range(y0 + step, yd + step, step)] if yd != y0 else []
            cells += [(xd, yd, z) for z in range(z0 - 1, -1, -1)]
            ok = [g.is_viable(np.asarray(c)) for c in cells]
            cells = cells[: ok.index(False)] if False in ok else cells
            if len(cells) < 4:
                continue
            f = risk.path_features(ctx, np.asarray(cells))
            contact = f[:, kc] >= 1
            if not contact.any():
                continue
            cut = min(len(cells), int(np.argmax(contact)) + 5)
            f, cells = f[:cut], cells[:cut]
            if int((f[:, kc] >= 1)[_gentle(f, g.resolution)].sum()) >= min_gentle:
                out.append((f"column {xd},{yd}", np.asarray(cells)))
    return out


def _gentle(f: np.ndarray, resolution: float) -> np.ndarray:
    """Per state: in full view, no turn, a minimum axis step (the learned green path's contact states)."""
    return _motion(f, resolution) < 1e-6


def contact_hazards(ctx: risk.FeatureContext, trials: Trials, planned_results: dict, model=None) -> dict:
    """Failure hazard (failures at the state / flights reaching it, all causes) of the states
    with the taut tether in contact, beside the mean state risk of ``model`` (Eq. 2) there.
    In ``trials`` (the fit's training paths) split into gentle states (see :func:`_gentle`)
    early in a contact span (<= 2 cells), gentle ones later, and the rest; on each learned
    planned path, per contact state (from its ``failed_states``)."""
    kc, res = risk.FEATURE_NAMES.index("tether_contacts"), ctx.grid.resolution
    groups: dict[str, list] = {"gentle_span_le2": [], "gentle_span_gt2": [], "other": []}
    for t in range(len(trials)):
        f = trials.trial_features(t)
        reached = int(trials.fail[t]) + 1 if trials.fail[t] >= 0 else len(f)
        gentle, span = _gentle(f, res), contact_span(f, res)
        sr = (risk.state_risk(model.risk(model.rows(None, trials.trial_cells(t), f))) if model is not None
              else np.full(len(f), np.nan))
        for i in range(1, reached):
            if f[i, kc] >= 1:
                g = ("gentle_span_le2" if span[i] <= 2 else "gentle_span_gt2") if gentle[i] else "other"
                groups[g].append((int(i == trials.fail[t]), sr[i]))
    out: dict = {"trial_set": {
        g: {"states": len(v), "hazard": round(float(np.mean([x for x, _ in v])), 4) if v else None,
            "model_state_risk": round(float(np.mean([r for _, r in v])), 4) if v and model is not None else None}
        for g, v in groups.items()}}
    for task, per in planned_results.items():
        d = per.get("risk_aware_learned")
        if not d or not d.get("path"):
            continue
        f = risk.path_features(ctx, np.asarray(d["path"]))
        gentle, span = _gentle(f, res), contact_span(f, res)
        alive, rows = d["trials"], []
        for i in range(len(f)):
            fails = sum(s == i for s in d["failed_states"])
            if f[i, kc] >= 1:
                rows.append({"state": i, "gentle": bool(gentle[i]), "span_cells": round(float(span[i]), 2),
                             "hazard": round(fails / max(alive, 1), 4), "model_state_risk": round(d["state_risk"][i], 4)})
            alive -= fails
        out[f"{task}/risk_aware_learned"] = rows
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default=str(ROOT / "runs/trials/default"))
    ap.add_argument("--results", default=str(ROOT / "runs/evaluate/results.json"))
    ap.add_argument("--scene", default=str(ROOT / "configs/staircase.yaml"))
    ap.add_argument("--model", default=str(ROOT / "runs/default/model.pt"), help="model for contact_hazards' state risk")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--models", nargs="+", default=["six", *EXTRA], choices=["six", *EXTRA, "interaction"])
    ap.add_argument("--onpolicy", type=int, default=0, help="trials of each learned planned path added to the fit")
    ap.add_argument("--descents", type=int, default=0, help="trials of each gentle descent elsewhere added to the fit")
    ap.add_argument("--onpolicy-seed", type=int, default=77, help="seeds the added trials (descents: this + 1)")
    a = ap.parse_args()
    if a.onpolicy < 0 or a.descents < 0:
        raise SystemExit(f"error: --onpolicy and --descents must be >= 0, got {a.onpolicy} and {a.descents}")
    for f in (Path(a.trials) / "plan.json", Path(a.results)):
        if not f.is_file():
            raise SystemExit(f"error: {f} not found: run training/fit_risk.py and training/evaluate.py first")
    scene = envs.Scene(envs.load_config(a.scene))
    ctx = scene.feature_context
    trials, _ = load_trials(Path(a.trials))
    plans = load_plans(Path(a.trials))
    results = json.loads(Path(a.results).read_text())
    planned = [(f"{t}/{m}", np.asarray(d["path"]), d["failure_ci"])
               for t, per in results["tasks"].items()
               for m, d in per.items() if d.get("path")]
    masks = list(split_trials(trials, plans, 0, 0.2))  # the split of fit_risk's default run
    model = load_model(a.model) if Path(a.model).is_file() else None
    out: dict = {"contact_hazards": contact_hazards(ctx, trials.select(masks[0] | masks[1]), results["tasks"], model)}
    own = [(label, path) for label, path, _ in planned if label.endswith("/risk_aware_learned")]
    if (a.onpolicy or a.descents) and not own:
        raise SystemExit(f"error: {a.results} has no risk_aware_learned path to fly or to keep clear of")
    extra_sets = []
    if a.onpolicy:
        extra_sets.append(("onpolicy", own, a.onpolicy, a.onpolicy_seed, ONPOLICY_PATH_ID))
    if a.descents:
        descents = gentle_descents(ctx, scene.start_cell, [p for _, p in own])
        if not descents:
            raise SystemExit("error: no gentle descent in this scene is clear of the learned paths' contacts")
        extra_sets.append(("descents", descents, a.descents, a.onpolicy_seed + 1, DESCENT_PATH_ID))
    for key, paths, n, seed, first_id in extra_sets:
        added, out[key] = added_trials(paths, n, seed, a.scene, first_id, desc=f"{key} trials")
        n_old = len(trials)
        trials = Trials.concat([trials, added])
        masks = [np.concatenate([m, np.full(len(trials) - n_old, i == 0)]) for i, m in enumerate(masks)]
    torch.set_num_threads(1)
    for name in a.models:
        extra = EXTRA.get(name)
        names = tuple(risk.FEATURE_NAMES) + ((extra,) if extra else ())
        causes = dict(DEFAULT_CAUSES, tether_contact=["tether_contacts", extra]) if extra else DEFAULT_CAUSES
        transform = extend(ctx, name if extra else None)
        tb, vb, eb = (trial_batch(trials.select(m), causes, names, transform) for m in masks)
        for seed in a.seeds:
            fit = fit_learned_risk(tb, vb, feature_names=names, seed=seed, max_epochs=300, patience=25,
                                   interaction=name == "interaction")
            with torch.no_grad():
                pred = fit.model.path_risk(eb).numpy()
            y = eb.failed.numpy().astype(float)
            scored = {}
            for label, path, ci in planned:
                f = risk.path_features(ctx, path)
                p = risk.path_risk(fit.model.risk(f if transform is None else transform(f, path)))
                scored[label] = {"predicted": round(p, 3), "ci": [round(c, 3) for c in ci], "gap": round(ci_gap(p, ci), 3)}
            out[f"{name}/seed{seed}"] = {"ece": round(ece(pred, y), 4), "brier": round(brier(pred, y), 4),
                                         "within_0.03": sum(abs(v["gap"]) <= 0.03 for v in scored.values()),
                                         "paths": scored}
    out["summary"] = summary(out, a.models, a.seeds)
    print(json.dumps(out))


def summary(out: dict, models: list[str], seeds: list[int]) -> dict:
    """Per model, the spread of the per-seed results over ``seeds``."""
    res = {}
    for name in models:
        runs = [out[f"{name}/seed{s}"] for s in seeds]
        e = [r["ece"] for r in runs]
        b = [r["brier"] for r in runs]
        w = [r["within_0.03"] for r in runs]
        res[name] = {
            "ece": [min(e), round(float(np.median(e)), 4), max(e)],
            "brier": [min(b), max(b)],
            "within_0.03": [min(w), max(w)],
            "predicted": {k: [min(r["paths"][k]["predicted"] for r in runs), max(r["paths"][k]["predicted"] for r in runs)]
                          for k in runs[0]["paths"]},
        }
    return res


if __name__ == "__main__":
    main()
