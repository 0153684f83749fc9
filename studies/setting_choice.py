"""Which of several fit_risk.py runs on one collection does validation prefer, and by how much?

    python studies/setting_choice.py runs/var_a runs/var_b ... [--rule 1se]

Every run must be a finished fit_risk.py folder of the same collections and seed (the same
validation routes). For each run: its validation NLL as the fit reports it (cause-specific,
nats per trial), and the outcome NLL of its mean model on the validation trials (the
generic term of Eq. 1-3: each trial's surviving states and failing state, reason ignored),
summed per validation route, the unit the routes' trials share. Against the run with the
lowest outcome NLL: the difference per trial and its standard error over routes. The
``1se`` rule (Hastie, Tibshirani and Friedman's one-standard-error rule) names the last run
given, of those within one standard error of the best: list the runs from the least to the
most regularised, and it picks the most regularised setting the data cannot tell from the
best. One JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def route_outcome_nll(model, batch, groups) -> dict[int, float]:
    """Outcome NLL [nats] of ``model`` on the trials of ``batch`` summed per group: a trial
    that failed at state j adds sum_{i<j} H_i - log(1 - exp(-H_j)), one that succeeded
    sum_i H_i, H_i the model's total hazard at state i (every element summed)."""
    f = batch.features.numpy().astype(float)
    full = batch.full_mask.numpy()
    fail = batch.fail_index.numpy()
    out: dict[int, float] = {}
    for t in range(len(f)):
        h = model.hazards(f[t, : int(full[t].sum())]).sum(axis=1)
        j = int(fail[t])
        nll = float(h.sum()) if j < 0 else float(h[:j].sum() - np.log(-np.expm1(-max(h[j], 1e-12))))
        g = int(groups[t])
        out[g] = out.get(g, 0.0) + nll
    return out


def choose(per_route: dict[str, dict[int, float]], trials: int, rule: str = "1se") -> tuple[str, str, dict]:
    """``(best, chosen, figures)`` of runs in order (``per_route``: run -> route -> NLL, every
    run over the same routes; ``trials`` the trials they hold): the run of least total NLL,
    the run the rule picks (``min``: the best; ``1se``: the last run whose NLL is within one
    standard error of the best's, the difference's spread over routes), and per run its NLL
    per trial, the difference to the best and that difference's standard error."""
    if rule not in ("min", "1se"):
        raise ValueError(f"rule must be 'min' or '1se', got {rule!r}")
    routes = sorted(next(iter(per_route.values())))
    if any(sorted(v) != routes for v in per_route.values()):
        raise ValueError("the runs were scored on different validation routes")
    total = {r: sum(v.values()) / trials for r, v in per_route.items()}
    best = min(total, key=total.get)
    figures = {}
    for run, v in per_route.items():
        d = np.array([v[g] - per_route[best][g] for g in routes])
        se = float(np.sqrt(len(d)) * d.std(ddof=1) / trials) if len(d) > 1 else 0.0
        figures[run] = {"outcome_nll": total[run], "minus_best": float(d.sum() / trials), "se": se}
    within = [r for r in per_route if figures[r]["minus_best"] <= figures[r]["se"]]
    return best, (best if rule == "min" else within[-1]), figures


def main(argv: list[str] | None = None) -> dict:
    from risk.learned import load_model
    from training import config as C
    from training.fit_risk import FitConfig, extra_trials, fit_split, load_plans
    from training.collect_trials import resolve
    from training.shards import load_trials

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="fit_risk.py output folders, least to most regularised")
    ap.add_argument("--rule", choices=("min", "1se"), default="1se")
    a = ap.parse_args(argv)
    if len(a.runs) < 2:
        raise ValueError("give at least two runs to compare")
    rows, split_key, per_route = [], None, {}
    for run in a.runs:
        d = Path(run)
        if not (d / "metrics.json").is_file():
            raise ValueError(f"{d} is not a finished fit_risk.py run (no metrics.json)")
        cfg = C.load(FitConfig, None, C.read_yaml(d / "config.yaml"))
        key = (str(resolve(cfg.collect.out)), cfg.seed, cfg.model.val_fraction,
               tuple(str(resolve(e.out)) for e in cfg.extra_train))
        if split_key is not None and key != split_key:
            raise ValueError(f"{d} was fitted on other collections or another split than {a.runs[0]}")
        split_key = key
        trials, _ = load_trials(resolve(cfg.collect.out))
        fs = fit_split(cfg, trials, load_plans(resolve(cfg.collect.out)), extra_trials(cfg))
        model = load_model(d / "model.pt")
        per_route[run] = route_outcome_nll(model.mean() if hasattr(model, "mean") else model, fs.val, fs.val_groups)
        m = json.loads((d / "metrics.json").read_text())
        rows.append({"run": run, "val_nll": m["val_nll"], "trials": int(len(fs.val_groups)),
                     "routes": len(per_route[run])})
    best, chosen, figures = choose(per_route, rows[0]["trials"], a.rule)
    for r in rows:
        r |= figures[r["run"]]
    out = {"rule": a.rule, "best": best, "chosen": chosen, "runs": rows}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main)
