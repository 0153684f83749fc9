"""The result of a planner: path, Eq. 3 risk and the per-state risk table."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Plan"]


@dataclass(frozen=True)
class Plan:
    """A planned path and its formal risk.

    Attributes
    ----------
    path : (n+1, dim) int64 array
        States s_0..s_n; ``path[0]`` is the start and ``path[-1]`` the goal.
    risk : float
        Eq. 3 risk of ``path``, ``1 - prod_i prod_k (1 - r_k(s_0..s_i))``; always equal to
        ``risk.path_risk(table)``.
    table : (n+1, K) float array
        ``table[i, k] = r_k(s_0..s_i)``, re-evaluated on ``path`` by ``risk.risk_table``.
    element_names : tuple of str
        Column names of ``table``.
    expansions : int
        Number of search states (directional components / labels) expanded.
    seconds : float
        Wall time of the search [s], including evaluation of the returned path.
    cost : float
        The planner's own objective at the goal: ``-log(1 - risk)`` for the risk-aware
        planners, the additive locale sum for :class:`AdditivePlanner`, the length [m] for
        :class:`ShortestPathPlanner`, the risk itself for :class:`Algorithm1Planner`.
    optimal : bool
        True when the planner guarantees that ``path`` minimises Eq. 3 over all walks for
        the given elements (False e.g. for traverse elements under a finite look-back).
    labels : int
        Number of distinct search states created (labels of the exact mode, directional
        components otherwise).
    planner : str
        Name of the planner and mode that produced the plan.
    note : str
        Human-readable remark, e.g. why optimality is not guaranteed.
    """

    path: np.ndarray
    risk: float
    table: np.ndarray
    element_names: tuple[str, ...]
    expansions: int
    seconds: float
    cost: float
    optimal: bool
    labels: int
    planner: str
    note: str = ""

    @property
    def n_states(self) -> int:
        """Number of states n+1 on the path."""
        return int(len(self.path))
