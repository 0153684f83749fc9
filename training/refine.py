"""Plan, fly, refit: ``python training/refine.py`` — the learned model checked, and refitted,
on the paths the planner picks (issue 29).

A planner that minimises a learned risk goes where the model is most optimistic, which is
where it is most often wrong. Here, in rounds:

1. plan every task (start -> viewpoint) with the current model (exact tether-aware search on
   the ensemble's mean model; ``kappa`` > 0: on its upper model);
2. fly the planned path ``trials`` times, ``neighbours`` one-move detours of it (one
   interior state replaced by another free cell adjacent to both of its neighbours: the
   paths a small change of the model would pick instead) ``detour_trials`` times each, and
   the paths the ``rivals`` (the planners that need no learned model: hand-set curves,
   additive, shortest) pick for the task ``trials`` times each: the routes the model would
   have to rank right to pick the best one. A path (by its cells) already flown in an
   earlier round, or earlier in the round, is not flown again: its trials count for it;
3. if every planned and rival path's predicted risk is inside its observed Wilson 95% CI
   (on the trials of the round that flew it) or within ``tolerance`` of it, stop: the
   current model is the refined one;
4. else add the round's new trials to the *training* trials (never to validation or the
   held-out evaluation paths), refit with the model's own fit settings, and go on, up to
   ``rounds`` rounds (the last refit is then the refined model, its plans unchecked). A
   round that flies no new path stops: a refit on the same trials changes nothing.

The model's own collection (``collect.out`` of the fit_risk.py run stored in the model file)
is reused as it is: same train / validation / held-out split (``training.fit_risk``), same
model settings and seed. Refine trials get path ids from :data:`PATH_ID_BASE` up (never a
collection's) and seeds ``trial_seed(seed, path id, k)``, skipping any seed among the
evaluation seeds of the tasks (``eval_seed``, ``eval_trials``: ``training.evaluate``'s), so
no evaluation trial is ever flown, or fitted on, here.

Outputs in ``runs/<name>/`` (or ``--out``): ``model.pt`` (the refined model), ``rounds.json``
and ``rounds.md`` (per round and path: task, kind, path hash, predicted, observed, CI,
trials spent), ``rounds.png``, ``config.yaml``; ``refine.json`` last (the run's summary; a
folder without it is unfinished). Each round keeps ``round_<r>/``: ``plan.json``, one trial
shard per path (written atomically when its trials are flown), ``model.pt`` (its refit) and
``round.json`` (written last). A killed run resumes from what is on disk with ``--resume``
(the default): a path's shard is flown once, a round's refit done once; no trial is lost or
counted twice. The folder is held (:mod:`training.lock`) for the whole run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from training import atomic, lock
from training import config as C
from training.collect_trials import MAX_TRIALS, MAX_WORKERS, fly_paths, resolve, trial_seed
from training.evaluate import CALIBRATION_TOLERANCE, task_seeds
from training.executor import ExecutorError
from training.log import LOGGER, add_quiet, quiet_requested, setup
from training.metrics import ci_gap, wilson_interval
from training.shards import Trials, read_shard, write_shard

__all__ = ["RefineConfig", "main", "detours", "refine_seeds", "refit", "PATH_ID_BASE"]

PATH_ID_BASE = 1_000_000
"""Refine path ids start here (round r, task t, path j: ``BASE + 10_000 r + 100 t + j``);
a collection whose path ids reach it is refused."""
FINISHED = "refine.json"
RIVALS = ("risk_aware_default", "additive", "shortest")
"""The planners of ``training.evaluate`` that plan without the learned model, so their
paths are the same every round."""
MAX_ROUNDS = 100


@dataclass
class RefineConfig:
    """Settings of one refine run."""

    name: str = "refine"
    """Run name: outputs go to runs/<name>/ unless --out is given."""
    fit_run: str = "runs/default"
    """fit_risk.py output folder whose model.pt is refined (a decomposed model, kind pairs)."""
    scene: str = "configs/staircase.yaml"
    """Scene the tasks are planned and flown in: must be the model's (its collect.scene)."""
    physics: str | None = None
    """Simulator overlay: must be the model's (its collect.physics)."""
    tasks: list[str] = field(default_factory=lambda: ["green", "red"])
    """Viewpoint names (goals from the scene's start)."""
    rivals: list[str] = field(default_factory=lambda: list(RIVALS))
    """Planners (of :data:`RIVALS`) whose path to each task is flown ``trials`` times beside
    the learned planner's, trained on, and checked: [] checks the learned planner's own only."""
    rounds: int = 4
    """Round cap (>= 1)."""
    trials: int = 200
    """Trials of each planned path per round (evaluate.py's count: the check has its power)."""
    neighbours: int = 2
    """One-move detours of each planned path flown beside it (>= 0)."""
    detour_trials: int = 60
    """Trials of each detour per round."""
    kappa: float = 0.0
    """Plan on the ensemble's mean + kappa std (0 = the mean model, what evaluate's
    risk_aware_learned plans on)."""
    tolerance: float = CALIBRATION_TOLERANCE
    """How far outside the observed CI a planned path's prediction may be and count as right."""
    seed: int = 2029
    """Root seed of the refine trials and detours."""
    eval_seed: int = 1000
    """evaluate.py's root seed: its seeds of the tasks are never flown here."""
    eval_trials: int = 200
    """evaluate.py's trials per task (how many of its seeds to keep out)."""
    workers: int = 0
    """Parallel simulator workers; 0 = cores."""

    def validate(self) -> None:
        from risk.decomposed import check_kappa

        for k, lo in (("rounds", 1), ("trials", 1), ("detour_trials", 1), ("neighbours", 0), ("workers", 0),
                      ("eval_trials", 0)):
            if getattr(self, k) < lo:
                raise C.ConfigError(f"{k} must be >= {lo}, got {getattr(self, k)}")
        for k, hi in (("rounds", MAX_ROUNDS), ("trials", MAX_TRIALS), ("detour_trials", MAX_TRIALS),
                      ("workers", MAX_WORKERS),
                      ("neighbours", 20), ("eval_trials", MAX_TRIALS)):
            C.check_at_most(getattr(self, k), hi, k)
        try:
            check_kappa(self.kappa)
        except ValueError as e:
            raise C.ConfigError(f"kappa: {e}") from None
        if not (np.isfinite(self.tolerance) and 0 <= self.tolerance < 1):
            raise C.ConfigError(f"tolerance must be in [0, 1), got {self.tolerance!r}")
        C.check_seed(self.seed)
        C.check_seed(self.eval_seed, "eval_seed")
        if not self.tasks:
            raise C.ConfigError("tasks must name at least one viewpoint")
        if not isinstance(self.rivals, list):
            raise C.ConfigError(f"rivals must be a list of planners, got {self.rivals!r}")
        bad = [m for m in self.rivals if m not in RIVALS]
        if bad or len(set(self.rivals)) != len(self.rivals):
            raise C.ConfigError(f"rivals: unknown or repeated {bad or self.rivals}; known: {list(RIVALS)}")


# -- pieces ---------------------------------------------------------------------------------------
def path_hash(cells) -> str:
    """Short hash of a path's cells (the same path, the same hash)."""
    return hashlib.sha256(np.asarray(cells, dtype=np.int64).tobytes()).hexdigest()[:10]


def detours(grid, path: np.ndarray, connectivity: int, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Up to ``n`` distinct one-move detours of ``path``: one interior state s_i replaced by
    another free cell adjacent (``connectivity``) to both s_{i-1} and s_{i+1} and not on the
    path; the states drawn with ``rng``."""
    p = np.asarray(path, dtype=np.int64)
    on = {tuple(c) for c in p.tolist()}
    options = []
    for i in range(1, len(p) - 1):
        a = {tuple(c) for c in grid.neighbours(p[i - 1], connectivity)}
        b = {tuple(c) for c in grid.neighbours(p[i + 1], connectivity)}
        for c in sorted((a & b) - on):
            options.append((i, c))
    out = []
    for j in rng.permutation(len(options))[:n]:
        i, c = options[int(j)]
        q = p.copy()
        q[i] = c
        out.append(q)
    return out


def refine_seeds(seed: int, path_id: int, n: int, forbidden: set[int]) -> list[int]:
    """The ``n`` trial seeds of refine path ``path_id``: ``trial_seed(seed, path_id, k)`` for
    k = 0, 1, ..., skipping any seed in ``forbidden`` (the evaluation's)."""
    out, k = [], 0
    while len(out) < n:
        s = trial_seed(seed, path_id, k)
        if s not in forbidden:
            out.append(s)
        k += 1
    return out


def refit(fit_cfg, base: Trials, plans: dict[int, dict], extra: list[Trials], model_config: dict):
    """The model's fit (its settings and seed) on its own training trials (its collection's
    and its ``extra_train`` collections') plus ``extra`` (refine trials: training only);
    validation as fit_risk.py's. Returns the model."""
    from risk.decomposed_fit import fit_decomposed, path_set
    from training.fit_risk import extra_trials, fit_split

    fs = fit_split(fit_cfg, base, plans, extra_trials(fit_cfg, "fit_run"), Trials.concat(extra) if extra else None)
    fit = fit_decomposed(path_set(fs.train, fs.train_groups), path_set(fs.val, fs.val_groups), fit_cfg.feature_names,
                         fit_cfg.model.decomposed(fit_cfg.seed), config=model_config, progress=LOGGER.info)
    return fit.model


def _check_model(cfg: RefineConfig, model, model_file: Path):
    """The model's fit_risk run config, checked against ``cfg``: ValueError naming the key."""
    from risk.decomposed import DecomposedRisk
    from training.fit_risk import FitConfig

    if not isinstance(model, DecomposedRisk):
        raise C.ConfigError(f"fit_run: {model_file} is a {type(model).__name__}; refine.py refits a decomposed "
                            "model (fit_risk.py with model.interaction=pairs, the default)")
    run = model.config.get("run")
    if not isinstance(run, dict) or not isinstance(run.get("collect"), dict):
        raise C.ConfigError(f"fit_run: {model_file} holds no fit_risk.py run config, so its trials are unknown")
    fit_cfg = C.load(FitConfig, None, run)
    if resolve(fit_cfg.collect.scene) != resolve(cfg.scene):
        raise C.ConfigError(f"scene: the model in {model_file} was fitted in {fit_cfg.collect.scene}, "
                            f"the config says {cfg.scene}")
    theirs = None if fit_cfg.collect.physics is None else resolve(fit_cfg.collect.physics)
    mine = None if cfg.physics is None else resolve(cfg.physics)
    if theirs != mine:
        raise C.ConfigError(f"physics: the model in {model_file} was fitted under the simulator overlay "
                            f"{fit_cfg.collect.physics}, the config says {cfg.physics}")
    return fit_cfg


def _base_trials(fit_cfg, model, model_file: Path):
    """The model's own collection (:func:`training.fit_risk.model_trials`), checked to leave
    refine's path ids free."""
    from training.fit_risk import model_trials

    trials, plans = model_trials(fit_cfg, model, model_file, "fit_run")
    if len(trials) and int(trials.path_id.max()) >= PATH_ID_BASE:
        raise ValueError(f"collection {resolve(fit_cfg.collect.out)} has path ids >= {PATH_ID_BASE}, "
                         "which refine.py's paths use")
    return trials, plans


# -- the run --------------------------------------------------------------------------------------
def main(cfg: RefineConfig, out: str | Path | None = None, progress: bool = True) -> Path:
    """Run (or resume) the refinement; returns the output folder.

    Raises
    ------
    ValueError
        ConfigError (a bad setting, a model of another scene or simulator), a missing fit
        run or collection, FolderLockedError (another run holds the folder).
    """
    import envs
    from risk.learned import load_model

    model_file = resolve(cfg.fit_run) / "model.pt"
    if not model_file.is_file():
        raise ValueError(f"fit_run {cfg.fit_run!r} has no model.pt: run python training/fit_risk.py first")
    model = load_model(model_file)
    fit_cfg = _check_model(cfg, model, model_file)
    scene = envs.Scene(envs.load_config(resolve(cfg.scene),
                                        overlay=None if cfg.physics is None else resolve(cfg.physics)))
    for t in cfg.tasks:
        if t not in scene.viewpoint_cells:
            raise C.ConfigError(f"tasks: unknown viewpoint {t!r}; the scene has {sorted(scene.viewpoint_cells)}")
    base, plans = _base_trials(fit_cfg, model, model_file)
    with lock.hold(Path(out) if out is not None else resolve(f"runs/{cfg.name}")) as out_dir, \
            atomic.write_errors(out_dir):
        before = out_dir / "config.yaml"
        now = C.to_dict(cfg)
        if before.is_file() and (C.read_yaml(before) or {}) != now:
            raise C.ConfigError(f"{out_dir} holds a refine run of another config (config.yaml differs); "
                                "use another --out or remove it")
        (out_dir / FINISHED).unlink(missing_ok=True)
        atomic.write_text(before, yaml.safe_dump(now, sort_keys=False))
        return _refine(cfg, out_dir, scene, model, fit_cfg, base, plans, progress)


def _refine(cfg, out_dir: Path, scene, model, fit_cfg, base, plans, progress: bool) -> Path:
    from risk.learned import load_model

    t0 = time.perf_counter()
    ctx = scene.feature_context
    forbidden = {s for t in cfg.tasks for s in task_seeds(scene, t, cfg.eval_seed, cfg.eval_trials)}
    task_index = {t: i for i, t in enumerate(sorted(scene.viewpoint_cells))}
    extra: list[Trials] = []
    flown: dict[str, tuple[int, int, int]] = {}  # path hash -> (round, path id, trials) of its shard
    rows: list[dict] = []
    status, spent = "round cap reached", 0
    for r in range(1, cfg.rounds + 1):
        rd = out_dir / f"round_{r}"
        rd.mkdir(exist_ok=True)
        round_plan = _round_plan(cfg, r, scene, model, task_index, flown)
        pf = rd / "plan.json"
        if pf.is_file():
            old = json.loads(pf.read_text())
            if [(p["path_id"], p["hash"], p["shard_round"]) for p in old] != \
                    [(p["path_id"], p["hash"], p["shard_round"]) for p in round_plan]:
                raise ValueError(f"{pf}: the resumed round plans other paths than it recorded (another model or "
                                 "code); use another --out")
            round_plan = old  # as recorded, with the first run's planning times
        else:
            atomic.write_text(pf, json.dumps(round_plan))
        new = list({p["path_id"]: p for p in round_plan if p["shard_round"] == r}.values())  # a path once
        # 2. fly (one shard per new path, written when flown: resume flies only what is missing)
        todo = [p for p in new if not (rd / f"path_{p['path_id']}.npz").is_file()]
        if todo:
            jobs, meta = [], []
            for p in todo:
                for s in refine_seeds(cfg.seed, p["path_id"], p["trials"], forbidden):
                    jobs.append((p["cells"], s))
                    meta.append((p["path_id"], s))
            recs = fly_paths(resolve(cfg.scene), jobs, cfg.workers, desc=f"refine round {r}", progress=progress,
                             physics=None if cfg.physics is None else resolve(cfg.physics))
            for p in todo:
                idx = [i for i, (pid, _) in enumerate(meta) if pid == p["path_id"]]
                tr = Trials.from_records(list(range(len(idx))), [p["path_id"]] * len(idx), [meta[i][1] for i in idx],
                                         [recs[i] for i in idx])
                write_shard(rd / f"path_{p['path_id']}.npz", tr, {"round": r, "path_id": p["path_id"],
                                                                   "hash": p["hash"]})
        shards = {(p["shard_round"], p["path_id"]): _shard(out_dir, p) for p in round_plan}
        got = [shards[p["shard_round"], p["path_id"]] for p in round_plan]
        fresh = [shards[r, p["path_id"]] for p in new]
        for p in new:
            flown[p["hash"]] = (r, p["path_id"], p["trials"])
        spent += sum(len(t) for t in fresh)
        # 3. check the planned and the rivals' paths (each on the trials of its shard)
        ok = True
        for p, tr in zip(round_plan, got):
            pred = float(risk_of(model, ctx, p["cells"]))
            f = int((tr.fail >= 0).sum())
            lo, hi = (float(v) for v in wilson_interval(f, len(tr)))
            gap = ci_gap(pred, (lo, hi))
            row = {"round": r, "task": p["task"], "kind": p["kind"], "path_hash": p["hash"], "states": len(p["cells"]),
                   "predicted": pred, "observed": f / len(tr), "ci": [lo, hi], "trials": len(tr),
                   "flown_in_round": p["shard_round"], "inside_ci": gap == 0.0,
                   "within_tolerance": abs(gap) <= cfg.tolerance, "trials_spent": spent,
                   "plan_seconds": p["plan_seconds"]}
            rows.append(row)
            if p["kind"] != "detour":
                ok &= row["within_tolerance"]
        extra += fresh
        if ok or not fresh:
            status = (f"converged in round {r}: every planned and rival path within {cfg.tolerance} of its CI" if ok
                      else f"stopped in round {r}: no new path to fly, so a refit would change nothing")
            atomic.write_text(rd / "round.json", json.dumps([x for x in rows if x["round"] == r], indent=1))
            break
        # 4. refit on the training trials + every refine trial so far
        mf = rd / "model.pt"
        if mf.is_file():
            model = load_model(mf)
        else:
            LOGGER.info("round %d: refitting on the training trials + %d refine trials", r,
                        sum(len(t) for t in extra))
            mc = dict(model.config) | {"refine": {"round": r, "refine_trials": sum(len(t) for t in extra),
                                                  "fit_run": cfg.fit_run}}
            model = refit(fit_cfg, base, plans, extra, mc)
            model.save(mf)
        atomic.write_text(rd / "round.json", json.dumps([x for x in rows if x["round"] == r], indent=1))
    model.save(out_dir / "model.pt")
    atomic.write_text(out_dir / "rounds.json", json.dumps(rows, indent=1))
    atomic.write_text(out_dir / "rounds.md", markdown(rows))
    figure(out_dir / "rounds.png", rows)
    summary = {"status": status, "rounds": max(x["round"] for x in rows), "trials_spent": spent,
               "seconds": time.perf_counter() - t0, "fit_run": cfg.fit_run,
               "checked": [x for x in rows if x["kind"] != "detour"]}
    atomic.write_text(out_dir / FINISHED, json.dumps(summary, indent=2))  # last: marks the run finished
    return out_dir


def _round_plan(cfg: RefineConfig, r: int, scene, model, task_index: dict, flown: dict) -> list[dict]:
    """Round ``r``'s paths per task: the learned planner's (``planned``), its detours, the
    rivals' (``rival:<planner>``). A path flown before (``flown``: hash -> (round, path id,
    trials)), or earlier in this plan, with at least the trials its kind needs here keeps that
    shard (``shard_round``, ``path_id``) and is not flown again; one flown with fewer (a detour
    now planned) is flown anew with its own seeds, and checked on those."""
    from training.evaluate import plan_task

    ctx, conn, start = scene.feature_context, scene.cfg.grid.connectivity, scene.start_cell
    seen = dict(flown)
    out = []
    for task in cfg.tasks:
        goal = scene.viewpoint_cells[task]
        path, secs = plan_task("risk_aware_pessimistic" if cfg.kappa > 0 else "risk_aware_learned", scene, model,
                               start, goal, cfg.kappa)
        rng = np.random.default_rng([cfg.seed, r, task_index[task]])
        cands = [("planned", path, secs)] + [("detour", q, None) for q in detours(ctx.grid, path, conn, cfg.neighbours, rng)]
        for m in cfg.rivals:
            q, secs_m = plan_task(m, scene, None, start, goal)
            cands.append((f"rival:{m}", q, secs_m))
        for j, (kind, cells, secs_j) in enumerate(cands):
            h = path_hash(cells)
            need = cfg.detour_trials if kind == "detour" else cfg.trials
            if h not in seen or seen[h][2] < need:
                seen[h] = (r, PATH_ID_BASE + 10_000 * r + 100 * task_index[task] + j, need)
            shard_round, shard_pid, n = seen[h]
            out.append({"task": task, "kind": kind, "path_id": shard_pid, "cells": np.asarray(cells).tolist(),
                        "hash": h, "shard_round": shard_round, "trials": n, "plan_seconds": secs_j})
    return out


def _shard(out_dir: Path, p: dict) -> Trials:
    """The trials of round-plan entry ``p`` (from the round that flew its path), checked."""
    f = out_dir / f"round_{p['shard_round']}" / f"path_{p['path_id']}.npz"
    tr, meta = read_shard(f)
    if meta.get("hash") != p["hash"] or len(tr) != p["trials"]:
        raise ValueError(f"{f} is not this round's path or trial count; use another --out")
    return tr


def risk_of(model, ctx, cells) -> float:
    """The (mean) model's Eq. 3 risk of a path, as evaluate.py predicts it."""
    import risk

    return float(risk.path_risk(model.risk(model.rows(ctx, np.asarray(cells)))))


def markdown(rows: list[dict]) -> str:
    lines = ["| round | task | path | kind | states | predicted | observed [95% CI] (trials, round flown) | "
             "within 0.03 | trials spent |",
             "|---|---|---|---|---|---|---|---|---|"]
    for x in rows:
        lines.append(f"| {x['round']} | {x['task']} | {x['path_hash']} | {x['kind']} | {x['states']} | "
                     f"{x['predicted']:.3f} | {x['observed']:.3f} [{x['ci'][0]:.3f}, {x['ci'][1]:.3f}] "
                     f"({x['trials']}, {x['flown_in_round']}) | "
                     f"{'yes' if x['within_tolerance'] else 'no'} | {x['trials_spent']} |")
    return "\n".join(lines) + "\n"


def figure(path: Path, rows: list[dict]) -> None:
    """Per task: each checked path's (planned, rivals') predicted risk and observed failure
    rate (Wilson 95% CI) by round."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({x["task"] for x in rows})
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 4), squeeze=False)
    kinds = list(dict.fromkeys(x["kind"] for x in rows if x["kind"] != "detour"))
    for ax, task in zip(axes[0], tasks):
        for k, kind in enumerate(kinds):
            mine = [x for x in rows if x["task"] == task and x["kind"] == kind]
            if not mine:
                continue
            r = np.array([x["round"] for x in mine]) + 0.12 * (k - (len(kinds) - 1) / 2)
            o = np.array([x["observed"] for x in mine])
            ci = np.array([x["ci"] for x in mine])
            bar = ax.errorbar(r, o, yerr=[o - ci[:, 0], ci[:, 1] - o], fmt="o", capsize=3,
                              label=f"{kind}: observed (95% CI)")
            ax.plot(r, [x["predicted"] for x in mine], "s", mfc="none", color=bar[0].get_color(),
                    label=f"{kind}: predicted")
        rounds = sorted({x["round"] for x in rows})
        ax.set(xlabel="round", ylabel="failure probability of the path", ylim=(0, 1), title=task, xticks=rounds)
        ax.legend(fontsize=6)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


def parse(argv: list[str] | None = None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="YAML (default configs/refine.yaml)")
    ap.add_argument("--out", default=None)
    add_quiet(ap)
    ap.add_argument("overrides", nargs="*", help="key=value overrides, e.g. rounds=2")
    a = ap.parse_args(argv)
    path = Path(a.config) if a.config else resolve("configs/refine.yaml")
    cfg = C.load_section(RefineConfig, path, "refine", C.parse_overrides(a.overrides))
    return cfg, (Path(a.out) if a.out else None), " ".join(["python training/refine.py", *map(shlex.quote, a.overrides)])


if __name__ == "__main__":
    quiet = quiet_requested()
    setup(quiet)
    try:
        cfg, out, _ = parse()
        d = main(cfg, out, progress=not quiet)
    except (ValueError, ExecutorError) as e:
        sys.exit(f"error: {e}")
    print((d / "rounds.md").read_text())
    LOGGER.info("wrote %s", d)
