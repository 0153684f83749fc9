"""What fails at a planned path's last state: the detector, the localisation and the cable there.

    python studies/stop_failures.py [--scene configs/stairwell_wide.yaml] [--task under]
        [--method risk_aware_learned] [--model runs/default/model.pt] [--trials 40] [--seed 30000]

A diagnostic for issue 29's second-scene miss, not part of the framework (it changes no model
and no simulator). It plans one planner's path (as evaluate.py and transfer.py do) and flies
it ``--trials`` times in this process. A failure's label can be ``tether_contact``, which is an
attribution (envs.failure): here each failure also keeps the detector that fired
(``collision_wall``, ``stuck``, ...), read from the flight's own detector. For the trials that
fly the last move (the braking to rest and the hover at the viewpoint, the ``stop`` element)
it reports, per control step of that move and averaged per trial: the share of steps with a
snagged cable link, the links touching the scene, the tether-angle estimate's error
[m] (:meth:`envs.tether.Tether.angle_estimate` minus the true position), the
localisation error the controller flies on [m] (estimated minus true position) and the
camera's true line of sight to the UAV (the simulator's own visibility, 1 = in full view,
which the localisation leans on); and, at each failure there, the true distance to the
viewpoint [m].

The last move is held until the *true* position is within ``sim.reach_tolerance`` of the
cell centre and settled, while a pass-through move ends when the *estimated* position passes
within ``sim.acceptance_radius``: a biased estimate fails a stop (``stuck``) and not a pass.
Trial ``k`` is seeded ``training.shards.trial_seed(seed, 0, k)`` (root 30000, as
benchmarks/cable_contact.py: none of evaluate.py's, refine.py's or the collection's). One
JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import cable_contact  # noqa: E402
import envs  # noqa: E402
from training.collect_trials import resolve  # noqa: E402
from training.evaluate import MODEL_FREE, plan_task  # noqa: E402
from training.shards import trial_seed  # noqa: E402


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = cable_contact.path_parser(__doc__.splitlines()[0], "configs/stairwell_wide.yaml", "under")
    return cable_contact.checked(ap, argv)


class _Watch:
    """Per control step of one move: the detector's own reason and the cable's state."""

    def __init__(self, sim):
        self.sim, self.raw, self.steps, self.vis = sim, None, [], 1.0
        det, step, sense = sim.detector.update, sim._control_step, sim._sense

        def look(*args, **kw):
            out = sense(*args, **kw)
            self.vis = out[2]
            return out

        def update(*args, **kw):
            r = det(*args, **kw)
            if r is not None and self.raw is None:
                self.raw = r
            return r

        def control(*args, **kw):
            r = step(*args, **kw)
            t = sim.tether
            self.steps.append((0 if t is None else len(t.snags), sim.n_contacts,
                               float(np.linalg.norm(sim.tether_error)),
                               float(np.linalg.norm(np.asarray(sim.est_pos) - sim.state.pos)), float(self.vis)))
            return r

        sim.detector.update = update  # this flight's detector (reset makes a new one)
        sim._control_step = control
        sim._sense = look


def fly(scene, path: np.ndarray, seeds, progress: bool = True) -> list[dict]:
    """Per trial: the state it failed at (None: success), its label, the detector that fired,
    and for a trial that flew the last move its per-step means there."""
    from envs.trial import TrialRunner

    out = []
    goal = scene.cell_centre(path[-1])
    with TrialRunner(scene.cfg) as runner:
        sim = runner.sim
        for s in tqdm(seeds, desc="trials", unit="trial", disable=not progress):
            for k in ("_control_step", "_sense"):
                sim.__dict__.pop(k, None)
            reason = sim.reset(path[0], np.random.default_rng(int(s)))
            w = _Watch(sim) if reason is None else None
            state = 0 if reason is not None else None
            last = None
            for i in range(1, len(path)):
                if reason is not None:
                    break
                if i == len(path) - 1:
                    w.steps.clear()
                reason = sim.fly_to(path[i], final=i == len(path) - 1).reason
                if reason is not None:
                    state = i
            if w is not None and state in (None, len(path) - 1):
                a = np.asarray(w.steps, float)
                last = {"snag_share": float((a[:, 0] > 0).mean()), "touching_links": float(a[:, 1].mean()),
                        "tether_angle_error": float(a[:, 2].mean()), "localisation_error": float(a[:, 3].mean()),
                        "visibility": float(a[:, 4].mean()),
                        "distance_to_viewpoint": None if state is None else float(np.linalg.norm(sim.state.pos - goal))}
            out.append({"failed_state": state, "label": reason, "detector": None if w is None else w.raw,
                        "last_move": last})
        for k in ("_control_step", "_sense"):
            sim.__dict__.pop(k, None)
    return out


def _mean(rows: list[dict], key: str) -> float | None:
    v = [r[key] for r in rows if r[key] is not None]
    return float(np.mean(v)) if v else None


def main(argv: list[str] | None = None, progress: bool = True) -> dict:
    a = parse(argv)
    scene = envs.Scene(envs.load_config(resolve(a.scene)))
    if a.task not in scene.viewpoint_cells:
        raise ValueError(f"unknown task {a.task!r}; viewpoints: {sorted(scene.viewpoint_cells)}")
    from risk.learned import load_model

    model = None if a.method in MODEL_FREE else load_model(resolve(a.model))
    path, _ = plan_task(a.method, scene, model, scene.start_cell, scene.viewpoint_cells[a.task], a.kappa)
    path = np.asarray(path)
    flights = fly(scene, path, [trial_seed(a.seed, 0, k) for k in range(a.trials)], progress)
    n = len(path)
    last = [f for f in flights if f["last_move"] is not None]
    failed_last = [f["last_move"] for f in last if f["failed_state"] == n - 1]
    ok_last = [f["last_move"] for f in last if f["failed_state"] is None]
    out = {"scene": a.scene, "task": a.task, "method": a.method, "states": n, "trials": a.trials,
           "failed": sum(f["failed_state"] is not None for f in flights),
           "by_state": {str(i): dict(Counter(f"{f['label']}<-{f['detector']}" for f in flights if f["failed_state"] == i))
                        for i in sorted({f["failed_state"] for f in flights if f["failed_state"] is not None})},
           "last_move": {"flown": len(last), "failed": len(failed_last),
                         "failed_mean": {k: _mean(failed_last, k) for k in (failed_last[0] if failed_last else {})},
                         "succeeded_mean": {k: _mean(ok_last, k) for k in (ok_last[0] if ok_last else {})},
                         "reach_tolerance": scene.cfg.sim.reach_tolerance}}
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(lambda: print(json.dumps(main())))
