"""Gymnasium env ``TetheredStair-v0``: a tethered UAV flying lattice moves in a stairwell."""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium import spaces

import risk

from .config import StairConfig, config_hash, load_config
from .scene import Scene
from .sim import RAY_DIRECTIONS, RAY_RANGE, StairSim

__all__ = ["TetheredStairEnv", "OBS_LAYOUT"]

_MAX_SPEED = 5.0
OBS_LAYOUT: tuple[tuple[str, int], ...] = (
    ("position", 3),
    ("velocity", 3),
    ("previous_move", 3),
    ("goal_offset", 3),
    ("tether_length", 1),
    ("tether_contacts", 1),
    ("tilt", 1),
    ("ranges", len(RAY_DIRECTIONS)),
)
"""Observation blocks in order (name, size)."""


class TetheredStairEnv(gym.Env):
    """
    ## Description

    A tethered quadrotor (the aerial visual assistant of a marsupial robot team, paper
    Sec. V) flies from its start above the ground robot on level 2 of a confined stairwell
    to a goal cell, e.g. one of the two good viewpoints: ``red`` between the railings,
    ``green`` in the open middle. Each action is one lattice move of the planning
    tessellation (``risk.OccupancyGrid`` built from the same geometry), flown through
    pybullet physics at 240 Hz by a cascaded PID controller, with the tether chain,
    confined-flow turbulence, turn transients, localisation noise and tether snags acting.
    Frames: world, z up. Units: m, s, rad.

    ## Action Space

    ``Discrete(C)``: index into ``risk.neighbour_moves(3, connectivity)`` (C = 26 by
    default), the move from the current state to a neighbour cell. Moves into occupied
    cells or out of the grid are flown too; physics decides how they end.

    ## Observation Space

    ``Box(float32, shape=(29,))``; the UAV sees its estimated (noisy) position.

    | Index  | Observation                         | Min        | Max         | Unit  |
    |--------|-------------------------------------|------------|-------------|-------|
    | 0-2    | estimated position x, y, z          | grid lo-1  | grid hi+1   | m     |
    | 3-5    | estimated velocity                  | -5         | 5           | m/s   |
    | 6-8    | previous move (cells, 0 at start)   | -1         | 1           | cell  |
    | 9-11   | goal centre - estimated position    | -extent-1  | extent+1    | m     |
    | 12     | paid-out tether length              | 0          | max length  | m     |
    | 13     | tether links touching obstacles     | 0          | max links   | count |
    | 14     | tilt                                | 0          | pi          | rad   |
    | 15-28  | range rays (+-x, +-y, +-z, 8 diag.) | 0          | 2           | m     |

    Values are clipped into the bounds (they hold at the moment of failure too).

    ## Rewards

    1.0 on reaching the goal cell, else 0: the expected return is the success
    probability, 1 - risk(P) (Eq. 3). ``info["cost"]`` is 1.0 on failure (Safety-Gymnasium).

    ## Starting State

    Hovering at ``options["start"]`` (default: ``scene.start`` of the config) after the
    tether is laid straight from the anchor; the hover itself can fail (state 0). The
    episode's goal is ``options["goal"]`` (default: ``scene.goal``). ``options`` is None
    or a dict with only these keys; each cell is ``grid.ndim`` integer indices (ints,
    numpy integers or integral floats; bools are refused) of a free cell in the grid.
    A start equal to the goal is refused (ValueError at ``reset``): ``reset`` cannot
    return ``terminated``, and an episode over before its first action is a setup mistake.

    ## Episode End

    ``terminated``: goal reached, or a failure, one of ``envs.FAILURE_REASONS``
    (``collision_wall``, ``collision_railing``, ``near_collision``, ``loss_of_control``,
    ``oscillation`` when that detector is on, ``tether_contact``, ``stuck``).
    ``truncated``: only the registered time limit (``max_episode_steps``).
    The goal is only reached by a step (the start is never the goal, see Starting State).

    ## Arguments

    ``gym.make("TetheredStair-v0", config=None, render_mode=None)``: ``config`` is a
    :class:`envs.config.StairConfig` or a YAML path (default ``configs/staircase.yaml``);
    ``render_mode`` ``"rgb_array"`` (TinyRenderer, headless) or ``"human"`` (p.GUI).

    ``info``: ``state_index`` (number of states finished so far), ``cell``,
    ``failure_reason`` (None or a reason), ``tether_length`` [m] (paid out),
    ``tether_contacts`` (links touching), ``features`` (the six risk features of the
    current state from ``risk.FeatureTracker``; NaN once the path left the viable cells),
    ``cost``.

    ## Version History

    * v0: each step is one leg of a continuous trajectory: the step ends when the UAV
      passes within ``sim.acceptance_radius`` of the cell, still moving (its velocity is in
      the observation); only a step into the goal cell is held until settled
      (``docs/simulator.md``). Before issue 17 every step ended at rest and a wake pulse
      computed from the turn angle and the move length was injected; that simulator is gone.
      Since issue 27 a failure is an event (a contact, a near-collision abort, a tilt past the
      limit, a state not reached in time; no detector reads the setpoint), the setpoint's
      acceleration is bounded, and the vehicle meets its own wake (``envs/wake.py``).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(self, config: StairConfig | str | Path | None = None, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if not (config is None or isinstance(config, (StairConfig, str, Path))):
            raise ValueError(f"config must be a StairConfig, a YAML path or None, got {type(config).__name__} {config!r}")
        self.cfg = config if isinstance(config, StairConfig) else load_config(config)
        self._closed = False
        self.render_mode = render_mode
        self.scene = Scene(self.cfg)
        self.grid: risk.OccupancyGrid = self.scene.grid
        self.moves = self.scene.moves
        self.config_hash = config_hash(self.cfg)
        # "human" opens p.GUI where a display exists; headless it degrades to DIRECT (no window).
        gui = render_mode == "human" and bool(os.environ.get("DISPLAY"))
        if render_mode == "human" and not gui:
            warnings.warn('render_mode="human" needs a display (DISPLAY is not set): no window will open; '
                          'use render_mode="rgb_array" to get frames headless', RuntimeWarning, stacklevel=2)
        self.sim = StairSim(self.cfg, self.scene, gui=gui, visual=render_mode is not None)
        self.action_space = spaces.Discrete(len(self.moves))
        lo_w = np.asarray(self.cfg.grid.origin, float) - 1.0
        hi_w = lo_w + 2.0 + np.asarray(self.cfg.grid.size, float)
        ext = np.asarray(self.cfg.grid.size, float) + 1.0
        tmax = self.cfg.tether.max_links * self.cfg.tether.link_length + self.cfg.tether.link_length
        low = np.concatenate([lo_w, -_MAX_SPEED * np.ones(3), -np.ones(3), -ext, [0.0, 0.0, 0.0],
                              np.zeros(len(RAY_DIRECTIONS))])
        high = np.concatenate([hi_w, _MAX_SPEED * np.ones(3), np.ones(3), ext, [tmax, float(self.cfg.tether.max_links), np.pi],
                               RAY_RANGE * np.ones(len(RAY_DIRECTIONS))])
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self._cell: tuple[int, ...] = self.scene.start_cell
        self._goal: tuple[int, ...] = self.scene.goal_cell
        self._prev_move = np.zeros(3)
        self._tracker: risk.FeatureTracker | None = None
        self._features = np.full(6, np.nan)
        self._reason: str | None = None
        self._index = 0
        self._done = True

    @property
    def goal(self) -> tuple[int, ...]:
        """The goal cell of the current episode (set by ``reset``)."""
        return self._goal

    # -- gymnasium API ----------------------------------------------------------------------
    def _check_open(self, what: str) -> None:
        if self._closed:
            raise RuntimeError(f"{what}() called after close(): make a new env")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._check_open("reset")
        super().reset(seed=seed)
        start, goal = self._check_options(options)
        self._cell, self._goal = start, goal
        self._prev_move = np.zeros(3)
        self._tracker = risk.FeatureTracker(self.scene.feature_context, start)
        self._features = self._tracker.features.copy()
        self._index = 0
        self._reason = self.sim.reset(start, self.np_random)
        self._done = self._reason is not None
        return self._obs(), self._info()

    def step(self, action):
        self._check_open("step")
        if self._done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        a = self._check_action(action)
        move = self.moves[a]
        target = tuple(int(v) for v in np.add(self._cell, move))
        res = self.sim.fly_to(target, final=target == self._goal)
        self._prev_move = move.astype(float)
        self._cell = target
        if self._tracker is not None and self.grid.is_viable(target):
            self._features = self._tracker.step(target).copy()
        else:
            self._tracker = None
            self._features = np.full(6, np.nan)
        self._reason = res.reason
        if res.reason is None:
            self._index += 1
        reached = res.reason is None and target == self._goal
        terminated = reached or res.reason is not None
        self._done = terminated
        if self.render_mode == "human":
            self.render()
        return self._obs(), 1.0 if reached else 0.0, terminated, False, self._info()

    def render(self):
        self._check_open("render")
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        if self.render_mode == "human":
            return None
        c = self.sim.client
        size = np.asarray(self.cfg.grid.size, float)
        centre = np.asarray(self.cfg.grid.origin, float) + size / 2
        view = p.computeViewMatrix(cameraEyePosition=(centre + np.array([size[0] * 1.2, -size[1] * 1.4, size[2] * 0.3])).tolist(),
                                   cameraTargetPosition=centre.tolist(), cameraUpVector=[0, 0, 1], physicsClientId=c)
        proj = p.computeProjectionMatrixFOV(fov=60, aspect=4 / 3, nearVal=0.1, farVal=30.0, physicsClientId=c)
        _, _, rgba, _, _ = p.getCameraImage(320, 240, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=c)
        return np.asarray(rgba, dtype=np.uint8).reshape(240, 320, 4)[:, :, :3].copy()

    def close(self):
        if getattr(self, "sim", None) is not None:
            self.sim.close()
        self._closed = True

    # -- helpers -----------------------------------------------------------------------------
    def _check_options(self, options) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(start, goal) cells of ``reset(options=...)``, or ValueError naming the option."""
        if options is None:
            options = {}
        if not isinstance(options, Mapping):
            raise ValueError(f"options must be None or a dict with the optional keys 'start' and 'goal' (cells), "
                             f"got {type(options).__name__} {options!r}")
        unknown = set(options) - {"start", "goal"}
        if unknown:
            raise ValueError(f"options has unknown keys {sorted(unknown, key=repr)}; "
                             f"allowed: 'start' and/or 'goal' (cells)")
        start = self._option_cell(options, "start", self.scene.start_cell)
        goal = self._option_cell(options, "goal", self.scene.goal_cell)
        if start == goal:
            # reset() cannot return terminated=True, and an episode over before its first
            # action is a setup mistake (e.g. a goal drawn at the start): refuse it.
            src = [f"options[{k!r}]" if k in options else f"the config's scene.{k}" for k in ("start", "goal")]
            raise ValueError(f"start {start} ({src[0]}) equals the goal {goal} ({src[1]}): an episode cannot start "
                             f"at its goal; pass an options['start'] or options['goal'] that differs")
        return start, goal

    def _option_cell(self, options: Mapping, key: str, default: tuple[int, ...]) -> tuple[int, ...]:
        """``options[key]`` as a free cell (``default`` when absent), or ValueError naming it."""
        if key not in options:
            return self.grid.check_cell(default, key)
        value, what = options[key], f"options[{key!r}]"
        allowed = (f"a free cell: {self.grid.ndim} integer indices (int, numpy integer or integral float; "
                   f"not bool) inside the grid of shape {self.grid.shape}, e.g. {default}")
        if _has_bool(value):  # bool is an int: True would silently mean index 1
            raise ValueError(f"{what} must be {allowed}; got booleans {value!r}")
        try:
            return self.grid.check_cell(value, what)
        except (TypeError, OverflowError):  # strings, None or huge ints inside a sequence
            raise ValueError(f"{what} must be {allowed}; got {value!r}") from None
        except ValueError as e:
            if str(e).startswith(what):  # check_cell's own message names the option
                raise
            raise ValueError(f"{what} must be {allowed}; got {value!r}") from None

    def _check_action(self, action) -> int:
        arr = np.asarray(action)
        if arr.size != 1:
            raise ValueError(f"action must be a single integer in [0, {self.action_space.n}), got {action!r}")
        v = arr.reshape(()).item()
        if isinstance(v, float) and (not np.isfinite(v) or v != int(v)):
            raise ValueError(f"action must be an integer in [0, {self.action_space.n}), got {action!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= int(v) < self.action_space.n:
            raise ValueError(f"action must be an integer in [0, {self.action_space.n}), got {action!r}")
        return int(v)

    def _obs(self) -> np.ndarray:
        sim = self.sim
        teth = sim.tether
        goal = self.grid.cell_to_world(self._goal)
        obs = np.concatenate([
            sim.est_pos, sim.est_vel, self._prev_move, goal - sim.est_pos,
            [teth.length if teth is not None else 0.0, float(sim.n_contacts), sim.state.tilt], sim.ranges,
        ])
        obs = np.nan_to_num(obs, nan=0.0)
        return np.clip(obs, self.observation_space.low, self.observation_space.high).astype(np.float32)

    def _info(self) -> dict[str, Any]:
        teth = self.sim.tether
        return {
            "state_index": self._index,
            "cell": self._cell,
            "failure_reason": self._reason,
            "tether_length": float(teth.length) if teth is not None else 0.0,
            "tether_contacts": int(self.sim.n_contacts),
            "features": self._features.copy(),
            "cost": 1.0 if self._reason is not None else 0.0,
        }


def _has_bool(value) -> bool:
    """Whether ``value`` is a bool / ``numpy.bool_`` or a sequence or array holding one."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype == np.bool_ or (value.dtype == object and any(_has_bool(v) for v in value.ravel()))
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    return False
