"""Generic label-setting search in Python (private): the slow but general path.

One label is a partial path (walk) from the start; two labels merge when their *merge
keys* are equal, and the cheaper survives. The merge key is

* ``lookback=n`` mode (Sec. IV.D): (cell, last n-1 moves), the C^(n-1) directional
  components of a vertex. Exact for locale elements (n >= 1) and action elements
  (n >= 2); a traverse element is evaluated on the label's own incremental history, as
  the paper does, which is not optimal in general (Sec. IV.C, Fig. 7).
* exact mode: (cell, last move, key of every traverse element's summary state), e.g. the
  taut tether's contact sequence. Two labels merge only when every future r_k is equal for
  both, so the search is exact. A traverse element without the incremental
  ``initial/advance/value/key`` form is keyed on the whole history (the paper's
  "omnipotent" planner), feasible only on tiny grids.

Costs are ``-log(1 - r_k)``, non-negative, so Dijkstra's label-setting order is exact on
the graph of merge keys. Built-in elements use their tabulated forms; any other element is
called on the backtracked history (Alg. 1 lines 7-9) and every value is validated.
"""

from __future__ import annotations

import heapq
import math
import time
from itertools import count

import numpy as np

from ._problem import Deadline, Problem, _is_fast_action, _is_fast_locale, check_value, has_traverse_protocol
from .errors import LabelLimitError, NoPathError

__all__ = ["label_search"]


def label_search(prob: Problem, start, goal, *, mode: str, lookback: int = 2, max_labels: int = 2_000_000,
                 planner: str = "", optimal: bool = True, note: str = "", deadline: Deadline | None = None):
    """Run the label-setting search and return a :class:`~planners.plan.Plan`.

    Raises
    ------
    ValueError
        Bad start/goal or element value.
    planners.NoPathError, planners.LabelLimitError
        Unreachable goal; more than ``max_labels`` labels.
    planners.PlanningTimeout
        ``deadline`` passed (checked before every expansion).
    """
    t0 = time.perf_counter()
    deadline = Deadline(None) if deadline is None else deadline
    who = planner or "label search"
    start, goal = prob.endpoints(start, goal)
    C = prob.C
    fast_loc = [e for e in prob.locale if _is_fast_locale(e)]
    fast_act = [e for e in prob.action if _is_fast_action(e)]
    loc = prob.locale_cost(fast_loc)
    act = prob.action_cost(fast_act)
    slow = [e for e in prob.elements
            if not (e in fast_loc or e in fast_act or has_traverse_protocol(e))]
    proto = [e for e in prob.traverse if has_traverse_protocol(e)]
    slow_trav = any(e.category == "traverse" for e in slow)
    free, offsets = prob.free_pad, prob.offsets
    cells_of = prob.unflat(np.arange(prob.n_pad)) if slow or proto else None
    s_flat, g_flat = prob.flat(start), prob.flat(goal)

    # Label arrays (parallel lists): cell, parent label, merge-key moves, traverse states, cost.
    l_cell, l_parent, l_moves, l_trav, l_cost = [s_flat], [-1], [()], [], []
    l_trav.append(tuple(e.initial(np.asarray(start)) for e in proto))
    c0 = prob.start_cost(start)
    l_cost.append(c0)
    n_keep = max(lookback - 1, 0) if mode == "lookback" else 1

    def history(lab: int, extra: int | None = None) -> np.ndarray:
        out = [] if extra is None else [extra]
        while lab >= 0:
            out.append(l_cell[lab])
            lab = l_parent[lab]
        return cells_of[np.asarray(out[::-1])]

    def merge_key(v: int, moves: tuple, trav: tuple, lab: int):
        if mode == "lookback":
            return (v, moves)
        k = (v, moves, tuple(e.key(s) for e, s in zip(proto, trav)))
        if slow_trav:  # no summary state: only identical histories merge
            k = k + (tuple(history(lab).ravel().tolist()),)
        return k

    best = {merge_key(s_flat, (), l_trav[0], 0): c0}
    settled = set()
    counter = count()
    heap = [(c0, next(counter), 0)]
    expansions = 0
    found = -1
    while heap:
        deadline.check(who, expansions)
        cost, _, lab = heapq.heappop(heap)
        u = l_cell[lab]
        key = merge_key(u, l_moves[lab], l_trav[lab], lab)
        if key in settled:
            continue
        settled.add(key)
        expansions += 1
        if u == g_flat:
            found = lab
            break
        pm = l_moves[lab][-1] if l_moves[lab] else C
        hist = history(lab) if slow else None
        for j in range(C):
            v = u + int(offsets[j])
            if not free[v]:
                continue
            nc = cost + loc[v] + act[pm, j]
            new_trav = []
            for e, s in zip(proto, l_trav[lab]):
                ns = e.advance(s, cells_of[v])
                r = e.value(ns)
                if not (0.0 <= r < 1.0):
                    check_value(r, e, history(lab, v))
                nc += -math.log1p(-r)
                new_trav.append(ns)
            if slow:
                h = np.vstack([hist, cells_of[v][None, :]])
                for e in slow:
                    nc += -math.log1p(-check_value(e(h), e, h))
            moves = (l_moves[lab] + (j,))[-n_keep:] if n_keep else ()
            new_trav = tuple(new_trav)
            l_cell.append(v)
            l_parent.append(lab)
            k = merge_key(v, moves, new_trav, len(l_cell) - 1)
            l_cell.pop()
            l_parent.pop()
            if k in settled or nc >= best.get(k, math.inf):
                continue
            best[k] = nc
            l_cell.append(v)
            l_parent.append(lab)
            l_moves.append(moves)
            l_trav.append(new_trav)
            l_cost.append(nc)
            if len(l_cell) > max_labels:
                raise LabelLimitError(
                    f"{who} created more than max_labels={max_labels} labels "
                    f"({expansions} expanded); raise max_labels or use a smaller/looser instance"
                )
            heapq.heappush(heap, (nc, next(counter), len(l_cell) - 1))
    if found < 0:
        raise NoPathError(f"goal {goal} is not reachable from start {start} under connectivity {prob.connectivity}")
    path = history(found) if cells_of is not None else prob.unflat(_chain(l_cell, l_parent, found))
    return prob.finish(path, t0=t0, cost=l_cost[found], expansions=expansions, labels=len(best),
                       optimal=optimal, planner=planner, note=note)


def _chain(l_cell, l_parent, lab):
    out = []
    while lab >= 0:
        out.append(l_cell[lab])
        lab = l_parent[lab]
    return np.asarray(out[::-1], dtype=np.int64)
