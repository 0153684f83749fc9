"""RL baseline: ``python training/train_rl.py`` (stable-baselines3 PPO, or DQN via --algo).

Trains a model-free agent on ``TetheredStair-v0`` for the same tasks as the planners
(start -> each viewpoint; optionally random goals). The env's reward is 1 at the goal and
0 otherwise, so the agent maximises the success probability the planner's 1 - risk(P)
estimates: the comparison is fair. Vectorised envs (SubprocVecEnv), seeded; checkpoints
and the final model go to ``runs/<name>/`` (or ``--out DIR``) with the resolved config,
SB3's own logs in ``logs/`` (``progress.csv``, ``progress.json``; TensorBoard event files
too when tensorboard is installed), a progress bar, and the learning curve
(true success rate and progress towards the goal of the training episodes) in
``learning_curve.json`` and ``learning_curve.png``.
Training uses progress shaping annealed to zero (:class:`GoalShaping`).
``train.json`` is written last: a folder without it is unfinished (an earlier run's is removed
before anything else is written). The output folder is held (:mod:`training.lock`) for the
whole run: a second run on it fails at once, naming the first.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml
from tqdm import tqdm

from training import atomic, lock
from training import config as C
from training.collect_trials import resolve
from training.log import LOGGER, add_quiet, quiet_requested, setup
from training.workers import die_with_parent

__all__ = ["RLConfig", "TaskWrapper", "GoalShaping", "geodesic_distance", "shaping_coef", "make_env", "make_venv",
           "checkpoints", "latest_checkpoint", "main"]

ALGOS = ("ppo", "dqn")
DQN_TRAIN_FREQ = 4
"""DQN: env steps per env between gradient updates (SB3's default, passed explicitly)."""
FINISHED = "train.json"
"""The file the job writes last: a run folder without it is unfinished."""
MAX_TIMESTEPS, MAX_ENVS, MAX_STEPS, MAX_ROLLOUT, MAX_LR = 10**9, 256, 100_000, 2**22, 1.0
"""Upper bounds of the RL settings (configs/rl.yaml: 100,000 steps, 2 envs, 256 steps per env,
batches of 128, 40 steps per episode, rate 3e-4): ``MAX_ROLLOUT`` bounds PPO's rollout buffer
(``n_steps * n_envs`` observations) and the batch size, ``MAX_STEPS`` the episode length and
``n_steps``, ``MAX_ENVS`` the env processes, ``MAX_TIMESTEPS`` the run and the checkpoint spacing."""


@dataclass
class RLConfig:
    """Settings of one RL training run."""

    name: str = "rl"
    """Run name: outputs go to runs/<name>/ unless --out is given."""
    algo: str = "ppo"
    """"ppo" or "dqn"."""
    scene: str = "configs/staircase.yaml"
    """Simulator config."""
    tasks: list[str] = field(default_factory=lambda: ["green", "red"])
    """Goals drawn per episode: viewpoint names, or "random" for a random free cell."""
    total_timesteps: int = 100_000
    """Environment steps (lattice moves) to train for."""
    n_envs: int = 2
    """Parallel environments (SubprocVecEnv when > 1)."""
    seed: int = 0
    """Seeds the envs, the task draws and the agent."""
    max_episode_steps: int = 40
    """Time limit per episode for training (truncation, not failure)."""
    learning_rate: float = 3e-4
    """Optimiser step size."""
    gamma: float = 0.99
    """Discount."""
    n_steps: int = 256
    """PPO: steps per env per update."""
    batch_size: int = 128
    """Minibatch size."""
    checkpoint_every: int = 5_000
    """Save a checkpoint every this many env steps (0 = none; at most one per step of the
    ``n_envs`` envs)."""
    shaping: float = 0.05
    """Progress shaping for training, reward per cell of free-space distance gained towards
    the goal (:class:`GoalShaping`); 0 = the env's sparse reward only."""
    shaping_until: float = 0.75
    """Share of ``total_timesteps`` over which the shaping decays linearly to 0; the rest
    of the run trains on the env's own reward (the success probability)."""
    ent_coef: float = 0.01
    """PPO entropy bonus (keeps exploring the 26 moves); unused by DQN."""

    def validate(self) -> None:
        """Raise ConfigError, naming the key, for a value SB3 would reject, crash on or
        misuse (``checkpoint_every < 0`` would save a checkpoint at every step)."""
        if not self.name.strip():
            raise C.ConfigError("name must not be empty")
        if self.algo not in ALGOS:
            raise C.ConfigError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        for k in ("total_timesteps", "n_envs", "max_episode_steps", "n_steps"):
            if getattr(self, k) < 1:
                raise C.ConfigError(f"{k} must be >= 1, got {getattr(self, k)}")
        if self.batch_size < 2:  # SB3 PPO: advantage normalisation of one sample is NaN
            raise C.ConfigError(f"batch_size must be > 1, got {self.batch_size}")
        if self.algo == "ppo" and self.n_steps * self.n_envs < 2:
            raise C.ConfigError(f"n_steps * n_envs must be > 1 for PPO, got n_steps={self.n_steps} "
                                f"and n_envs={self.n_envs}")
        for k, hi in (("total_timesteps", MAX_TIMESTEPS), ("n_envs", MAX_ENVS), ("max_episode_steps", MAX_STEPS),
                      ("n_steps", MAX_STEPS), ("batch_size", MAX_ROLLOUT), ("checkpoint_every", MAX_TIMESTEPS)):
            C.check_at_most(getattr(self, k), hi, k)
        C.check_at_most(self.n_steps * self.n_envs, MAX_ROLLOUT, "n_steps * n_envs (PPO's rollout buffer)")
        if not self.learning_rate > 0:
            raise C.ConfigError(f"learning_rate must be > 0, got {self.learning_rate}")
        if self.learning_rate > MAX_LR:
            raise C.ConfigError(f"learning_rate must be at most {MAX_LR}, got {C.short_repr(self.learning_rate)}")
        if not 0 < self.gamma <= 1:
            raise C.ConfigError(f"gamma must be in (0, 1], got {self.gamma}")
        if self.checkpoint_every < 0:
            raise C.ConfigError(f"checkpoint_every must be >= 0 (0 = no checkpoints), got {self.checkpoint_every}")
        if not 0 <= self.seed <= 2**32 - 1 - self.n_envs:  # numpy seeds; env i gets seed + i
            raise C.ConfigError(f"seed must be in [0, 2**32 - 1 - n_envs], got {self.seed}")
        if not self.tasks:
            raise C.ConfigError("tasks must name at least one goal")
        if self.shaping < 0:
            raise C.ConfigError(f"shaping must be >= 0, got {self.shaping}")
        if not 0 < self.shaping_until <= 1:
            raise C.ConfigError(f"shaping_until must be in (0, 1], got {self.shaping_until}")
        if self.ent_coef < 0:
            raise C.ConfigError(f"ent_coef must be >= 0, got {self.ent_coef}")


class TaskWrapper(gym.Wrapper):
    """Draws the episode's goal from ``goals`` (cells) with the env's own RNG, unless the
    caller passes ``options={"goal": ...}``."""

    def __init__(self, env: gym.Env, goals: list[tuple[int, ...]]):
        super().__init__(env)
        if not goals:
            raise ValueError("TaskWrapper needs at least one goal")
        self.goals = [tuple(g) for g in goals]

    def reset(self, *, seed=None, options=None):
        options = dict(options or {})
        if "goal" not in options:
            # Seed first so that the draw itself is reproducible.
            if seed is not None:
                self.env.reset(seed=seed)
                seed = None
            options["goal"] = self.goals[int(self.env.unwrapped.np_random.integers(len(self.goals)))]
        return self.env.reset(seed=seed, options=options)


def geodesic_distance(grid, goal, connectivity: int) -> np.ndarray:
    """Shortest lattice distance [cells] from every cell to ``goal`` through viable cells
    (moves of the given connectivity, each as long as it is); inf where unreachable."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    import risk

    viable = grid.viable
    index = -np.ones(viable.shape, dtype=np.int64)
    cells = np.argwhere(viable)
    index[tuple(cells.T)] = np.arange(len(cells))
    rows, cols, w = [], [], []
    for m in risk.neighbour_moves(grid.ndim, connectivity):
        nb = cells + m
        ok = np.all((nb >= 0) & (nb < viable.shape), axis=1)
        j = np.full(len(cells), -1)
        j[ok] = index[tuple(nb[ok].T)]
        keep = j >= 0
        rows.append(np.flatnonzero(keep))
        cols.append(j[keep])
        w.append(np.full(keep.sum(), float(np.linalg.norm(m))))
    n = len(cells)
    graph = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    g = index[tuple(goal)]
    if g < 0:
        raise ValueError(f"goal {tuple(goal)} is not a free cell")
    d = dijkstra(graph, indices=int(g))
    out = np.full(viable.shape, np.inf)
    out[tuple(cells.T)] = d
    return out


class GoalShaping(gym.Wrapper):
    """Progress shaping of the sparse goal reward, annealed to nothing during training.

    Adds ``gamma * phi(s') - phi(s)`` with ``phi(s) = -coef * D(cell(s))``, ``D`` the
    shortest lattice distance to the goal through free cells (:func:`geodesic_distance`;
    around the railings, not through them). ``phi`` is 0 at the goal (D = 0) and is *not*
    zeroed when a flight fails, so the shaped return of an episode is its true return plus
    ``gamma^T phi(s_T) - phi(s_0)``: a flight that failed closer to the goal scores higher.

    Why not the policy-invariant form (Ng et al. 1999, ``phi = 0`` at every termination):
    there, every episode that misses the goal has the same shaped return, ``-phi(s_0)``,
    so until the agent finds the goal by chance it gets no signal at all (the value
    function absorbs the potential, advantages vanish). That is what the 40k-step agent
    of the first evaluation showed. Progress shaping does bias the optimum towards
    progress over safety, so ``coef`` is annealed to 0 by the trainer
    (:attr:`RLConfig.shaping_until`; :meth:`set_coef`) and the end of training, and all
    evaluation, use the env's own reward: 1 at the goal.
    """

    def __init__(self, env: gym.Env, coef: float, gamma: float):
        super().__init__(env)
        self.coef, self.gamma = float(coef), float(gamma)
        self._dist = 0.0
        self._start = self._closest = np.inf  # progress 0 until the first reset
        self._fields: dict[tuple[int, ...], np.ndarray] = {}

    def set_coef(self, coef: float) -> None:
        """Change the shaping weight (takes effect from the next step)."""
        if coef < 0:
            raise ValueError(f"shaping coefficient must be >= 0, got {coef}")
        self.coef = float(coef)

    def distance(self, cell) -> float:
        """Free-space lattice distance [cells] from ``cell`` to the episode's goal; cells off
        the free lattice (in or past an obstacle) rank behind every free one."""
        u = self.env.unwrapped
        goal = tuple(u.goal)
        if goal not in self._fields:
            d = geodesic_distance(u.grid, goal, u.cfg.grid.connectivity)
            d[~np.isfinite(d)] = np.nanmax(np.where(np.isfinite(d), d, np.nan)) + 1.0
            self._fields[goal] = d
        d = self._fields[goal]
        c = tuple(int(v) for v in cell)
        inside = all(0 <= v < n for v, n in zip(c, d.shape))
        return float(d[c] if inside else d.max())

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._dist = self.distance(info["cell"])
        self._start, self._closest = self._dist, self._dist
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        dist = self.distance(info["cell"])
        # gamma * phi(s') - phi(s) with phi = -coef * D
        shaped = float(reward) + self.coef * (self._dist - self.gamma * dist)
        self._dist = dist
        if info.get("failure_reason") is None:  # a state that was finished
            self._closest = min(self._closest, dist)
        if "episode" in info:  # Monitor's end-of-episode record: add how far the agent got
            info["episode"]["progress"] = self.progress
        return obs, shaped, terminated, truncated, info

    @property
    def progress(self) -> float:
        """Share of the start's distance to the goal covered by the closest finished state
        of the episode so far: 0 = never got closer, 1 = reached the goal."""
        return 1.0 if self._start <= 0 else max(0.0, 1.0 - self._closest / self._start)


def task_goals(scene, tasks: list[str], rng: np.random.Generator, n_random: int = 20) -> list[tuple[int, ...]]:
    """Goal cells of the task names (viewpoints by name; "random": free cells other than the
    start, where an episode cannot begin: the env refuses a start at its goal)."""
    goals = []
    for t in tasks:
        if t == "random":
            free = [c for c in np.argwhere(scene.grid.viable) if tuple(int(v) for v in c) != tuple(scene.start_cell)]
            goals += [tuple(int(v) for v in free[i]) for i in rng.choice(len(free), n_random, replace=False)]
        elif t in scene.viewpoint_cells:
            goals.append(tuple(scene.viewpoint_cells[t]))
        else:
            raise C.ConfigError(f"tasks: unknown task {t!r}; use {sorted(scene.viewpoint_cells)} or 'random'")
    return goals


def make_env(scene_path: str, goals: list, max_steps: int, rank: int, seed: int, shaping: float = 0.0,
             gamma: float = 0.99):
    """Env factory for SB3 vec envs (picklable: module-level)."""

    def _init():
        if multiprocessing.parent_process() is not None:  # a SubprocVecEnv worker, not DummyVecEnv
            die_with_parent()
        from stable_baselines3.common.monitor import Monitor

        import envs  # noqa: F401 - registers TetheredStair-v0

        env = gym.make("TetheredStair-v0", config=scene_path, max_episode_steps=max_steps)
        env = TaskWrapper(env, goals)
        # Monitor inside the shaping: episode returns in the logs are the true success rate.
        # The shaping wrapper is always on (coef 0 = the env's reward) as it also reports
        # the episode's progress towards the goal.
        env = GoalShaping(Monitor(env), shaping, gamma)
        env.reset(seed=seed + rank)
        env.action_space.seed(seed + rank)
        return env

    return _init


def make_venv(cfg: RLConfig, scene_path: str, goals: list):
    """The training envs of ``cfg``, seeded: a SubprocVecEnv of ``n_envs`` spawned workers
    (each exits when this process dies: :func:`make_env`), or a DummyVecEnv for one env."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [make_env(scene_path, goals, cfg.max_episode_steps, i, cfg.seed, cfg.shaping, cfg.gamma)
           for i in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if cfg.n_envs > 1 else DummyVecEnv(fns)
    venv.seed(cfg.seed)
    return venv


class _Progress:
    """tqdm progress bar as an SB3 callback (SB3's own bar needs `rich`)."""

    def __new__(cls, total: int, initial: int = 0, disable: bool = False):
        from stable_baselines3.common.callbacks import BaseCallback

        class P(BaseCallback):
            def _on_training_start(self) -> None:
                self.bar = tqdm(total=total, initial=initial, desc="env steps", unit="step", disable=disable)

            def _on_step(self) -> bool:
                self.bar.update(self.training_env.num_envs)
                return True

            def _on_training_end(self) -> None:
                self.bar.close()

        return P()


def steps_to_run(cfg: RLConfig, remaining: int) -> int:
    """Env steps SB3 takes to learn ``remaining`` more: it collects whole rollouts, PPO's of
    ``n_steps`` per env and DQN's of its ``train_freq`` (4) per env, so it stops at the first
    whole rollout at or past the target (100,352 for PPO's 100,000 at 256 x 2)."""
    chunk = cfg.n_envs * (cfg.n_steps if cfg.algo == "ppo" else DQN_TRAIN_FREQ)
    return -(-max(0, remaining) // chunk) * chunk


def shaping_coef(cfg: RLConfig, steps: int) -> float:
    """Shaping weight after ``steps`` env steps: ``cfg.shaping`` decaying linearly to 0 at
    ``cfg.shaping_until * cfg.total_timesteps``. A function of the step count and the
    config only, so a resumed run of the same config continues the same schedule (a run
    resumed with a larger ``total_timesteps`` stretches it)."""
    end = cfg.shaping_until * cfg.total_timesteps
    return float(cfg.shaping * max(0.0, 1.0 - steps / end))


class _Anneal:
    """SB3 callback: sets every env's shaping weight at the start of each rollout."""

    def __new__(cls, cfg: RLConfig):
        from stable_baselines3.common.callbacks import BaseCallback

        class A(BaseCallback):
            def _on_rollout_start(self) -> None:
                self.training_env.env_method("set_coef", shaping_coef(cfg, self.num_timesteps))

            def _on_step(self) -> bool:
                return True

        return A()


class _Curve:
    """SB3 callback: after each rollout, the env steps so far, the true success rate and the
    mean progress towards the goal (:attr:`GoalShaping.progress`) of the last (up to 100)
    finished training episodes (Monitor sits inside the shaping)."""

    def __new__(cls, points: list, path: Path):
        from stable_baselines3.common.callbacks import BaseCallback

        class L(BaseCallback):
            def _on_rollout_end(self) -> None:
                buf = self.model.ep_info_buffer
                if buf:
                    points.append((int(self.num_timesteps), float(np.mean([e["r"] for e in buf])),
                                   float(np.mean([e["progress"] for e in buf]))))
                    self.logger.record("rollout/success_rate", points[-1][1])  # the true (unshaped) rate
                    self.logger.record("rollout/progress", points[-1][2])
                    atomic.write_text(path, json.dumps(points))  # as it grows: an interrupt keeps it

            def _on_step(self) -> bool:
                return True

        return L()


def sb3_logger(folder: Path):
    """SB3's own logger writing ``progress.csv`` and ``progress.json`` into ``folder`` (and
    TensorBoard event files when tensorboard is installed: ``pip install -e ".[tensorboard]"``)."""
    import importlib.util

    from stable_baselines3.common.logger import configure

    formats = ["csv", "json"] + (["tensorboard"] if importlib.util.find_spec("tensorboard") else [])
    return configure(str(folder), formats)


def checkpoints(folder: Path, algo: str) -> list[tuple[Path, int]]:
    """The ``<algo>_<steps>_steps.zip`` files in ``folder`` with their step counts, newest first."""
    found = []
    for f in Path(folder).glob(f"{algo}_*_steps.zip"):
        try:
            found.append((f, int(f.stem.split("_")[-2])))
        except ValueError:
            continue
    return sorted(found, key=lambda c: c[1], reverse=True)


def latest_checkpoint(folder: Path, algo: str) -> tuple[Path, int] | None:
    """Newest ``<algo>_<steps>_steps.zip`` in ``folder`` and its step count (None if none)."""
    found = checkpoints(folder, algo)
    return found[0] if found else None


def load_checkpoint(cls, found: list[tuple[Path, int]], venv):
    """The newest of ``found`` (newest first) that loads, as a model of ``cls`` on ``venv``.

    A checkpoint that does not load (truncated by a crash mid-save, corrupted) is named in a
    warning on stderr and the next older one is tried. Raises ConfigError listing them all
    when none loads.
    """
    bad = []
    for f, _ in found:
        try:
            return cls.load(f, env=venv, device="cpu")
        except Exception as e:  # noqa: BLE001 - SB3/torch/zip raise many kinds for a broken file
            why = (str(e).strip().splitlines() or [""])[0] or type(e).__name__
            bad.append(f"{f.name} ({why})")
            LOGGER.warning("warning: --resume: cannot load checkpoint %s (%s); trying an older one", f, why)
    folder = found[0][0].parent if found else "?"
    raise C.ConfigError(f"--resume: no checkpoint in {folder} loads: {'; '.join(bad)}; "
                        "delete the broken ones to resume from an older one, or start afresh without --resume")


def main(cfg: RLConfig, out: str | Path | None = None, resume: bool = False, progress: bool = True) -> Path:
    """Train and save; returns the output folder (model.zip, config.yaml, train.json).

    With ``resume``, training continues from the newest checkpoint in the folder that loads
    (same config; a broken newer one, e.g. cut short by a crash mid-save, is named on stderr
    and skipped), so an interrupted run loses at most ``checkpoint_every`` steps.

    Raises
    ------
    ValueError
        ConfigError for a bad setting or a resume that cannot continue, OutDirError
        (``cannot write --out X: why``, ``cannot write FILE: No space left on device``) for
        an output folder or file that cannot be written, FolderLockedError when another job
        holds the folder (nothing is written then).
    """
    cfg.validate()  # also a config built without C.load
    with lock.hold(Path(out) if out is not None else resolve(f"runs/{cfg.name}")) as out_dir, \
            atomic.write_errors(out_dir):
        return _train(cfg, out_dir, resume, progress)


def earlier_seconds(out_dir: Path, done: int) -> float:
    """Training time [s] of the steps before ``done`` in earlier parts of a resumed run, from
    SB3's own ``progress.csv`` of each part (``logs/``, ``logs_resumed_at_N/``): per part, its
    ``time/time_elapsed`` at its last row at or before the step where the next part resumed
    (steps it ran past that checkpoint were redone and are not counted). SB3's clock is wall
    time, so a part that was paused counts its pause."""
    import csv

    parts = [(0, out_dir / "logs")]
    for d in out_dir.glob("logs_resumed_at_*"):
        try:
            parts.append((int(d.name.rsplit("_", 1)[1]), d))
        except ValueError:
            continue
    parts = sorted(p for p in parts if p[0] < done)
    total = 0.0
    for i, (start, folder) in enumerate(parts):
        end = parts[i + 1][0] if i + 1 < len(parts) else done
        best = 0.0
        f = folder / "progress.csv"
        if f.is_file():
            with f.open(newline="") as fh:
                for row in csv.DictReader(fh):
                    try:
                        steps, sec = int(float(row["time/total_timesteps"])), float(row["time/time_elapsed"])
                    except (KeyError, ValueError):
                        continue
                    if steps <= end:
                        best = max(best, sec)
        total += best
    return total


def _train(cfg: RLConfig, out_dir: Path, resume: bool, progress: bool) -> Path:
    """:func:`main` in a held ``out_dir``; :data:`FINISHED` last."""
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.utils import set_random_seed

    import envs

    found = checkpoints(out_dir / "checkpoints", cfg.algo) if resume else []
    if found and (out_dir / "config.yaml").exists():
        # Training for longer is a resume; anything else changed is another run.
        before = C.read_yaml(out_dir / "config.yaml") or {}
        if not isinstance(before, dict):
            raise C.ConfigError(f"--resume: {out_dir / 'config.yaml'} is not a config mapping; use another --out")
        now = C.to_dict(cfg)
        changed = sorted(k for k in set(before) | set(now) if k != "total_timesteps" and before.get(k) != now.get(k))
        if changed:
            raise C.ConfigError(f"--resume: {out_dir / 'config.yaml'} differs in {changed}; use another --out")
    (out_dir / FINISHED).unlink(missing_ok=True)  # an earlier run's finish mark: unfinished until ours
    atomic.write_text(out_dir / "config.yaml", yaml.safe_dump(C.to_dict(cfg), sort_keys=False))
    scene_path = str(resolve(cfg.scene))
    scene = envs.Scene(envs.load_config(scene_path))
    goals = task_goals(scene, cfg.tasks, np.random.default_rng(cfg.seed))
    set_random_seed(cfg.seed)
    venv = make_venv(cfg, scene_path, goals)
    try:
        common = dict(learning_rate=cfg.learning_rate, gamma=cfg.gamma, seed=cfg.seed, verbose=0, device="cpu")
        done = 0
        if found:  # the newest checkpoint that loads; broken newer ones are named and skipped
            model = load_checkpoint(PPO if cfg.algo == "ppo" else DQN, found, venv)
            done = model.num_timesteps
        elif cfg.algo == "ppo":
            model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, ent_coef=cfg.ent_coef,
                        **common)
        else:
            model = DQN("MlpPolicy", venv, batch_size=cfg.batch_size, train_freq=DQN_TRAIN_FREQ,
                        learning_starts=min(1000, cfg.total_timesteps // 4),
                        **common)
        # A resumed run logs beside the first part's logs, never over them.
        model.set_logger(sb3_logger(out_dir / ("logs" if not done else f"logs_resumed_at_{done}")))
        curve: list[tuple] = []  # (env steps, success rate, progress)
        curve_file = out_dir / "learning_curve.json"
        if found and curve_file.is_file():  # a resumed run keeps the curve of its earlier part
            curve += [tuple(p) for p in json.loads(curve_file.read_text()) if p[0] <= done]
        callbacks = [_Progress(done + steps_to_run(cfg, cfg.total_timesteps - done), done, disable=not progress),
                     _Curve(curve, curve_file)]
        if cfg.shaping > 0:
            callbacks.append(_Anneal(cfg))
        if cfg.checkpoint_every:
            callbacks.append(CheckpointCallback(max(1, cfg.checkpoint_every // cfg.n_envs),
                                                str(out_dir / "checkpoints"), name_prefix=cfg.algo))
        t0 = time.perf_counter()
        model.learn(max(0, cfg.total_timesteps - done), callback=CallbackList(callbacks), reset_num_timesteps=not found)
    finally:
        venv.close()
    seconds = time.perf_counter() - t0
    with atomic.replacing(out_dir / "model.zip") as tmp:  # .model.tmp.zip, renamed when saved
        model.save(tmp)
    earlier = earlier_seconds(out_dir, done) if done else 0.0
    info = {"algo": cfg.algo, "total_timesteps": cfg.total_timesteps, "env_steps": int(model.num_timesteps),
            "train_seconds": earlier + seconds,
            "train_seconds_this_part": seconds,
            "resumed_from_steps": done,
            "goals": [list(g) for g in goals]}
    if curve:
        from training import figures

        steps = np.linspace(0, cfg.total_timesteps, 200)
        figures.learning_curve(out_dir / "learning_curve.png", curve, cfg,
                               schedule=[(s, shaping_coef(cfg, s)) for s in steps])
    atomic.write_text(out_dir / FINISHED, json.dumps(info, indent=2))  # last: marks the run finished
    return out_dir


def parse(argv: list[str] | None = None) -> tuple[RLConfig, Path | None, bool]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="YAML (default configs/rl.yaml); an 'rl:' section is used if present")
    ap.add_argument("--algo", choices=ALGOS, default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in the output folder")
    add_quiet(ap)
    ap.add_argument("overrides", nargs="*", help="key=value overrides")
    a = ap.parse_args(argv)
    over = C.parse_overrides(a.overrides)
    if a.algo:
        over["algo"] = a.algo
    path = Path(a.config) if a.config else resolve("configs/rl.yaml")
    return C.load_section(RLConfig, path, "rl", over), (Path(a.out) if a.out else None), a.resume


if __name__ == "__main__":
    quiet = quiet_requested()
    setup(quiet)
    try:
        cfg, out, resume = parse()
        print(main(cfg, out, resume=resume, progress=not quiet))
    except ValueError as e:
        sys.exit(f"error: {e}")
