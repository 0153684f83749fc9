"""Diverse paths for trial collection, so that every feature covers its range.

Families (all lattice paths of the scene's connectivity through free cells):

* ``planner``: the risk-aware planner with the paper's locale + action elements under
  randomly rescaled risk curves (each element's r_max times a log-uniform factor), so that
  it trades clearance against length and turns in many different ways;
* ``shortest``: the shortest path (hugs obstacles, few turns);
* ``walk``: a smoothed random walk (keeps its previous move with probability
  ``walk_keep``, otherwise takes a random free move), reaching sharp turns, long
  stretches and tether wraps that planners avoid.

Goals are the scene's viewpoints or random free cells. Every random choice comes from the
``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import risk
from planners import NoPathError, RiskAwarePlanner, ShortestPathPlanner

__all__ = ["FAMILIES", "random_path", "planner_path", "walk_path"]

FAMILIES = ("planner", "shortest", "walk")


def _scaled_elements(ctx: risk.FeatureContext, rng: np.random.Generator):
    curves = {}
    for name in ("distance", "visibility", "action_length", "turn"):
        c = risk.DEFAULT_CURVES[name]
        r_max = min(0.95, c.r_max * float(np.exp(rng.uniform(np.log(0.1), np.log(4.0)))))
        curves[name] = replace(c, r_max=max(r_max, c.r_min + 1e-3))
    return risk.paper_elements(ctx, curves, names=tuple(curves))


def planner_path(ctx, start, goal, connectivity, rng, max_states: int) -> np.ndarray | None:
    """Risk-aware plan under randomly weighted curves, cut to its first ``max_states``
    states (None when the goal is unreachable)."""
    try:
        plan = RiskAwarePlanner(ctx.grid, _scaled_elements(ctx, rng), connectivity=connectivity).plan(start, goal)
    except NoPathError:
        return None
    return plan.path[:max_states]


def shortest_path(ctx, start, goal, connectivity, max_states: int) -> np.ndarray | None:
    """Shortest path, cut to its first ``max_states`` states (None when unreachable)."""
    try:
        plan = ShortestPathPlanner(ctx.grid, connectivity=connectivity).plan(start, goal)
    except NoPathError:
        return None
    return plan.path[:max_states]


def walk_path(grid: risk.OccupancyGrid, start, moves: np.ndarray, rng, n_states: int, keep: float) -> np.ndarray:
    """Smoothed random walk of up to ``n_states`` states from ``start`` (never revisits)."""
    path = [np.asarray(start, dtype=np.int64)]
    seen = {tuple(start)}
    prev = None
    for _ in range(n_states - 1):
        cur = path[-1]
        options = [j for j, m in enumerate(moves) if grid.is_viable(cur + m) and tuple(cur + m) not in seen]
        if not options:
            break
        if prev is not None and prev in options and rng.random() < keep:
            j = prev
        else:
            j = int(rng.choice(options))
        nxt = cur + moves[j]
        path.append(nxt)
        seen.add(tuple(nxt))
        prev = j
    return np.asarray(path)


def random_path(
    ctx: risk.FeatureContext,
    start,
    goals: list[tuple[int, ...]],
    connectivity: int,
    rng: np.random.Generator,
    family: str,
    max_states: int = 24,
    walk_keep: float = 0.6,
) -> np.ndarray:
    """One path of ``family`` from ``start``; towards a goal drawn from ``goals`` or a random
    free cell (half of the time each). Retries with new draws until a path is found."""
    if family not in FAMILIES:
        raise ValueError(f"unknown path family {family!r}; known: {FAMILIES}")
    grid = ctx.grid
    free = np.argwhere(grid.viable)
    moves = risk.neighbour_moves(grid.ndim, connectivity)
    for _ in range(50):
        if family == "walk":
            p = walk_path(grid, start, moves, rng, int(rng.integers(3, max_states + 1)), walk_keep)
            if len(p) >= 2:
                return p
            continue
        goal = tuple(goals[int(rng.integers(len(goals)))]) if goals and rng.random() < 0.5 else tuple(
            free[int(rng.integers(len(free)))]
        )
        if goal == tuple(start):
            continue
        if family == "planner":
            p = planner_path(ctx, start, goal, connectivity, rng, max_states)
        else:
            p = shortest_path(ctx, start, goal, connectivity, max_states)
        if p is not None:
            return p
    raise RuntimeError(f"no {family} path from {tuple(start)} found in 50 draws")
