"""The paper's Alg. 1, written literally: backtrack and evaluate at every relaxation.

Kept as the reference for tests and the benchmark; use :class:`RiskAwarePlanner`.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Sequence
from itertools import count

import numpy as np

from risk import path_risk, risk_table

from ._problem import Deadline, Problem, check_time_limit
from .errors import NoPathError
from .plan import Plan

__all__ = ["Algorithm1Planner"]


class Algorithm1Planner:
    """Risk-Aware Path Planner, Alg. 1 of the paper, line by line.

    Directional components D_v^(j) = (r, PD): vertex v reached by move j (lines 1-2: all
    r = inf except the start's, which are 0). Line 5 picks the unvisited component of
    smallest r (a heap with a counter and lazy deletion); lines 7-9 backtrack its path,
    append the neighbour and *evaluate* the whole path with ``risk.risk_table`` and Eq. 3;
    lines 10-14 keep it when it lowers the neighbour's component. Lines 18-22 pick the
    goal's best component.

    Parameters
    ----------
    grid, elements, connectivity
        As :class:`RiskAwarePlanner`.
    stop_at_goal : bool, default False
        Literal Alg. 1 visits every component (line 4, R != D). With True the loop stops
        once a goal component is picked, the minimum by line 5's order (used by the
        benchmark: it can only make Alg. 1 faster).
    time_limit : float, optional
        Wall-clock limit [s] of each :meth:`plan` call (None: no limit), checked before
        every expansion; beyond it :class:`planners.PlanningTimeout`.

    Raises
    ------
    ValueError
        On bad inputs (incl. ``time_limit``) as :class:`RiskAwarePlanner`.
    """

    def __init__(self, grid, elements: Sequence, connectivity: int | None = None, stop_at_goal: bool = False,
                 time_limit: float | None = None):
        self.time_limit = check_time_limit(time_limit)
        self.problem = Problem(grid, elements, connectivity)
        self.stop_at_goal = bool(stop_at_goal)

    def plan(self, start, goal) -> Plan:
        """Alg. 1 from ``start``; returns the path to ``goal``.

        Raises
        ------
        ValueError, planners.NoPathError, planners.PlanningTimeout
            As :meth:`RiskAwarePlanner.plan`.
        """
        deadline = Deadline(self.time_limit)
        t0 = time.perf_counter()
        prob = self.problem
        start, goal = prob.endpoints(start, goal)
        moves, C, els = prob.moves, prob.C, prob.elements
        grid = prob.grid
        r: dict = {}    # component (cell, j) -> r
        pd: dict = {}   # component -> previous component (PD)
        visited = set()  # R
        counter = count()
        heap = []
        for j in range(C):  # lines 1-2
            r[(start, j)] = 0.0
            pd[(start, j)] = None
            heapq.heappush(heap, (0.0, next(counter), (start, j)))
        expansions = 0
        while heap:  # line 4
            deadline.check("Algorithm1Planner", expansions)
            ru, _, d_u = heapq.heappop(heap)  # line 5
            if d_u in visited or ru > r[d_u]:
                continue
            expansions += 1
            u = d_u[0]
            if self.stop_at_goal and u == goal:
                break
            path_u = _backtrack(d_u, pd)  # line 7
            for j in range(C):  # line 6
                v = tuple(int(a + b) for a, b in zip(u, moves[j]))
                if not grid.is_viable(v):
                    continue
                path_v = np.vstack([path_u, np.asarray(v)[None, :]])  # line 8
                risk_v = path_risk(risk_table(path_v, els))  # line 9
                d_v = (v, j)
                if risk_v < r.get(d_v, math.inf):  # lines 10-11
                    r[d_v] = risk_v  # line 12
                    pd[d_v] = d_u  # line 13
                    heapq.heappush(heap, (risk_v, next(counter), d_v))
            visited.add(d_u)  # line 16
        goal_comps = [(r[(goal, j)], j) for j in range(C) if (goal, j) in r]  # line 19
        if not goal_comps:
            raise NoPathError(f"goal {goal} is not reachable from start {start} under connectivity {prob.connectivity}")
        best, j = min(goal_comps)
        path = _backtrack((goal, j), pd)  # lines 20-21
        return prob.finish(path, t0=t0, cost=best, expansions=expansions, labels=len(r), optimal=not prob.traverse,
                           planner="Algorithm1Planner",
                           note="" if not prob.traverse else "traverse elements: not optimal (Sec. IV.C)")


def _backtrack(d, pd) -> np.ndarray:
    out = []
    while d is not None:
        out.append(d[0])
        d = pd[d]
    return np.asarray(out[::-1], dtype=np.int64)
