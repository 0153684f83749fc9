"""Does the way a path reaches a tether contact change the hazard there? ``python studies/contact_history.py``.

    python studies/contact_history.py [--task green] [--trials 200] [--workers 2] [--seed 55]
        [--results runs/evaluate/results.json] [--trial-dir runs/trials/default]
        [--model M]

A probe for the calibration miss of issue 6. The learned planner's path of ``--task`` (from
``evaluate.py``'s results) and every distinct path of the fit's plan (``plan.json`` of
``fit_risk.py``'s trial folder) that has the tether in contact at two or more of the same
cells are each flown ``--trials`` times, with seeds from ``--seed`` (a stream of its own).
Per path: its plan ids and family, the move into its first contact state (turn [rad], step
[m]), the failure rate, and per shared contact cell (and pooled over them) the per-state
hazard (failures at that state / flights reaching it), the mean cable exposure of the move
into it (``MoveResult.link_seconds`` [link s]) and the ``--model``'s state risk (Eq. 2) there
(default: the model the results file planned with).
Beside them, the fit's own trials of those plan paths at the same cells (``fit_trials``):
the data the model was fitted to. Same cells, same features, different approaches: if the
hazards agree cell by cell, the path's history does not explain the model's error on it.

Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tether_contacts import fly_all  # the script folder is on sys.path

import envs
import risk
from risk.learned import load_model
from training.collect_trials import trial_seed
from training.evaluate import planning_model
from training.shards import load_trials

ROOT = Path(__file__).resolve().parents[1]
K_CONTACTS = risk.FEATURE_NAMES.index("tether_contacts")
K_TURN = risk.FEATURE_NAMES.index("turn")
K_STEP = risk.FEATURE_NAMES.index("action_length")


def contact_cells(cells: np.ndarray, features: np.ndarray) -> dict[tuple[int, ...], int]:
    """State index of each cell where the taut tether has a contact (first visit)."""
    out: dict[tuple[int, ...], int] = {}
    for i in np.flatnonzero(features[:, K_CONTACTS] >= 1):
        out.setdefault(tuple(int(v) for v in cells[i]), int(i))
    return out


def sharing_paths(ctx, mine: set, plans: list[dict]) -> list[dict]:
    """Distinct plan paths in contact at >= 2 of the cells in ``mine``, with their features."""
    by_cells: dict[tuple, dict] = {}
    for plan in sorted(plans, key=lambda p: p["path_id"]):
        cells = np.asarray(plan["cells"])
        f = risk.path_features(ctx, cells)
        if len(mine & set(contact_cells(cells, f))) < 2:
            continue
        entry = by_cells.setdefault(tuple(map(tuple, cells.tolist())),
                                    {"plan_ids": [], "family": plan["family"], "cells": cells, "features": f})
        entry["plan_ids"].append(int(plan["path_id"]))
    return list(by_cells.values())


def hazards(at: dict, shared: set, runs: list, state_risk: np.ndarray | None) -> dict:
    """Per shared contact cell (state index from ``at``): flights reaching it, failing there,
    hazard, exposure, model state risk."""
    out = {}
    for cell in sorted(shared):
        i = at[cell]
        reached = [m for m in runs if len(m) >= i]  # m[i - 1] is the move into state i
        failed = sum(m[i - 1][-1] is not None for m in reached)
        out[",".join(map(str, cell))] = {
            "state": i, "reached": len(reached), "failed": failed,
            "hazard": round(failed / len(reached), 4) if reached else None,
            "link_s": round(float(np.mean([m[i - 1][3] for m in reached])), 3) if reached else None,
            "model_state_risk": round(float(state_risk[i]), 4) if state_risk is not None else None,
        }
    return out


def fit_trials(trial_dir: Path, plan_ids: set, shared: set) -> dict:
    """The fit's trials of those plan paths (their stored features): states at the shared
    contact cells, failures there."""
    trials, _ = load_trials(trial_dir)
    picked = np.flatnonzero(np.isin(trials.path_id, sorted(plan_ids)))
    states = failed = 0
    for t in picked:
        fail = int(trials.fail[t])
        for cell, i in contact_cells(trials.trial_cells(int(t)), trials.trial_features(int(t))).items():
            if cell in shared and (fail < 0 or i <= fail):
                states += 1
                failed += int(i == fail)
    return {"trials": len(picked), "states": states, "failed": failed,
            "hazard": round(failed / states, 4) if states else None}


def main(task: str = "green", n: int = 200, workers: int = 2, seed: int = 55,
         results: Path = ROOT / "runs/evaluate/results.json", trial_dir: Path = ROOT / "runs/trials/default",
         model_path: Path | None = ROOT / "runs/default/model.pt") -> dict:
    if n < 1 or workers < 1:
        raise ValueError("--trials and --workers must be >= 1")
    for f in (Path(results), Path(trial_dir) / "plan.json"):
        if not f.is_file():
            raise FileNotFoundError(f"{f} not found: run training/fit_risk.py and training/evaluate.py first")
    tasks = json.loads(Path(results).read_text())["tasks"]
    d = tasks.get(task, {}).get("risk_aware_learned")
    if not d or not d.get("path"):
        raise ValueError(f"{results} has no risk_aware_learned path for task {task!r}; tasks: {sorted(tasks)}")
    ctx = envs.Scene(envs.load_config()).feature_context
    model = load_model(model_path) if model_path is not None and Path(model_path).is_file() else None
    planned = np.asarray(d["path"])
    f_planned = risk.path_features(ctx, planned)
    shared = set(contact_cells(planned, f_planned))
    if not shared:
        raise ValueError(f"the learned planner's {task} path has no tether contact: nothing to compare")
    others = sharing_paths(ctx, shared, json.loads((Path(trial_dir) / "plan.json").read_text())["paths"])
    paths = [{"plan_ids": [], "family": f"planned:{task}", "cells": planned, "features": f_planned}, *others]
    jobs = [(p["cells"].tolist(), trial_seed(seed, j, k)) for j, p in enumerate(paths) for k in range(n)]
    flown = fly_all(jobs, workers, f"{len(paths)} paths x {n}")
    out: dict = {"task": task, "trials": n, "seed": seed, "paths": []}
    for j, p in enumerate(paths):
        runs = flown[j * n : (j + 1) * n]
        f = p["features"]
        at = contact_cells(p["cells"], f)
        state_risk = risk.state_risk(model.risk(model.rows(ctx, p["cells"], f))) if model is not None else None
        per_cell = hazards(at, shared & set(at), runs, state_risk)
        reached, failed = (sum(c[k] for c in per_cell.values()) for k in ("reached", "failed"))
        first = min(at.values())
        out["paths"].append({
            "plan_ids": p["plan_ids"], "family": p["family"],
            "entry": {"state": first, "turn_rad": round(float(f[first, K_TURN]), 3),
                      "step_m": round(float(f[first, K_STEP]), 3)},
            "failure_rate": round(sum(not m or m[-1][-1] is not None for m in runs) / n, 4),
            "shared_cells": per_cell,
            "shared_pooled": {"reached": reached, "failed": failed, "hazard": round(failed / max(reached, 1), 4),
                              "model_state_risk": round(float(np.mean([c["model_state_risk"] for c in per_cell.values()])), 4)
                              if model is not None else None},
        })
    out["fit_trials"] = fit_trials(Path(trial_dir), {i for p in others for i in p["plan_ids"]}, shared)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="green")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=55)
    ap.add_argument("--results", type=Path, default=ROOT / "runs/evaluate/results.json")
    ap.add_argument("--trial-dir", type=Path, default=ROOT / "runs/trials/default")
    ap.add_argument("--model", type=Path, help="default: the model the results file planned with")
    a = ap.parse_args()
    try:
        model = a.model or (planning_model(a.results) if Path(a.results).is_file() else None)
        res = main(a.task, a.trials, a.workers, a.seed, a.results, a.trial_dir, model)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"error: {e}") from None
    print(json.dumps(res))
