"""Exact tether-aware search (beyond the paper): labels keyed on the tether's contacts.

The paper's planner keys its search on directional components (cell, incoming move) and
evaluates traverse elements on whichever partial path owns a component, so it can lose the
optimum (Sec. IV.C, Fig. 7). Here the search state is augmented with every traverse
element's own summary state (``key(state)``; for the taut tether its sequence of contact
points): two partial paths merge only when their cell, last move and keys are equal, i.e.
when every future r_k is the same for both. Dijkstra (here A* with a consistent
lower bound, see ``_TetherSearch.traverse_bound``) over these labels is then exact for
tether length and contacts as well.

Fast path: the paper's elements (built-in locale/action tables + the two built-in tether
elements sharing one memoising ``risk.TautTether``), and any ``risk.JointFeatureElement``
on that tether, run in the compiled loop of :mod:`planners._exact_core`. A joint element
reads the whole feature row of a state, (cell, incoming move, move before it, tether):
the label (cell, incoming move, contacts) still fixes it, so the search stays exact. Its
cost is tabulated per contact sequence, cell and *motion class* (the distinct pairs of
action length and turn over (previous move, move)), when the contact sequence is first
met. Any other traverse element offering
``initial/advance/value/key`` runs in the Python label search; one offering only
``__call__`` is keyed on its whole history (exact but exponential: tiny grids only).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from risk import (
    JointFeatureElement,
    LogisticCurve,
    TetherState,
    TraverseFeatureElement,
    action_length,
    turn_angle,
)

from ._exact_core import ACTIVE, cost_to_go_bound, exact_tether_dijkstra
from ._labels import label_search
from ._problem import Deadline, Problem, check_time_limit
from .errors import LabelLimitError, NoPathError
from .plan import Plan

__all__ = ["ExactTetherPlanner", "exact_search"]

EXACT_NOTE = "exact: labels merge only on equal (cell, last move, traverse summary keys)"


class ExactTetherPlanner:
    """Exact minimum-risk path (Eq. 3) with locale, action *and* traverse elements.

    Equivalent to ``RiskAwarePlanner(..., traverse="exact")``.

    Parameters
    ----------
    grid : risk.OccupancyGrid or bool array
    elements : sequence of risk elements
    connectivity : int, optional
    max_labels : int, default 2_000_000
        Cap on the number of labels; beyond it :class:`planners.LabelLimitError`.
    time_limit : float, optional
        Wall-clock limit [s] of each :meth:`plan` call (None: no limit); beyond it
        :class:`planners.PlanningTimeout`, as in :class:`planners.RiskAwarePlanner`.

    Raises
    ------
    ValueError
        On a bad connectivity, ``max_labels``, ``time_limit`` or element.

    Notes
    -----
    ``Plan.labels`` is the number of labels created, ``Plan.expansions`` the number
    settled. Exactness holds up to floating-point rounding of the tether length (labels
    with equal contacts share the first-seen fixed length, equal up to ~1e-15 cells).
    """

    def __init__(self, grid, elements: Sequence, connectivity: int | None = None, max_labels: int = 2_000_000,
                 time_limit: float | None = None):
        if int(max_labels) < 1:
            raise ValueError(f"max_labels must be >= 1, got {max_labels!r}")
        self.time_limit = check_time_limit(time_limit)
        self.problem = Problem(grid, elements, connectivity)
        self.max_labels = int(max_labels)

    def plan(self, start, goal) -> Plan:
        """Exact minimum-risk path from ``start`` to ``goal`` (integer cells).

        Raises
        ------
        ValueError, planners.NoPathError, planners.PlanningTimeout
            As :meth:`RiskAwarePlanner.plan`.
        planners.LabelLimitError
            More than ``max_labels`` labels.
        """
        return exact_search(self.problem, start, goal, max_labels=self.max_labels,
                            deadline=Deadline(self.time_limit))


def _fast_tether(prob: Problem):
    """The shared TautTether when every element can take the compiled exact path, else None."""
    if len(prob.fast_locale) != len(prob.locale) or len(prob.fast_action) != len(prob.action):
        return None
    tethers = set()
    for e in prob.traverse:
        joint = type(e) is JointFeatureElement
        if not joint and (type(e) is not TraverseFeatureElement or e.feature not in ("tether_length", "tether_contacts")):
            return None
        tethers.add(id(e.ctx.tether))
    if len(tethers) != 1 or prob.n_pad >= 2_000_000:
        return None
    return prob.traverse[0].ctx.tether


def exact_search(prob: Problem, start, goal, *, max_labels: int, deadline: Deadline | None = None) -> Plan:
    """Exact label-setting search; see :class:`ExactTetherPlanner` (``deadline``: its time limit)."""
    name = "ExactTetherPlanner"
    deadline = Deadline(None) if deadline is None else deadline
    if not prob.traverse and prob.all_fast:  # nothing to key on: the directional search is exact
        from .risk_aware import _fast_plan

        return _fast_plan(prob, start, goal, prob.C + 1, name=name, optimal=True,
                          note="no traverse elements: directional components (lookback=2) are exact",
                          deadline=deadline)
    tether = _fast_tether(prob)
    if tether is None or not prob.traverse:
        return label_search(prob, start, goal, mode="exact", max_labels=max_labels,
                            planner=name, optimal=True, note=EXACT_NOTE, deadline=deadline)
    t0 = time.perf_counter()
    start, goal = prob.endpoints(start, goal)
    search = _TetherSearch(prob, tether)
    s0 = tether.start(start)
    _, _, row, jrow, la, pr, nc = search.intern(s0)
    c0 = prob.start_cost(start)
    loc, act = prob.locale_cost(prob.locale), prob.action_cost(prob.action)
    h = cost_to_go_bound(prob.free_pad, prob.offsets, loc + search.traverse_bound(), act.min(axis=0),
                         prob.flat(goal))
    deadline.check(name)
    ACTIVE.append(search)
    try:
        status, lab, parent, cell, cost, expansions, labels, sids = exact_tether_dijkstra(
            prob.free_pad, prob.offsets, loc, act,
            np.array(tether.grid._occ3, dtype=np.bool_, order="C"), search.cells, float(tether.step_size),
            prob.flat(start), prob.flat(goal), row, la, pr, nc, int(max_labels), np.where(np.isfinite(h), h, 0.0),
            search.motion_class, search.free_index, jrow, deadline.at,
        )
    finally:
        ACTIVE.pop()
    if status == 3:
        raise deadline.error(name, expansions)
    if status == 2:
        raise LabelLimitError(
            f"ExactTetherPlanner created more than max_labels={max_labels} labels ({expansions} expanded, "
            f"{sids} distinct tether contact sequences); raise max_labels or plan a shorter query"
        )
    if status == 1:
        raise NoPathError(f"goal {goal} is not reachable from start {start} under connectivity {prob.connectivity}")
    path = []
    while lab >= 0:
        path.append(cell[lab])
        lab = parent[lab]
    return prob.finish(prob.unflat(path[::-1]), t0=t0, cost=c0 + cost, expansions=expansions, labels=labels,
                       optimal=True, planner="ExactTetherPlanner",
                       note=EXACT_NOTE + f"; {sids} distinct tether contact sequences")


class _TetherSearch:
    """Python side of the compiled search: interns contact sequences, computes cost rows."""

    def __init__(self, prob: Problem, tether):
        self.prob, self.tether = prob, tether
        self.cells = np.ascontiguousarray(prob.unflat(np.arange(prob.n_pad)).astype(np.float64))
        self.free = prob.free_pad
        self.ids: dict = {}
        self.states: list[TetherState] = []
        self.anchor = np.asarray(tether.anchor, dtype=np.float64)
        self.joint = [e for e in prob.traverse if type(e) is JointFeatureElement]
        self._static: dict[int, np.ndarray] = {}  # joint costs that read no tether column, per element
        self.traverse = [e for e in prob.traverse if type(e) is not JointFeatureElement]
        self._motion_classes()

    def _motion_classes(self) -> None:
        """``motion_class[p, j]`` (C+1, C): index into ``motions`` (M, 2) of the distinct
        (action length [m], turn [rad]) of a state reached by move j after move p (row C:
        no previous move, turn 0), from the same functions as ``risk.path_features``."""
        moves, res, c = self.prob.moves, self.prob.grid.resolution, self.prob.C
        self.free_index = np.full(len(self.cells), -1, np.int64)
        self.free_index[self.free] = np.arange(int(self.free.sum()))
        if not self.joint:  # nothing reads the classes: one, so a joint row is one 0 per free cell
            self.motions = np.zeros((1, 2))
            self.motion_class = np.zeros((c + 1, c), np.int64)
            return
        zero = np.zeros(moves.shape[1], np.int64)
        pairs = np.zeros((c + 1, c, 2))
        for j in range(c):
            pairs[:, j, 0] = action_length(zero, moves[j], res)
            for p in range(c):
                pairs[p, j, 1] = turn_angle(zero, moves[p], moves[p] + moves[j])
        self.motions, inv = np.unique(pairs.reshape(-1, 2), axis=0, return_inverse=True)
        self.motion_class = np.ascontiguousarray(inv.reshape(c + 1, c).astype(np.int64))
        ctx = self.joint[0].ctx
        self._dist = self.prob.to_pad(np.asarray(ctx.distance, float))[self.free]
        self._vis = self.prob.to_pad(np.asarray(ctx.visibility, float))[self.free]

    def _joint_row(self, length: np.ndarray, n_contacts: int) -> np.ndarray:
        """Flat (n_free * M) cost ``-log(1 - r)`` of the joint elements at every free cell
        (``free_index`` order) and motion class, for one contact sequence (``length``:
        tether length [m] per padded cell)."""
        m = len(self.motions)
        idx = np.flatnonzero(self.free)
        nf = len(idx)
        out = np.zeros((nf, m))
        if not self.joint:
            return out.ravel()
        rows = np.empty((nf, m, 6))
        rows[:, :, 0] = self._dist[:, None]
        rows[:, :, 1] = self._vis[:, None]
        rows[:, :, 2] = self.motions[None, :, 0]
        rows[:, :, 3] = self.motions[None, :, 1]
        rows[:, :, 4] = length[idx, None]
        rows[:, :, 5] = float(n_contacts)
        for e in self.joint:
            cols = set(getattr(e, "columns", range(6)))
            tether = bool(cols & {4, 5})
            if not tether and id(e) in self._static:  # reads neither the tether nor anything new
                out += self._static[id(e)]
                continue
            moves = bool(cols & {2, 3})
            # an element that ignores the move is evaluated once per cell, not per motion class
            sub = rows if moves else rows[:, :1]
            cost = self._joint_cost(e, sub.reshape(-1, 6), idx, sub.shape[1])
            cost = np.broadcast_to(cost.reshape(nf, sub.shape[1]), (nf, m))
            if not tether:
                self._static[id(e)] = np.array(cost)
            out += cost
        return out.ravel()

    def _joint_cost(self, e, flat: np.ndarray, idx: np.ndarray, m: int) -> np.ndarray:
        """``-log(1 - r)`` of joint element ``e`` on (nf * m, 6) rows (+ the stop flag if it
        reads one); ValueError naming the element and the state for r outside [0, 1)."""
        goal = getattr(e, "goal", None)  # a joint head that reads the stop flag (1 at the goal)
        if goal is None:
            r = e.state_risk(flat)
        else:
            stop = np.all(self.cells[idx] == np.asarray(goal, np.float64), axis=1).astype(np.float64)
            r = e.state_risk(np.column_stack([flat, np.repeat(stop, m)]))
        bad = ~((r >= 0.0) & (r < 1.0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"risk element {e.name!r} returned {r[i]!r} at state "
                f"{tuple(int(v) for v in self.cells[idx[i // m]])}; risk values must lie in [0, 1)"
            )
        return -np.log1p(-r)

    def intern(self, state: TetherState):
        """(sid, is_new, cost row, joint cost row, last fixed point, fixed point before it,
        n contacts)."""
        sid = self.ids.get(state.contacts)
        if sid is not None:
            e = np.empty(0)
            return sid, False, e, e, e, e, 0
        sid = len(self.states)
        self.ids[state.contacts] = sid
        self.states.append(state)
        cs = state.contacts
        last = np.asarray(cs[-1], np.float64) if cs else self.anchor
        prev = np.asarray(cs[-2], np.float64) if len(cs) >= 2 else self.anchor
        length = (state.fixed_length + np.linalg.norm(self.cells - last, axis=1)) * self.prob.grid.resolution
        row = np.zeros(len(self.cells))
        for e in self.traverse:
            x = length if e.feature == "tether_length" else np.full(len(self.cells), float(len(cs)))
            r = np.broadcast_to(np.asarray(e.from_features(x), dtype=float), x.shape)
            bad = self.free & ~((r >= 0.0) & (r < 1.0))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(
                    f"risk element {e.name!r} returned {r[i]!r} at state "
                    f"{tuple(int(v) for v in self.cells[i])}; risk values must lie in [0, 1)"
                )
            row += np.where(self.free, -np.log1p(-np.where(self.free, r, 0.0)), 0.0)
        jrow = self._joint_row(length, len(cs))
        return sid, True, row, jrow, np.ascontiguousarray(last), np.ascontiguousarray(prev), len(cs)

    def traverse_bound(self) -> np.ndarray:
        """Per padded cell, a lower bound of the traverse elements' cost at that cell.

        The taut tether is at least as long as the straight line anchor -> cell and has
        >= 0 contacts; for an increasing logistic curve the risk is then at least the
        curve at that bound (otherwise no bound, 0). Used only as the A* cost-to-go bound.
        """
        d = np.linalg.norm(self.cells - self.anchor, axis=1) * self.prob.grid.resolution
        out = np.zeros(len(self.cells))
        for e in self.traverse:  # a joint element adds cost >= 0: no bound from it, 0
            c = e.curve
            if not isinstance(c, LogisticCurve) or c.width <= 0:
                continue
            x = d if e.feature == "tether_length" else np.zeros_like(d)
            r = np.clip(np.asarray(c(x), dtype=float), 0.0, 1.0 - 1e-12)
            out += np.where(self.free, -np.log1p(-r), 0.0)
        return out * (1.0 - 1e-9)  # a hair below, so rounding never overestimates

    def resolve(self, sid: int, u: int, v: int):
        """Tether id after moving from padded cell ``u`` to ``v`` with contacts ``sid``."""
        st = self.states[sid]
        cu = tuple(int(c) for c in self.cells[u])
        here = TetherState(st.contacts, cu, st.fixed_length)
        cv = tuple(int(c) for c in self.cells[v])
        nxt = self.tether.step(here, cv)
        # Pure unwrap (the result is the unwrapped prefix, whose last fixed point sees the new
        # cell): the wrap sweep, the only part of step() that reads the previous position,
        # did not run, so the result holds for every previous position.
        g, stp = self.prob.grid, self.tether.step_size
        pts = [self.tether.anchor, *st.contacts]
        k = len(st.contacts)
        while k and g.triangle_free(pts[k - 1], pts[k], cv, stp):
            k -= 1
        indep = nxt.contacts == st.contacts[:k] and g.segment_free(pts[k], cv, stp)
        return (*self.intern(nxt), bool(indep))
