"""The risk-aware planner (paper Sec. IV.B-D, Alg. 1), exact for locale + action elements."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from ._core import TIMED_OUT, backtrack, directional_dijkstra
from ._labels import label_search
from ._problem import Deadline, Problem, check_time_limit
from .errors import NoPathError, PlanningTimeout
from .plan import Plan

__all__ = ["RiskAwarePlanner", "MAX_LOOKBACK_STATES"]

# Above this many directional components the dense compiled search would need too much
# memory; the dict-based label search is used instead.
_MAX_DENSE_COMPONENTS = 40_000_000

#: Cap on the n-step look-back's state space, (padded cells) x (C+1)^(n-1) directional
#: components, checked in log space before anything of that size is computed. 2^32: the
#: dense compiled table needs ~41 bytes per component (176 GB at the cap) and the Python
#: label search far more per label, so no search of that size can run; it still admits the
#: default look-back (n = 2) on any grid whose own per-cell float arrays fit in memory
#: (1.6e8 cells 26-connected, 4.7e8 8-connected) and e.g. n = 4 on 8-connected grids up
#: to 2400 x 2400, n = 6 up to 265 x 265.
MAX_LOOKBACK_STATES = 2**32

#: How a :class:`planners.PlanningTimeout` of ``traverse="exact"`` names this planner (its
#: search is :func:`planners.exact_tether.exact_search`, shared with ExactTetherPlanner).
EXACT_NAME = "RiskAwarePlanner(traverse='exact')"

TRAVERSE_NOTE = (
    "traverse elements are evaluated on the incremental history of each directional "
    "component (lookback={n}); optimality is not guaranteed (paper Sec. IV.C, Fig. 7); "
    "use traverse='exact' for the exact tether-aware search"
)


class RiskAwarePlanner:
    """Minimum-risk path under Eq. 3, by Dijkstra over directional components.

    Minimising ``risk(P) = 1 - prod_i prod_k (1 - r_k(s_0..s_i))`` (Eq. 3) is minimising
    ``sum_i sum_k -log(1 - r_k)``. A locale term depends on s_i, an action term on
    (s_{i-2}, s_{i-1}, s_i): both are additive edge weights between the directional
    components (cell, incoming move) of Sec. IV.B, so plain Dijkstra on that graph
    returns the exact minimum over all walks, without re-evaluating backtracked paths
    (Alg. 1 lines 7-9).

    Parameters
    ----------
    grid : risk.OccupancyGrid or bool array
        True = occupied; a plain array is taken with unit resolution.
    elements : sequence of risk elements
        Built-in locale/action elements take the compiled fast path; any other object
        meeting ``risk.RiskElement`` is called on the backtracked history.
    connectivity : int, optional
        4 or 8 (2D), 6, 18 or 26 (3D); default 8 / 26.
    lookback : int, default 2
        n-step look-back (Sec. IV.D): C^(n-1) directional components per vertex (stored as
        (C+1)^(n-1), with "no move yet"). n = 2 is the paper's planner; n = 1 is a plain
        cell graph (not exact for action elements). The state space it implies, (padded
        cells) x (C+1)^(n-1), may be at most :data:`MAX_LOOKBACK_STATES` (2^32).
    traverse : {"lookback", "exact"}, default "lookback"
        How traverse elements are handled: as the paper does (evaluated on each
        component's incremental history, not optimal in general), or by the exact
        tether-aware label search (see :class:`planners.ExactTetherPlanner`).
    max_labels : int, default 2_000_000
        Cap on labels of the Python label searches (exact mode, custom elements, large
        look-back; :class:`planners.LabelLimitError` beyond it).
    time_limit : float, optional
        Wall-clock limit [s] of each :meth:`plan` call (None, the default: no limit);
        beyond it :class:`planners.PlanningTimeout`, naming ``RiskAwarePlanner(lookback=n)``
        (``RiskAwarePlanner(traverse='exact')`` in exact mode). Checked every expansion in
        the Python searches and every few thousand expansions in the compiled ones; the
        linear set-up passes (cost tables, the A* bound) and the final evaluation of a
        found path are not interrupted.

    Raises
    ------
    ValueError
        On a bad connectivity, look-back (not an int >= 1, or a state space above
        :data:`MAX_LOOKBACK_STATES`), mode, ``max_labels``, ``time_limit`` or element.

    Examples
    --------
    >>> import numpy as np, risk
    >>> g = risk.OccupancyGrid(np.zeros((6, 6), bool))
    >>> els = risk.paper_elements(risk.FeatureContext(g), names=("distance", "turn"))
    >>> plan = RiskAwarePlanner(g, els, connectivity=8).plan((0, 0), (5, 5))
    >>> plan.path[0].tolist(), plan.path[-1].tolist(), plan.optimal
    ([0, 0], [5, 5], True)

    Notes
    -----
    The search stops when the first directional component of the goal is settled; by
    Dijkstra's order it is the minimum over the goal's components (Alg. 1 lines 18-22).
    The start state's risk r_k(s_0) is the same for every path and is added once.
    """

    def __init__(self, grid, elements: Sequence, connectivity: int | None = None, lookback: int = 2,
                 traverse: str = "lookback", max_labels: int = 2_000_000, time_limit: float | None = None):
        if isinstance(lookback, (bool, np.bool_)) or not isinstance(lookback, (int, np.integer)) or lookback < 1:
            raise ValueError(f"lookback must be an integer >= 1, got {lookback!r}")
        if traverse not in ("lookback", "exact"):
            raise ValueError(f"traverse must be 'lookback' or 'exact', got {traverse!r}")
        if int(max_labels) < 1:
            raise ValueError(f"max_labels must be >= 1, got {max_labels!r}")
        self.time_limit = check_time_limit(time_limit)
        self.problem = Problem(grid, elements, connectivity)
        self.lookback = _check_state_space(int(lookback), self.problem)
        self.traverse = traverse
        self.max_labels = int(max_labels)

    @property
    def grid(self):
        return self.problem.grid

    @property
    def elements(self) -> list:
        return self.problem.elements

    def plan(self, start, goal) -> Plan:
        """Minimum-risk path from ``start`` to ``goal``.

        Parameters
        ----------
        start, goal : sequence of int
            Cells, ``grid.ndim`` Python or numpy integers each (not bool or float).

        Raises
        ------
        ValueError
            Start/goal not integer cells, outside the grid or occupied; an element value
            NaN or outside [0, 1).
        planners.NoPathError
            The goal is unreachable.
        planners.LabelLimitError
            A Python label search created more than ``max_labels`` labels.
        planners.PlanningTimeout
            The plan took longer than ``time_limit``.
        """
        deadline = Deadline(self.time_limit)
        prob = self.problem
        if self.traverse == "exact" and prob.traverse:
            from .exact_tether import exact_search

            try:
                return exact_search(prob, start, goal, max_labels=self.max_labels, deadline=deadline)
            except PlanningTimeout as e:  # name the planner the user built, not the delegate
                relabelled = PlanningTimeout(EXACT_NAME, e.time_limit, e.elapsed, e.expansions)
                raise relabelled.with_traceback(e.__traceback__) from None
        n = self.lookback if self.traverse == "lookback" else max(self.lookback, 2)
        exact = not prob.traverse and (n >= 2 or not prob.action)
        note = "" if exact else (
            TRAVERSE_NOTE.format(n=n) if prob.traverse else "lookback=1 is not exact for action elements"
        )
        name = f"RiskAwarePlanner(lookback={n})"
        B = 1 if n == 1 else (prob.C + 1) ** (n - 1)
        if prob.all_fast and prob.n_pad * B <= _MAX_DENSE_COMPONENTS:
            return _fast_plan(prob, start, goal, B, name=name, optimal=exact, note=note, deadline=deadline)
        return label_search(prob, start, goal, mode="lookback", lookback=n, max_labels=self.max_labels,
                            planner=name, optimal=exact, note=note, deadline=deadline)


def _check_state_space(n: int, prob: Problem) -> int:
    """``n`` when its look-back state space is at most MAX_LOOKBACK_STATES, else ValueError.

    Computed in log space: ``(C+1)**(n-1)`` itself would take hours for a huge ``n``.
    """
    log_states = math.log(prob.n_pad) + (n - 1) * math.log(prob.C + 1)
    if log_states > math.log(MAX_LOOKBACK_STATES):
        raise ValueError(
            f"lookback={n} implies {prob.n_pad} padded cells x {prob.C + 1}^{n - 1} directional components, "
            f"about 10^{log_states / math.log(10):.1f} search states, above the cap of "
            f"MAX_LOOKBACK_STATES = 2^32 = {MAX_LOOKBACK_STATES}; use a smaller lookback (at most "
            f"{_max_lookback(prob)} on this grid and connectivity)"
        )
    return n


def _max_lookback(prob: Problem) -> int:
    """Largest look-back whose state space is within MAX_LOOKBACK_STATES (0 if none)."""
    n = 0
    while prob.n_pad * (prob.C + 1) ** n <= MAX_LOOKBACK_STATES:
        n += 1
    return n


def _fast_plan(prob: Problem, start, goal, B: int, *, name: str, optimal: bool, note: str,
               loc=None, act=None, elements=None, start_cost: float | None = None,
               deadline: Deadline | None = None) -> Plan:
    """Compiled directional Dijkstra (planners._core) on tabulated costs."""
    t0 = time.perf_counter()
    deadline = Deadline(None) if deadline is None else deadline
    start, goal = prob.endpoints(start, goal)
    if loc is None:
        loc = prob.locale_cost(prob.locale)
    if act is None:
        act = prob.action_cost(prob.action)
    c0 = prob.start_cost(start) if start_cost is None else start_cost
    deadline.check(name)
    found, cost, parent, expansions, labels = directional_dijkstra(
        prob.free_pad, prob.offsets, loc, act, B, prob.flat(start), prob.flat(goal), deadline.at
    )
    if found == TIMED_OUT:
        raise deadline.error(name, expansions)
    if found < 0:
        raise NoPathError(f"goal {goal} is not reachable from start {start} under connectivity {prob.connectivity}")
    path = prob.unflat(backtrack(parent, found, B))
    return prob.finish(path, t0=t0, cost=c0 + cost, expansions=expansions, labels=labels,
                       optimal=optimal, planner=name, note=note, elements=elements)
