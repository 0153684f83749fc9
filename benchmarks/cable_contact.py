"""Where the simulated cable touches the scene along a planned path, against the taut-tether feature.

The learned model sees the tether through the taut-tether model of :mod:`risk.tether`
(``tether_length``, ``tether_contacts``: wraps around obstacle corners of the planning grid).
The simulated cable (:mod:`envs.tether`) is a chain of links that sags with its slack and lies
on edges the taut line clears. This flies one planner's path (default: the main job's model,
exact search, to ``red``) and reports per state: the ``tether_contacts`` feature, the share
of the move's simulated time with a link of the cable touching the scene (the move's
``contact_time`` over its time, :class:`envs.sim.MoveResult`), how many trials reached the
state and how many failed there, with their reasons. A diagnostic of where the feature and
the physics part; it fits nothing and changes no model.

With a scoring model (``--score FILE``; by default the planning model of a learned method,
none for a model-free one) each state also carries its predicted risk r_i (Eq. 3's state
term of the mean model) and the elements with r_e >= 0.005 there, beside the observed hazard:
where along a path the model's error sits, also in a scene it never saw (``--scene``).

    python benchmarks/cable_contact.py [--task red] [--method risk_aware_learned]
        [--model runs/default/model.pt] [--score FILE] [--scene FILE] [--trials 40] [--seed 30000]

Trial ``k`` is seeded ``training.shards.trial_seed(seed, 0, k)``; the default root 30000 is
none of the roots evaluate.py (0), refine.py (2029) or the collection (0) draws from. Flown in
this process (the per-move contact times are not part of a trial record), about 0.7 s a trial
on the 26-state red route. One JSON line.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np
from tqdm import tqdm

import envs
import risk
from training.collect_trials import resolve
from training.evaluate import METHODS, MODEL_FREE, RL_METHODS, plan_task
from training.metrics import state_hazards
from training.shards import trial_seed


def path_parser(description: str, scene: str, task: str) -> argparse.ArgumentParser:
    """The options of a script that flies one planner's path to one viewpoint on seeds of its
    own (this one, studies/stop_failures.py): ``--scene``, ``--task``, ``--method``,
    ``--model``, ``--kappa``, ``--trials``, ``--seed``; :func:`checked` validates them."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--task", default=task, help=f"viewpoint of the scene (default {task})")
    ap.add_argument("--method", default="risk_aware_learned",
                    choices=[m for m in METHODS if m not in RL_METHODS], help="planner whose path is flown")
    ap.add_argument("--model", default="runs/default/model.pt", help="model file the learned planners plan on")
    ap.add_argument("--scene", default=scene)
    ap.add_argument("--kappa", type=float, default=1.0, help="risk_aware_pessimistic's kappa (evaluate.yaml's)")
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--seed", type=int, default=30000)
    return ap


def checked(ap: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    a = ap.parse_args(argv)
    if a.trials < 1:
        ap.error(f"--trials must be >= 1, got {a.trials}")
    return a


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = path_parser(__doc__.splitlines()[0], "configs/staircase.yaml", "red")
    ap.add_argument("--score", default=None,
                    help="model file whose per-state r_i is reported (default: --model for a learned method)")
    return checked(ap, argv)


def fly(scene, path, seeds, progress: bool = True) -> list[list]:
    """Per trial, the moves it flew: ``(state index, contact share, failure reason or None)``
    (state 0: the hover at s_0, which has no move)."""
    from envs.trial import TrialRunner

    p = np.asarray(path)
    out = []
    with TrialRunner(scene.cfg) as runner:
        sim = runner.sim
        for s in tqdm(seeds, desc="trials", unit="trial", disable=not progress):
            reason = sim.reset(p[0], np.random.default_rng(int(s)))
            moves = [(0, None, reason)]
            for i in range(1, len(p)):
                if reason is not None:
                    break
                res = sim.fly_to(p[i], final=i == len(p) - 1)
                reason = res.reason
                # both times are sums of control periods, so their ratio can round past 1
                moves.append((i, min(res.contact_time / res.time, 1.0), reason))
            out.append(moves)
    return out


def summary(path, contacts_feature, flights, element_risk=None, element_names=()) -> list[dict]:
    """Per state: the feature, the trials that reached it and failed there
    (:func:`training.metrics.state_hazards`, with the observed hazard and its CI), the mean
    contact share of their moves into it (None for s_0 or a state no trial reached) and the
    failure reasons; with ``element_risk`` ((n, E) r_e of a model, columns
    ``element_names``) also the state's predicted r_i = 1 - prod_e (1 - r_e) and the
    elements with r_e >= 0.005."""
    failing = [f[-1] for f in flights if f[-1][2] is not None]  # each failed trial's last move
    h = state_hazards([m[0] for m in failing], len(path), len(flights))
    rows = []
    for i in range(len(path)):
        shares = [m[1] for f in flights for m in f if m[0] == i and m[1] is not None]
        rows.append({"state": i, "cell": [int(v) for v in path[i]], "contacts_feature": int(contacts_feature[i]),
                     "reached": h["at_risk"][i], "failed": h["failures"][i], "hazard": h["rate"][i],
                     "hazard_ci": [h["ci_low"][i], h["ci_high"][i]],
                     "touch_share": float(np.mean(shares)) if shares else None,
                     "reasons": dict(Counter(m[2] for m in failing if m[0] == i))})
        if element_risk is not None:
            r = np.asarray(element_risk[i], dtype=float)
            rows[-1]["predicted"] = float(-np.expm1(np.log1p(-r).sum()))
            rows[-1]["elements"] = {n: round(float(v), 4) for n, v in zip(element_names, r) if v >= 0.005}
    return rows


def main(argv: list[str] | None = None, progress: bool = True) -> dict:
    a = parse(argv)
    scene = envs.Scene(envs.load_config(resolve(a.scene)))
    from risk.learned import load_model

    model = None if a.method in MODEL_FREE else load_model(resolve(a.model))
    score = model if a.score is None else load_model(resolve(a.score))
    if a.task not in scene.viewpoint_cells:
        raise ValueError(f"unknown task {a.task!r}; viewpoints: {sorted(scene.viewpoint_cells)}")
    path, _ = plan_task(a.method, scene, model, scene.start_cell, scene.viewpoint_cells[a.task], a.kappa)
    path = np.asarray(path)
    feats = risk.path_features(scene.feature_context, path)
    flights = fly(scene, path, [trial_seed(a.seed, 0, k) for k in range(a.trials)], progress)
    er = None if score is None else score.risk(score.rows(scene.feature_context, path))
    states = summary(path, feats[:, risk.FEATURE_NAMES.index("tether_contacts")], flights, er,
                     () if score is None else score.element_names)
    failed = sum(r["failed"] for r in states)
    out = {"task": a.task, "method": a.method, "trials": a.trials, "observed_failure": failed / a.trials,
           "states": states}
    if score is not None:
        out["predicted"] = float(risk.path_risk(er))
    return out


if __name__ == "__main__":
    import sys

    try:
        print(json.dumps(main()))
    except ValueError as e:
        sys.exit(f"error: {e}")
