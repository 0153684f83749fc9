"""Would a contact-duration element fix the calibration miss? ``python benchmarks/contact_span_probe.py``.

A probe for the follow-up of issue 6, not part of the framework. It refits the learned
risk on the trials of ``fit_risk.py`` (default ``runs/trials/default``) twice per seed:

* ``six``: the paper's six elements, the cause mapping of ``fit_risk.py``;
* ``span``: the same plus a seventh, traverse element, the tether-contact span: path length
  [cells] flown since the tether last had no contact, each state counting at least one cell
  (0 while the tether is free). Tether-contact failures point to the contact count and the
  span.

Prints one JSON line: per model and seed, held-out ECE and Brier, and for every planned path
of an ``evaluate.py`` results file (default ``runs/evaluate/results.json``) the predicted
risk, the observed failure rate's Wilson CI and the gap (0 = inside); under ``summary``, per
model, the spread over the seeds (ECE min / median / max, Brier and paths within 0.03 min /
max, each planned path's predicted risk min / max). The seed only changes the heads'
initialisation (the split is fit_risk's default), so the spread is the fit's own
variability. Needs those two runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

import envs
import risk
from risk.learned import fit_learned_risk
from training.fit_risk import DEFAULT_CAUSES, load_plans, split_trials, trial_batch
from training.metrics import brier, ci_gap, ece
from training.shards import load_trials

ROOT = Path(__file__).resolve().parents[1]
SPAN = "tether_contact_span"


def with_span(features: np.ndarray, resolution: float) -> np.ndarray:
    """(n, 6) feature rows -> (n, 7) with the contact span [cells] appended."""
    f = np.asarray(features, float)
    k_len, k_con = risk.FEATURE_NAMES.index("action_length"), risk.FEATURE_NAMES.index("tether_contacts")
    step = np.maximum(f[:, k_len], resolution) / resolution
    span = np.zeros(len(f))
    for i in range(len(f)):
        if f[i, k_con] > 0:
            span[i] = step[i] + (span[i - 1] if i > 0 else 0.0)
    return np.column_stack([f, span])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default=str(ROOT / "runs/trials/default"))
    ap.add_argument("--results", default=str(ROOT / "runs/evaluate/results.json"))
    ap.add_argument("--scene", default=str(ROOT / "configs/staircase.yaml"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    a = ap.parse_args()
    for f in (Path(a.trials) / "plan.json", Path(a.results)):
        if not f.is_file():
            raise SystemExit(f"error: {f} not found: run training/fit_risk.py and training/evaluate.py first")
    scene = envs.Scene(envs.load_config(a.scene))
    res = scene.cfg.grid.resolution
    trials, _ = load_trials(Path(a.trials))
    plans = load_plans(Path(a.trials))
    planned = [(f"{t}/{m}", np.asarray(d["path"]), d["failure_ci"])
               for t, per in json.loads(Path(a.results).read_text())["tasks"].items()
               for m, d in per.items() if d.get("path")]
    models = {
        "six": (tuple(risk.FEATURE_NAMES), DEFAULT_CAUSES, None),
        "span": (tuple(risk.FEATURE_NAMES) + (SPAN,), dict(DEFAULT_CAUSES, tether_contact=["tether_contacts", SPAN]), res),
    }
    out: dict = {}
    torch.set_num_threads(1)
    for seed in a.seeds:
        masks = split_trials(trials, plans, 0, 0.2)  # the split of fit_risk's default run
        for name, (names, causes, r) in models.items():
            span = None if r is None else (lambda f, r=r: with_span(f, r))
            tb, vb, eb = (trial_batch(trials.select(m), causes, names, span) for m in masks)
            fit = fit_learned_risk(tb, vb, feature_names=names, seed=seed, max_epochs=300, patience=25)
            with torch.no_grad():
                pred = fit.model.path_risk(eb).numpy()
            y = eb.failed.numpy().astype(float)
            paths = {}
            for label, path, ci in planned:
                f = risk.path_features(scene.feature_context, path)
                p = risk.path_risk(fit.model.risk(f if r is None else with_span(f, r)))
                paths[label] = {"predicted": round(p, 3), "ci": [round(c, 3) for c in ci], "gap": round(ci_gap(p, ci), 3)}
            out[f"{name}/seed{seed}"] = {"ece": round(ece(pred, y), 4), "brier": round(brier(pred, y), 4),
                                         "within_0.03": sum(abs(v["gap"]) <= 0.03 for v in paths.values()),
                                         "paths": paths}
    out["summary"] = summary(out, list(models), a.seeds)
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
