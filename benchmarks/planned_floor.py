"""How many planned paths a model could get right: the planned-path criterion against the model's own noise.

evaluate.py, refine.py and transfer.py's planners mode count a planned path as right when its
predicted risk is inside the observed Wilson 95% CI or within ``tolerance`` (0.03) of it, and
issue 29 asks for every planned path. Whether that is reachable depends on how well a model
can know one path's rate. The model says so itself: its path-level over-dispersion phi
(fitted on validation paths, stored in the model file) makes a path's true rate Beta around
the prediction with variance phi r (1 - r). This reads finished results (no trial is flown)
and reports, per file:

* ``within``: the paths that are right, counted once per distinct path (the planners that
  chose the same route flew it on the same seeds, so its rows are one result); ``rows``
  counts them as the issue's table does;
* ``null``: the count a model calibrated up to its own phi would reach on these paths
  (:func:`training.metrics.within_tolerance_null`: mean, 5-95% points, ``p_all`` = the
  chance of every path, ``p_value`` = the chance of at most the observed count);
  ``null_binomial`` the same with phi 0 (a model that knows each path's rate exactly);
* ``phi_paths``: the over-dispersion of these planned paths themselves around their
  predictions (:func:`risk.decomposed_fit.dispersion_mle`, beta-binomial maximum
  likelihood) with its 95% profile-likelihood interval, beside ``phi_model``.

    python benchmarks/planned_floor.py runs/evaluate/results.json runs/transfer_planners/transfer.json ...
        [--draws 20000] [--seed 0]

Reads evaluate.py's ``results.json`` (the rows with a predicted risk; each row's model is
the one named by its ``predicted_by``: ``fit_run`` or ``refined_run``) and transfer.py's
planners-mode ``transfer.json`` (its ``model``). One JSON line per file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from risk.decomposed_fit import dispersion_interval, dispersion_mle
from training.collect_trials import resolve
from training.metrics import ci_gap, wilson_interval, within_tolerance_null


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="results.json of evaluate.py or planners-mode transfer.json of transfer.py")
    ap.add_argument("--draws", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if not 1 <= a.draws <= 1_000_000:
        ap.error(f"--draws must be in 1..1000000, got {a.draws}")
    return a


def _phi(model_file: Path, cache: dict) -> float:
    if model_file not in cache:
        from risk.learned import load_model

        phi = getattr(load_model(model_file), "dispersion", None)
        if phi is None:
            raise ValueError(f"{model_file}: the model has no path over-dispersion (not a decomposed model)")
        cache[model_file] = float(phi)
    return cache[model_file]


def planned_rows(path: Path) -> tuple[str, float, list[dict]]:
    """(kind, tolerance, rows) of one results file; each row: task, method, predicted,
    trials, failures, model file, and ``key`` (the same key for the same route: its cells; in
    a transfer.json written before routes carried their cells, its task, states, prediction
    and outcome). Raises
    ValueError naming the file when it is neither kind or holds no predicted path."""
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path}: not a readable JSON results file ({type(e).__name__}: {e})") from None
    cache: dict = {}
    rows = []
    try:
        if isinstance(d, dict) and "tasks" in d and "config" in d:  # evaluate.py
            from training.evaluate import CALIBRATION_TOLERANCE

            kind, tol = "evaluate", CALIBRATION_TOLERANCE
            files = {"learned": resolve(d["config"]["fit_run"]) / "model.pt",
                     "refined": resolve(d["config"]["refined_run"]) / "model.pt"}
            for task, methods in d["tasks"].items():
                for method, v in methods.items():
                    if v.get("predicted_risk") is None:
                        continue  # an RL agent: no path to predict
                    n = int(v["trials"])
                    rows.append({"task": task, "method": method, "predicted": float(v["predicted_risk"]), "trials": n,
                                 "failures": n - int(v["successes"]), "model": files[v["predicted_by"]],
                                 "key": (task, tuple(map(tuple, v["path"])))})
        elif isinstance(d, dict) and d.get("mode") == "planners" and "per_path" in d:  # transfer.py --planners
            kind, tol = "transfer", float(d["tolerance"])
            model = resolve(d["model"])
            for v in d["per_path"]:
                rows.append({"task": v["task"], "method": v["family"], "predicted": float(v["predicted"]),
                             "trials": int(v["trials"]), "failures": int(v["failures"]), "model": model,
                             # the route's cells where the file has them; files before 2026-12-24
                             # have not, and a route is then told by its states, prediction and outcome
                             "key": (v["task"], tuple(map(tuple, v["cells"]))) if "cells" in v else
                                    (v["task"], int(v["states"]), round(float(v["predicted"]), 12), int(v["trials"]),
                                     int(v["failures"]))})
        else:
            raise KeyError("tasks and config, or mode = planners and per_path")
    except (KeyError, TypeError, AttributeError, IndexError) as e:
        raise ValueError(f"{path}: not a results.json of evaluate.py or a planners-mode transfer.json of "
                         f"transfer.py (missing {e})") from None
    if not rows:
        raise ValueError(f"{path}: no planned path with a predicted risk")
    for r in rows:
        r["phi"] = _phi(r["model"], cache)
    return kind, tol, rows


def right(pred: float, failures: int, trials: int, tol: float) -> bool:
    """The planned-path criterion: inside the Wilson 95% CI or within ``tol`` of it."""
    lo, hi = wilson_interval(failures, trials)
    return abs(ci_gap(pred, (float(lo), float(hi)))) <= tol


def main(argv: list[str] | None = None) -> list[dict]:
    a = parse(argv)
    out = []
    for f in a.results:
        kind, tol, rows = planned_rows(Path(f))
        distinct = list({r["key"]: r for r in reversed(rows)}.values())[::-1]  # first row of each route
        r = np.array([x["predicted"] for x in distinct])
        n = np.array([x["trials"] for x in distinct])
        k = np.array([x["failures"] for x in distinct])
        phi = np.array([x["phi"] for x in distinct])
        ok = [right(x["predicted"], x["failures"], x["trials"], tol) for x in distinct]
        res = {"file": f, "kind": kind, "tolerance": tol, "rows": len(rows),
               "rows_within": sum(right(x["predicted"], x["failures"], x["trials"], tol) for x in rows),
               "paths": len(distinct), "within": int(sum(ok)),
               "null": within_tolerance_null(r, n, phi, tol, int(sum(ok)), draws=a.draws, seed=a.seed),
               "null_binomial": within_tolerance_null(r, n, 0.0, tol, int(sum(ok)), draws=a.draws, seed=a.seed),
               "phi_model": sorted(set(phi.tolist())), "phi_paths": dispersion_mle(k, n, r),
               "phi_paths_ci": list(dispersion_interval(k, n, r)),
               "per_path": [{"task": x["task"], "method": x["method"], "predicted": x["predicted"],
                             "observed": x["failures"] / x["trials"], "trials": x["trials"], "within": w}
                            for x, w in zip(distinct, ok)]}
        print(json.dumps(res))
        out.append(res)
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(main)
