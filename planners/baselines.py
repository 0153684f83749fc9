"""Baselines: the conventional additive planner (Sec. IV.C) and the shortest path."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._problem import Deadline, Problem, _is_fast_locale, check_time_limit, check_value
from .plan import Plan
from .risk_aware import _fast_plan

__all__ = ["AdditivePlanner", "ShortestPathPlanner"]


class AdditivePlanner:
    """The conventional risk-aware planner of Sec. IV.C: additive, state-dependent risk.

    Each locale element's per-cell risk is min-max normalised over the free cells to
    [0, 1]; the normalised values are summed with equal weights (1/K_locale), and Dijkstra
    over cells minimises the sum of that cost over s_1..s_n. Action and traverse elements
    cannot be expressed on a state alone and are ignored by the search (the paper's
    point); the returned :class:`Plan` is still evaluated with *all* elements under Eq. 3,
    so its ``risk`` is comparable with the risk-aware planners'. ``Plan.cost`` is the
    additive objective.

    Parameters
    ----------
    grid : risk.OccupancyGrid or bool array
    elements : sequence of risk elements (at least one locale element)
    connectivity : int, optional
    time_limit : float, optional
        Wall-clock limit [s] of each :meth:`plan` call (None: no limit), as in
        :class:`RiskAwarePlanner`.

    Raises
    ------
    ValueError
        Without a locale element, or on bad inputs (incl. ``time_limit``) as
        :class:`RiskAwarePlanner`.
    """

    def __init__(self, grid, elements: Sequence, connectivity: int | None = None, time_limit: float | None = None):
        self.time_limit = check_time_limit(time_limit)
        self.problem = Problem(grid, elements, connectivity)
        if not self.problem.locale:
            raise ValueError("AdditivePlanner needs at least one locale element")
        self._loc = None

    def _cell_cost(self, deadline: Deadline | None = None) -> np.ndarray:
        deadline = Deadline(None) if deadline is None else deadline
        prob = self.problem
        free = prob.grid.viable
        total = np.zeros(prob.grid.shape)
        for e in prob.locale:
            if _is_fast_locale(e):
                prob.locale_cost([e])  # validates the per-cell values
                r = np.asarray(e.cell_risk(), float)
            else:  # a locale element reads only s_i: tabulate it by calling it on each cell
                r = np.zeros(prob.grid.shape)
                for c in np.argwhere(free):
                    deadline.check("AdditivePlanner")
                    h = c[None, :].astype(np.int64)
                    r[tuple(c)] = check_value(e(h), e, h)
            rf = r[free]
            lo, hi = float(rf.min()), float(rf.max())
            total += np.where(free, (r - lo) / (hi - lo) if hi > lo else 0.0, 0.0)
        return prob.to_pad(total / len(prob.locale))

    def plan(self, start, goal) -> Plan:
        """Minimum additive-risk path (``Plan.risk`` is its Eq. 3 risk).

        Raises
        ------
        ValueError, planners.NoPathError, planners.PlanningTimeout
            As :meth:`RiskAwarePlanner.plan`.
        """
        deadline = Deadline(self.time_limit)
        prob = self.problem
        start, goal = prob.endpoints(start, goal)  # before the (one-off) cost table
        if self._loc is None:
            self._loc = self._cell_cost(deadline)
        act = np.zeros((prob.C + 1, prob.C))
        return _fast_plan(prob, start, goal, 1, name="AdditivePlanner", optimal=False,
                          note="minimises the normalised additive locale risk (Sec. IV.C), not Eq. 3",
                          loc=self._loc, act=act, start_cost=0.0, deadline=deadline)


class ShortestPathPlanner:
    """Shortest path [m] (Dijkstra over cells, edge = move length x resolution).

    Parameters
    ----------
    grid : risk.OccupancyGrid or bool array
    elements : sequence of risk elements, optional
        Only used to evaluate the returned path under Eq. 3.
    connectivity : int, optional
    time_limit : float, optional
        Wall-clock limit [s] of each :meth:`plan` call (None: no limit), as in
        :class:`RiskAwarePlanner`.

    Raises
    ------
    ValueError
        On bad inputs (incl. ``time_limit``) as :class:`RiskAwarePlanner`.
    """

    def __init__(self, grid, elements: Sequence = (), connectivity: int | None = None,
                 time_limit: float | None = None):
        self.time_limit = check_time_limit(time_limit)
        self.problem = Problem(grid, elements, connectivity, allow_empty=True)

    def plan(self, start, goal) -> Plan:
        """Shortest path from ``start`` to ``goal``.

        Raises
        ------
        ValueError, planners.NoPathError, planners.PlanningTimeout
            As :meth:`RiskAwarePlanner.plan`.
        """
        deadline = Deadline(self.time_limit)
        prob = self.problem
        act = np.zeros((prob.C + 1, prob.C))
        act[prob.C] = np.linalg.norm(prob.moves, axis=1) * prob.grid.resolution
        return _fast_plan(prob, start, goal, 1, name="ShortestPathPlanner", optimal=False,
                          note="minimises path length, not Eq. 3",
                          loc=np.zeros(prob.n_pad), act=act, start_cost=0.0, deadline=deadline)
