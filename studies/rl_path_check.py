"""Does the learned risk rank the RL agent's path and the planner's path the right way round?

    python studies/rl_path_check.py [--task red] [--run runs/rl_red] [--episodes 200]
        [--trials 200] [--results runs/evaluate/results.json] [--model M]

The agent (``--run``, a train_rl.py folder) flies ``--episodes`` greedy episodes to the
task's viewpoint, seeded like ``evaluate.py``. Its most frequent successful cell sequence is
then flown open loop, as a planned path, ``--trials`` times (the same seeds as the planner's
path below, which are not evaluate.py's), and so is the learned planner's path of the
evaluate.py results file. For both: the learned model's predicted risk (Eq. 3), the observed
failure rate with its Wilson 95% CI, and the failure reasons. The planner is exact for the
model, so if the agent's path fails less often in flight but the model scores it riskier, the
model (not the search) ranks these two paths wrongly.

Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import envs
from risk.learned import LearnedRisk, load_model
from training import config as C
from training.evaluate import EvalConfig, _run_rl, planning_model, score_path, task_seeds

ROOT = Path(__file__).resolve().parents[1]


def _open_loop(cfg: EvalConfig, scene, model: LearnedRisk, path: list, seeds: list[int], label: str) -> dict:
    d = score_path(cfg, scene, model, path, seeds, desc=label, progress=False)
    return {
        "path": d["path"],
        "predicted_risk": round(d["predicted_risk"], 3),
        "observed_failure": round(d["failure_rate"], 3),
        "failure_ci": [round(c, 3) for c in d["failure_ci"]],
        "gap": round(d["calibration_gap"], 3),
        "failure_reasons": d["failure_reasons"],
    }


def main(task: str, run: str, episodes: int, trials: int, results: Path, model_path: Path, seed: int = 1000) -> dict:
    if episodes < 1 or trials < 1:
        raise ValueError("--episodes and --trials must be >= 1")
    for f in (results, model_path):
        if not Path(f).is_file():
            raise ValueError(f"{f} not found: run fit_risk.py and evaluate.py first")
    cfg = C.load(EvalConfig, None, {"tasks": [task], "methods": ["rl"], "rl_run": run})  # the agent in --run
    scene = envs.Scene(envs.load_config(ROOT / cfg.scene))
    episode_seeds = task_seeds(scene, task, seed, episodes)  # refuses an unknown task
    goal = scene.viewpoint_cells[task]
    planned = json.loads(Path(results).read_text())["tasks"].get(task, {}).get("risk_aware_learned", {}).get("path")
    if not planned:
        raise ValueError(f"{results} has no risk_aware_learned path for {task!r}")
    eps = _run_rl(cfg, run, goal, episode_seeds, progress=True)
    won = Counter(tuple(map(tuple, e["cells"])) for e in eps if e["success"])
    out: dict = {"task": task, "run": run, "episodes": episodes, "successes": sum(e["success"] for e in eps),
                 "distinct_successful_paths": len(won), "trials": trials}
    model = load_model(model_path)
    seeds = task_seeds(scene, task, seed + 1, trials)
    if won:
        path, n = won.most_common(1)[0]
        out["agent_path"] = _open_loop(cfg, scene, model, [list(c) for c in path], seeds, "agent path") | {"episodes": n}
    out["planner_path"] = _open_loop(cfg, scene, model, planned, seeds, "planner path")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="red")
    ap.add_argument("--run", default="runs/rl_red")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--results", type=Path, default=ROOT / "runs/evaluate/results.json")
    ap.add_argument("--model", type=Path, help="default: the model the results file planned with")
    a = ap.parse_args()
    try:
        model = a.model or planning_model(a.results)
        print(json.dumps(main(a.task, a.run, a.episodes, a.trials, a.results, model)))
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
