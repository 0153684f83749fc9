"""Tethered-UAV staircase simulator (paper Sec. V) and the Gymnasium env ``TetheredStair-v0``.

``import envs`` registers the env; ``gym.make("TetheredStair-v0")``. Trial API for data
collection: :class:`envs.trial.TrialRunner` / :func:`envs.trial.fly_path`.
Modules: config (typed YAML settings), scene (geometry -> pybullet bodies + grid),
controller (cascaded PID), uav, tether, disturbances, failure, sim (one flight), trial,
tethered_stair (the env), reference (reference paths to the viewpoints). ``envs`` imports ``risk`` only.
"""

import gymnasium

from .config import ConfigError, StairConfig, config_hash, load_config
from .failure import FAILURE_REASONS
from .reference import REFERENCE_PATHS, reference_paths
from .scene import Scene
from .trial import TrialRecord, TrialRunner, fly_path

__all__ = [
    "ConfigError",
    "StairConfig",
    "load_config",
    "config_hash",
    "Scene",
    "FAILURE_REASONS",
    "REFERENCE_PATHS",
    "reference_paths",
    "TrialRecord",
    "TrialRunner",
    "fly_path",
    "MAX_EPISODE_STEPS",
]

MAX_EPISODE_STEPS = 200

if "TetheredStair-v0" not in gymnasium.registry:
    gymnasium.register(
        id="TetheredStair-v0",
        entry_point="envs.tethered_stair:TetheredStairEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
