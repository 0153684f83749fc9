"""Trial API for data collection: fly a path of cells through physics, get a labelled record.

>>> from envs.trial import TrialRunner                       # doctest: +SKIP
>>> runner = TrialRunner()                                   # configs/staircase.yaml
>>> rec = runner.fly_path([(2, 8, 16), (3, 8, 16), (4, 8, 15)], seed=0)
>>> rec.success, rec.failed_state, rec.failure_reason, rec.features.shape

The record holds what DESIGN.md's trial contract asks for: the flown path (cells), the
per-state features ((n+1) x 6, computed by :func:`risk.path_features`, never here), the
outcome, the index of the state not finished (or None), the reason, the seed and the
config hash. Failures come from the simulated physics and disturbances only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import risk

from .config import StairConfig, config_hash, load_config
from .scene import Scene
from .sim import StairSim

__all__ = ["TrialRecord", "TrialRunner", "fly_path"]


@dataclass
class TrialRecord:
    path: np.ndarray
    """(n+1, 3) int array: the commanded states s_0..s_n (cells)."""
    features: np.ndarray
    """(n+1, 6) features of every state (columns risk.FEATURE_NAMES)."""
    success: bool
    """True when every state was finished."""
    failed_state: int | None
    """Index i of the state not finished (0 = the hover at s_0), None on success."""
    failure_reason: str | None
    """One of envs.failure.FAILURE_REASONS, None on success."""
    seed: int
    """Seed of the trial's disturbances."""
    config_hash: str
    """envs.config.config_hash of the scene/simulator config."""
    sim_time: float = 0.0
    """Simulated flight time [s]."""
    physics_steps: int = 0
    """pybullet steps taken."""
    final_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """UAV position [m] at the end."""

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("path", "features", "final_position"):
            d[k] = np.asarray(d[k]).tolist()
        return d


class TrialRunner:
    """Reusable simulator for many trials (one pybullet client).

    Parameters
    ----------
    cfg : StairConfig or str or Path, optional
        Config object or YAML path; default ``configs/staircase.yaml``.
    """

    def __init__(self, cfg: StairConfig | str | Path | None = None):
        self.cfg = cfg if isinstance(cfg, StairConfig) else load_config(cfg)
        self.scene = Scene(self.cfg)
        self.sim = StairSim(self.cfg, self.scene)
        self.hash = config_hash(self.cfg)

    @property
    def grid(self) -> risk.OccupancyGrid:
        return self.scene.grid

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> TrialRunner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def fly_path(self, path, seed: int) -> TrialRecord:
        """Fly ``path`` (sequence of adjacent free cells) with disturbances seeded by ``seed``.

        Raises
        ------
        ValueError
            If a state is occupied / outside the grid or two consecutive states are not
            lattice neighbours under the configured connectivity (the message names the state).
        """
        grid = self.scene.grid
        p = grid.check_path(path, r_c=grid.default_rc())
        moves = np.diff(p, axis=0)
        allowed = {tuple(m) for m in self.scene.moves.tolist()}
        for i, m in enumerate(moves, start=1):
            if tuple(m.tolist()) not in allowed:
                raise ValueError(
                    f"states {i - 1} and {i} are not neighbours under connectivity {self.cfg.grid.connectivity}"
                )
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {seed!r}")
        feats = risk.path_features(self.scene.feature_context, p)
        rng = np.random.default_rng(int(seed))
        reason = self.sim.reset(p[0], rng)
        failed = 0 if reason is not None else None
        if reason is None:
            for i in range(1, len(p)):
                res = self.sim.fly_to(p[i], final=i == len(p) - 1)
                if res.reason is not None:
                    reason, failed = res.reason, i
                    break
        return TrialRecord(
            path=p, features=feats, success=reason is None, failed_state=failed, failure_reason=reason,
            seed=int(seed), config_hash=self.hash, sim_time=float(self.sim.time),
            physics_steps=int(self.sim.physics_steps), final_position=self.sim.state.pos.copy(),
        )


def fly_path(path, seed: int, cfg: StairConfig | str | Path | None = None) -> TrialRecord:
    """One-off :meth:`TrialRunner.fly_path` (builds and closes a simulator)."""
    with TrialRunner(cfg) as runner:
        return runner.fly_path(path, seed)
