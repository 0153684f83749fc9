"""Evaluation: ``python training/evaluate.py`` — risk-aware planner vs RL agent vs baselines.

Per task (start -> each viewpoint), compares

* ``risk_aware_learned``: the risk-aware planner (exact tether-aware mode) with the r_k
  learned by fit_risk.py (the ensemble's mean model),
* ``risk_aware_pessimistic``: the same on the ensemble's upper model, mean + ``planner.kappa``
  standard deviations at every knot (predicted risk reported from the mean model),
* ``risk_aware_refined``: the same on the model refine.py refitted on the planner's own
  paths (``refined_run``; its predicted risk from that model),
* ``risk_aware_default``: the same planner with the hand-set default curves,
* ``additive``: the conventional additive planner (Sec. IV.C),
* ``shortest``: the shortest path,
* ``rl``: the PPO/DQN agent of train_rl.py (flying closed loop in TetheredStair-v0), one
  policy for all tasks; ``rl_stochastic``: the same agent sampling its actions;
  ``rl_per_task``: an agent trained on that task alone (``rl_task_runs``), greedy.

Each planner path is flown ``trials`` times with different seeds; the agent runs as many
episodes, with the same seeds (``task_seeds``: one stream per task name). Reported per
method: success rate with a Wilson 95% CI, predicted path risk (Eq. 3 with the learned r_k)
vs observed failure rate, failure-reason counts, compute cost (planning or inference time;
training time). Writes ``results.json``, ``results.md`` and figures (``paths.png``: paths
coloured by state risk; ``failures.png``: where trials failed; ``state_hazards.png``: per
planned path, each state's predicted risk against its observed hazard, the trials failing
there over those reaching it, with a 95% CI, also in ``results.json`` as ``state_hazard``:
where a path's predicted risk is wrong, at which states) to ``runs/<name>/`` or
``--out DIR``; ``--readme`` copies the table into README.md. ``results.json`` is written last
in the folder: a folder without it is unfinished (an earlier run's is removed before anything
else is written). The output folder is held (:mod:`training.lock`) for the whole run: a second
run on it fails at once, naming the first.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

import risk
from training import atomic, lock
from training import config as C
from training.collect_trials import MAX_TRIALS, MAX_WORKERS, fly_paths, resolve, trial_seed
from training.executor import BACKENDS, Executor, ExecutorError, tick
from training.log import LOGGER, add_quiet, quiet_requested, setup
from training.metrics import ci_gap, state_hazards, wilson_interval

__all__ = ["EvalConfig", "main", "METHODS", "task_seeds", "planning_model"]

METHODS = ("risk_aware_learned", "risk_aware_pessimistic", "risk_aware_refined", "risk_aware_default", "additive", "shortest", "rl",
           "rl_stochastic", "rl_per_task")
"""``rl``: the agent's greedy (deterministic) policy; ``rl_stochastic``: the same agent sampling
its actions, as in training (each episode's draws seeded by the episode seed);
``rl_per_task``: per task, the greedy policy of an agent trained on that task alone."""
RL_METHODS = {"rl": True, "rl_stochastic": False, "rl_per_task": True}  # method -> deterministic
README_START, README_END = "<!-- results:start -->", "<!-- results:end -->"
README_FIGURE = "docs/figures/planned_paths.png"
"""Where ``--readme`` also puts the run's ``paths.png`` (the README shows it)."""
CALIBRATION_TOLERANCE = 0.03
"""How far outside the Wilson CI a predicted path risk may lie and still count as calibrated."""
PREDICTORS = ("refined", "learned")
"""Values of ``predict_with``."""
MODEL_FREE = ("risk_aware_default", "additive", "shortest")
"""The planners that plan without a learned model (their paths are predicted by ``predict_with``'s)."""
FINISHED = "results.json"
"""The file the job writes last in its folder: a run folder without it is unfinished."""
MAX_EPISODE_STEPS = 100_000
"""Upper bound of ``rl_max_steps`` (train_rl.py's ``max_episode_steps`` has the same)."""


@dataclass
class PlannerConfig:
    """Settings of the planners on the learned model."""

    kappa: float = 1.0
    """Pessimism of ``risk_aware_pessimistic``: each element's hazard at every knot is the
    ensemble members' mean plus kappa standard deviations
    (:meth:`risk.DecomposedRisk.pessimistic`); 0 = the mean model (``risk_aware_learned``)."""

    def validate(self) -> None:
        from risk.decomposed import check_kappa

        try:
            check_kappa(self.kappa)
        except ValueError as e:
            raise C.ConfigError(f"planner.kappa: {e}") from None


@dataclass
class EvalConfig:
    """Settings of one evaluation run."""

    name: str = "evaluate"
    """Run name: outputs go to runs/<name>/ unless --out is given."""
    scene: str = "configs/staircase.yaml"
    """Simulator config."""
    tasks: list[str] = field(default_factory=lambda: ["green", "red"])
    """Viewpoint names (goals from the scene's start)."""
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    """Methods to compare (see METHODS)."""
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    """The learned planners' settings (``planner.kappa``)."""
    trials: int = 200
    """Trials (episodes) per method and task."""
    seed: int = 1000
    """Root seed of the trials (distinct from the training seeds; 0 .. 2**32 - 1); see ``task_seeds``."""
    fit_run: str = "runs/default"
    """fit_risk.py output folder (model.pt) of the learned r_k: by default the main job's
    (``python training/fit_risk.py``: six elements + the interaction element);
    ``runs/interaction`` is the same model on five times the training paths."""
    refined_run: str = "runs/refine"
    """refine.py output folder (model.pt) of ``risk_aware_refined``."""
    predict_with: str = "refined"
    """The learned model that predicts the risk of the paths of the planners that plan without
    one (risk_aware_default, additive, shortest): ``refined`` (refined_run's, the project's
    final model) or ``learned`` (fit_run's). A learned planner's path is always predicted by
    the model it planned on."""
    rl_run: str = "runs/rl"
    """train_rl.py output folder (model.zip, train.json) of the agent of all tasks."""
    rl_task_runs: dict[str, str] = field(default_factory=lambda: {"green": "runs/rl_green", "red": "runs/rl_red"})
    """Task -> train_rl.py output folder of an agent trained on that task alone
    (``rl_per_task``), e.g. ``python training/train_rl.py --out runs/rl_red "tasks=[red]"``."""
    rl_max_steps: int = 40
    """Episode step limit for the agent."""
    workers: int = 0
    """Parallel simulator workers; 0 = cores (or a joined Ray cluster's CPUs)."""
    backend: str = "process"
    """Where trials and RL episodes run: ``process`` or ``ray`` (:mod:`training.executor`)."""
    address: str | None = None
    """Ray only: ``auto`` or ``HOST:PORT`` of a running cluster; None starts a local Ray."""

    def validate(self) -> None:
        self.planner.validate()
        if self.predict_with not in PREDICTORS:
            raise C.ConfigError(f"predict_with must be one of {list(PREDICTORS)}, got {self.predict_with!r}")
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise C.ConfigError(f"methods: unknown or empty {bad}; known: {METHODS}")
        if self.trials < 1:
            raise C.ConfigError(f"trials must be >= 1, got {self.trials}")
        if self.rl_max_steps < 1:
            raise C.ConfigError(f"rl_max_steps must be >= 1, got {self.rl_max_steps}")
        if self.workers < 0:
            raise C.ConfigError(f"workers must be >= 0 (0 = cores), got {self.workers}")
        for k, hi in (("trials", MAX_TRIALS), ("rl_max_steps", MAX_EPISODE_STEPS), ("workers", MAX_WORKERS)):
            C.check_at_most(getattr(self, k), hi, k)
        C.check_seed(self.seed)
        if self.backend not in BACKENDS:
            raise C.ConfigError(f"backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if self.address is not None and self.backend != "ray":
            raise C.ConfigError(f"address ({self.address!r}) needs backend=ray")
        if not self.tasks:
            raise C.ConfigError("tasks must name at least one viewpoint")
        if not isinstance(self.rl_task_runs, dict):
            raise C.ConfigError(f"rl_task_runs must map task -> run folder, got {self.rl_task_runs!r}")
        missing = [t for t in self.tasks if t not in self.rl_task_runs]
        if "rl_per_task" in self.methods and missing:
            raise C.ConfigError(f"rl_per_task: rl_task_runs has no run for task(s) {missing}; "
                                "train one with train_rl.py --out DIR \"tasks=[TASK]\" or drop rl_per_task from methods")

    def rl_folder(self, method: str, task: str) -> str:
        """The train_rl.py output folder ``method`` uses on ``task``."""
        return self.rl_task_runs[task] if method == "rl_per_task" else self.rl_run


# -- RL rollouts (worker side) -------------------------------------------------------------------
def _init_agent(scene: str, model_path: str, max_steps: int):
    """A worker's RL agent and its env, loaded once per worker."""
    import gymnasium as gym
    from stable_baselines3 import DQN, PPO

    import envs  # noqa: F401

    algo = json.loads((Path(model_path).parent / "train.json").read_text()).get("algo", "ppo")
    model = (PPO if algo == "ppo" else DQN).load(model_path, device="cpu")
    env = gym.make("TetheredStair-v0", config=scene, max_episode_steps=max_steps)
    return model, env


def _episodes(agent, jobs: list[tuple[int, tuple, int, bool]]) -> list[tuple[int, dict]]:
    import torch

    model, env = agent
    out = []
    for i, goal, seed, deterministic in jobs:
        torch.manual_seed(seed)  # the stochastic policy's action draws
        obs, info = env.reset(seed=seed, options={"goal": tuple(goal)})
        cells, t_inf, done = [info["cell"]], 0.0, False
        reward, reason, fail_state = 0.0, info["failure_reason"], 0 if info["failure_reason"] else None
        while not done and reason is None:
            t = time.perf_counter()
            action, _ = model.predict(obs, deterministic=deterministic)
            t_inf += time.perf_counter() - t
            obs, reward, term, trunc, info = env.step(int(action))
            cells.append(info["cell"])
            reason = info["failure_reason"]
            done = term or trunc
            if reason is not None:
                fail_state = len(cells) - 1
        if reason is None and reward < 1.0:
            reason = "time_limit"
            fail_state = len(cells) - 1
        out.append((i, {"success": reward >= 1.0, "reason": reason, "failed_state": fail_state,
                        "cells": [list(map(int, c)) for c in cells], "inference_seconds": t_inf}))
        tick()
    return out


def _run_rl(cfg: EvalConfig, run: str, goal, seeds, progress: bool, deterministic: bool = True) -> list[dict]:
    from tqdm import tqdm

    model_path = resolve(run) / "model.zip"
    if not model_path.is_file():
        raise ValueError(f"no RL model at {model_path}: run training/train_rl.py first or drop the RL methods")
    jobs = [(i, goal, s, deterministic) for i, s in enumerate(seeds)]
    chunks = [jobs[lo : lo + 10] for lo in range(0, len(jobs), 10)]
    res: list = [None] * len(jobs)
    workers = min(cfg.workers or os.cpu_count() or 1, len(chunks))
    args = (str(resolve(cfg.scene)), str(model_path), cfg.rl_max_steps)
    with tqdm(total=len(jobs), desc=f"rl episodes ({'greedy' if deterministic else 'sampled'})", unit="ep",
              disable=not progress) as bar, \
            Executor(_init_agent, args, backend=cfg.backend, workers=workers, address=cfg.address) as ex:
        for _, out in ex.run(_episodes, chunks, progress=bar):
            for i, r in out:
                res[i] = r
    return res


def check_task_agent(train: dict, task: str, goal, run: str) -> None:
    """Raise ValueError unless the run (its ``train.json``) trained on ``task``'s goal alone."""
    goals = [list(map(int, g)) for g in train.get("goals", [])]
    if goals != [list(map(int, goal))]:
        raise ValueError(f"rl_per_task on {task!r}: {run} was trained on goals {goals}, "
                         f"not on {task}'s viewpoint {list(map(int, goal))} alone")


def _train_info(run: str) -> dict:
    """``train.json`` of a train_rl.py run folder."""
    f = resolve(run) / "train.json"
    if not f.is_file():
        raise ValueError(f"no {f}: run training/train_rl.py first or drop the RL methods")
    return json.loads(f.read_text())


def score_path(cfg: EvalConfig, scene, model, path, seeds, desc: str = "trials", progress: bool = True) -> dict:
    """Fly ``path`` (cells) open loop once per seed and set its learned predicted risk (Eq. 3)
    against the observed failure rate: the summary of :func:`_summary` plus predicted risk,
    calibration gap, path, per-state risk and the failing states."""
    path = np.asarray(path)
    recs = fly_paths(cfg.scene, [(path.tolist(), s) for s in seeds], cfg.workers, desc=desc, progress=progress,
                     backend=cfg.backend, address=cfg.address)
    outs = [{"success": r.success, "reason": r.failure_reason, "failed_state": r.failed_state} for r in recs]
    table = model.risk(model.rows(scene.feature_context, path))
    predicted = risk.path_risk(table)
    d = _summary(outs)
    failed = [o["failed_state"] for o in outs if not o["success"]]
    return d | {
        "predicted_risk": predicted,
        "calibration_gap": ci_gap(predicted, d["failure_ci"]),
        "path": path.tolist(),
        "state_risk": risk.state_risk(table).tolist(),
        "failed_states": failed,
        "state_hazard": state_hazards(failed, len(path), len(outs)),
    }


# -- planners ------------------------------------------------------------------------------------
def plan_task(method: str, scene, model, start, goal, kappa: float = 0.0):
    """The path ``method`` (one of :data:`METHODS` but the RL ones) plans from ``start`` to
    ``goal`` in ``scene``, and its planning time [s]. The learned planners plan on ``model``
    (``risk_aware_pessimistic`` on its mean + ``kappa`` std); the others need no model."""
    from planners import AdditivePlanner, RiskAwarePlanner, ShortestPathPlanner

    ctx, conn = scene.feature_context, scene.cfg.grid.connectivity
    t = time.perf_counter()
    if method in ("risk_aware_learned", "risk_aware_pessimistic", "risk_aware_refined"):
        els = model.elements(ctx, goal=goal, kappa=kappa if method == "risk_aware_pessimistic" else 0.0)
        plan = RiskAwarePlanner(ctx.grid, els, connectivity=conn, traverse="exact").plan(start, goal)
    elif method == "risk_aware_default":
        plan = RiskAwarePlanner(ctx.grid, risk.paper_elements(ctx), connectivity=conn, traverse="exact").plan(start, goal)
    elif method == "additive":
        plan = AdditivePlanner(ctx.grid, risk.paper_elements(ctx), connectivity=conn).plan(start, goal)
    else:
        plan = ShortestPathPlanner(ctx.grid, connectivity=conn).plan(start, goal)
    return plan.path, time.perf_counter() - t


def _summary(outcomes: list[dict]) -> dict:
    n = len(outcomes)
    ok = sum(o["success"] for o in outcomes)
    lo, hi = wilson_interval(ok, n)
    flo, fhi = wilson_interval(n - ok, n)
    return {"trials": n, "successes": ok, "success_rate": ok / n, "success_ci": [float(lo), float(hi)],
            "failure_rate": 1 - ok / n, "failure_ci": [float(flo), float(fhi)],
            "failure_reasons": dict(Counter(o["reason"] for o in outcomes if not o["success"]))}


def planning_model(results: str | Path) -> Path:
    """The model file a results file's learned planner planned with (its ``fit_run``)."""
    try:
        fit_run = json.loads(Path(results).read_text())["config"]["fit_run"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{results} is not a results file of evaluate.py ({e})") from None
    return resolve(fit_run) / "model.pt"


def task_seeds(scene, task: str, seed: int, n: int) -> list[int]:
    """Seeds of the ``n`` trials (episodes) of viewpoint ``task``: stream ``j`` of root
    ``seed``, ``j`` the task's index among the scene's viewpoint names in sorted order. Every
    method of a task flies the same seeds, and a task draws the same seeds whichever other
    tasks are evaluated with it (``tasks=[red]`` reproduces the red rows of the full table)."""
    names = sorted(scene.viewpoint_cells)
    if task not in names:
        raise ValueError(f"unknown task {task!r}; viewpoints: {names}")
    j = names.index(task)
    return [trial_seed(seed, j, k) for k in range(n)]


def main(cfg: EvalConfig, out: str | Path | None = None, progress: bool = True, readme: bool = False,
         readme_cmd: str = "python training/evaluate.py") -> Path:
    """Evaluate every method on every task; returns the output folder.

    Raises
    ------
    ValueError
        A missing fit_run (before anything is written) or RL run, FolderLockedError (another
        job holds the folder; nothing written), OutDirError (a folder or file that cannot be
        written: one line naming it).
    """
    import envs
    from risk.learned import load_model

    with lock.hold(Path(out) if out is not None else resolve(f"runs/{cfg.name}")) as out_dir, \
            atomic.write_errors(out_dir):
        # What the run needs is checked before it writes (a folder this run made is removed then).
        scene = envs.Scene(envs.load_config(resolve(cfg.scene)))
        model_file = resolve(cfg.fit_run) / "model.pt"
        if not model_file.is_file():
            raise ValueError(f"fit_run {cfg.fit_run!r} has no model.pt: run python training/fit_risk.py "
                             "(it writes runs/default, the default fit_run), or set fit_run")
        model = load_model(model_file)
        if "risk_aware_pessimistic" in cfg.methods and cfg.planner.kappa > 0 and getattr(model, "members", 1) < 2:
            raise ValueError(f"risk_aware_pessimistic: the model of fit_run {cfg.fit_run!r} ({type(model).__name__}) "
                             "has no ensemble to be pessimistic over; fit a decomposed model "
                             "(model.interaction=pairs) or drop risk_aware_pessimistic from methods")
        refined = None
        if "risk_aware_refined" in cfg.methods or (cfg.predict_with == "refined" and set(MODEL_FREE) & set(cfg.methods)):
            rf = resolve(cfg.refined_run) / "model.pt"
            if not rf.is_file():
                raise ValueError(f"refined_run {cfg.refined_run!r} has no model.pt: run python training/refine.py "
                                 "(it writes runs/refine), or drop risk_aware_refined from methods and set "
                                 "predict_with=learned")
            refined = load_model(rf)
        (out_dir / FINISHED).unlink(missing_ok=True)  # an earlier run's finish mark: unfinished until ours
        atomic.write_text(out_dir / "config.yaml", yaml.safe_dump(C.to_dict(cfg), sort_keys=False))
        return _evaluate(cfg, out_dir, scene, model, progress, readme, readme_cmd, refined)


def _evaluate(cfg: EvalConfig, out_dir: Path, scene, model, progress: bool, readme: bool, readme_cmd: str,
              refined=None) -> Path:
    """:func:`main` in a held ``out_dir``; :data:`FINISHED` last."""
    start = scene.start_cell
    results: dict = {"tasks": {}, "config": C.to_dict(cfg)}
    for task in cfg.tasks:
        seeds = task_seeds(scene, task, cfg.seed, cfg.trials)  # refuses an unknown task
        goal = scene.viewpoint_cells[task]
        task_res = {}
        for method in cfg.methods:
            if method in RL_METHODS:
                run = cfg.rl_folder(method, task)
                train = _train_info(run)
                if method == "rl_per_task":
                    check_task_agent(train, task, goal, run)
                outs = _run_rl(cfg, run, goal, seeds, progress, deterministic=RL_METHODS[method])
                d = _summary(outs) | {
                    "predicted_risk": None,
                    "inference_seconds_per_episode": float(np.mean([o["inference_seconds"] for o in outs])),
                    "train_seconds": train.get("train_seconds"),
                    "failed_cells": [o["cells"][o["failed_state"]] for o in outs if not o["success"]],
                }
            else:
                own = refined if method == "risk_aware_refined" else model  # the model it planned on
                path, secs = plan_task(method, scene, own, start, goal, cfg.planner.kappa)
                by = cfg.predict_with if method in MODEL_FREE else \
                    "refined" if method == "risk_aware_refined" else "learned"
                d = score_path(cfg, scene, refined if by == "refined" else model, path, seeds,
                               desc=f"{task}/{method}", progress=progress)
                d["plan_seconds"] = secs
                d["predicted_by"] = by
            task_res[method] = d
        results["tasks"][task] = task_res
    table = markdown(results)
    atomic.write_text(out_dir / "results.md", table)
    from training import figures

    figures.eval_paths(out_dir / "paths.png", scene, results)
    figures.eval_failures(out_dir / "failures.png", scene, results)
    figures.eval_state_hazards(out_dir / "state_hazards.png", results)
    atomic.write_text(out_dir / FINISHED, json.dumps(results, indent=2))  # last in the folder: marks it finished
    if readme:
        update_readme(resolve("README.md"), table, cmd=readme_cmd)
        fig = resolve(README_FIGURE)
        fig.parent.mkdir(parents=True, exist_ok=True)
        tmp = fig.with_name(f".{fig.name}.tmp")
        shutil.copyfile(out_dir / "paths.png", tmp)
        tmp.replace(fig)  # the README's figure: the planned paths coloured by state risk
    return out_dir


def markdown(results: dict) -> str:
    """The results table (one row per task and method)."""
    lines = [
        "| task | method | success rate [95% CI] | predicted risk (learned r_k) | observed failure [95% CI] | main failure reasons | compute |",
        "|---|---|---|---|---|---|---|",
    ]
    planned: dict[str, list[bool]] = {}
    for task, per in results["tasks"].items():
        for m, d in per.items():
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(d["failure_reasons"].items(), key=lambda kv: -kv[1])[:3])
            if d["predicted_risk"] is None:
                pred = "n/a (closed loop)"
            else:
                gap = ci_gap(d["predicted_risk"], d["failure_ci"])
                verdict = "in CI" if gap == 0 else f"{'over' if gap > 0 else 'under'} by {abs(gap):.3f}"
                pred = f"{d['predicted_risk']:.3f} ({verdict})"
                planned.setdefault(d.get("predicted_by", "learned"), []).append(abs(gap) <= CALIBRATION_TOLERANCE)
                if d.get("predicted_by") == "refined" and m != "risk_aware_refined":
                    pred += " [refined]"
            if "plan_seconds" in d:
                cost = f"plan {d['plan_seconds'] * 1e3:.0f} ms"
            else:
                cost = f"train {d['train_seconds'] or 0:.0f} s, {d['inference_seconds_per_episode'] * 1e3:.1f} ms/episode"
            lines.append(
                f"| {task} | {m} | {d['success_rate']:.3f} [{d['success_ci'][0]:.3f}, {d['success_ci'][1]:.3f}] "
                f"| {pred} | {d['failure_rate']:.3f} [{d['failure_ci'][0]:.3f}, {d['failure_ci'][1]:.3f}] "
                f"| {reasons or '-'} | {cost} |"
            )
    n = next(iter(next(iter(results["tasks"].values())).values()))["trials"]
    lines.append(f"\n{n} trials per task and method.")
    if planned:
        names = {"learned": "fit_run's mean model (learned, pessimistic rows)",
                 "refined": "the refined model (refined row; [refined]: the other planners' paths)"}
        if set(planned) == {"learned"}:
            names["learned"] = "the learned model"
        counts = "; ".join(f"by {names[k]}: {sum(v)} of {len(v)}" for k, v in planned.items())
        lines.append(f"Planned paths whose predicted risk is inside the observed failure rate's 95% CI, or within "
                     f"{CALIBRATION_TOLERANCE} of it, {counts}.")
    return "\n".join(lines) + "\n"


def update_readme(readme: Path, table: str, cmd: str) -> None:
    """Replace the README's results block (between the markers) with ``table``."""
    text = readme.read_text()
    if README_START not in text or README_END not in text:
        raise ValueError(f"{readme} has no {README_START} ... {README_END} block")
    head, rest = text.split(README_START, 1)
    _, tail = rest.split(README_END, 1)
    block = f"{README_START}\n_Produced by `{cmd} --readme`; do not edit by hand._\n\n{table}{README_END}"
    atomic.write_text(readme, head + block + tail)


def parse(argv: list[str] | None = None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="YAML (default configs/evaluate.yaml)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--readme", action="store_true", help="write the results table into README.md")
    add_quiet(ap)
    ap.add_argument("overrides", nargs="*", help="key=value overrides, e.g. trials=50")
    a = ap.parse_args(argv)
    path = Path(a.config) if a.config else resolve("configs/evaluate.yaml")
    cfg = C.load_section(EvalConfig, path, "evaluate", C.parse_overrides(a.overrides))
    cmd = " ".join(["python training/evaluate.py", *([f"--config {a.config}"] if a.config else []),
                    *map(shlex.quote, a.overrides)])
    return cfg, (Path(a.out) if a.out else None), a.readme, cmd


if __name__ == "__main__":
    quiet = quiet_requested()
    setup(quiet)
    try:
        cfg, out, readme, cmd = parse()
        d = main(cfg, out, progress=not quiet, readme=readme, readme_cmd=cmd)
    except (ValueError, ExecutorError) as e:
        sys.exit(f"error: {e}")
    print((d / "results.md").read_text())
    LOGGER.info("wrote %s", d)
