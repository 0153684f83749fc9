"""Exact tether-aware search (beyond the paper): labels keyed on the tether's contacts.

The paper's planner keys its search on directional components (cell, incoming move) and
evaluates traverse elements on whichever partial path owns a component, so it can lose the
optimum (Sec. IV.C, Fig. 7). Here the search state is augmented with every traverse
element's own summary state (``key(state)``; for the taut tether its sequence of contact
points): two partial paths merge only when their cell, last move and keys are equal, i.e.
when every future r_k is the same for both. Dijkstra (here A* with a consistent
lower bound, see ``_TetherSearch.traverse_bound``) over these labels is then exact for
tether length, contacts and bend as well.

Fast path: the paper's elements (built-in locale/action tables + the built-in tether
elements, length, contacts and bend, sharing one memoising ``risk.TautTether``), and any
``risk.JointFeatureElement`` on that tether, run in the compiled loop of
:mod:`planners._exact_core`. A joint element reads the whole feature row of a state,
(cell, incoming move, move before it, tether): the label (cell, incoming move, contacts)
still fixes it, so the search stays exact. Its cost is tabulated per contact sequence, cell
and *motion class* (the distinct pairs of action length and turn over (previous move,
move)), when the contact sequence is first met. Any other traverse element offering
``initial/advance/value/key`` runs in the Python label search; one offering only
``__call__`` is keyed on its whole history (exact but exponential: tiny grids only).
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Sequence

import numpy as np

from risk import (
    JointFeatureElement,
    LogisticCurve,
    TraverseFeatureElement,
    action_length,
)
from risk.elements import JOINT_COLUMNS, move_turns

from risk.decomposed import KnotCurve, PairFunction

from ._exact_core import ACTIVE, bend_row, cost_to_go_bound, exact_tether_dijkstra, least_contacts
from ._labels import label_search
from ._problem import Deadline, Problem, check_time_limit
from .errors import LabelLimitError, NoPathError
from .plan import Plan

__all__ = ["ExactTetherPlanner", "exact_search"]

EXACT_NOTE = "exact: labels merge only on equal (cell, last move, traverse summary keys)"

_TETHER_COLUMNS = {n: JOINT_COLUMNS[n] for n in ("tether_length", "tether_contacts", "tether_bend")}
"""Column of each tether feature in a joint element's and the packed elements' rows
(:data:`risk.elements.JOINT_COLUMNS`; the compiled search fills these, 4, 5 and 7)."""
_TETHER = set(_TETHER_COLUMNS.values())  # the columns that change with the contact sequence
_WIDTH = len(JOINT_COLUMNS)  # the widest joint row: six features, stop flag, bend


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
        if not joint and (type(e) is not TraverseFeatureElement or e.feature not in _TETHER_COLUMNS):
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
    conts0 = np.array(s0.contacts, dtype=np.float64).reshape(len(s0.contacts), prob.grid.ndim)
    row, jrow = search.add(conts0, s0.fixed_length)
    c0 = prob.start_cost(start)
    loc, act = prob.locale_cost(prob.locale), prob.action_cost(prob.action)
    h = cost_to_go_bound(prob.free_pad, prob.offsets, loc + search.traverse_bound() + search.static_bound(),
                         act.min(axis=0), prob.flat(goal))
    deadline.check(name)
    ACTIVE.append(search)
    try:
        status, lab, parent, cell, cost, expansions, labels, sids = exact_tether_dijkstra(
            prob.free_pad, prob.offsets, loc, act,
            np.array(tether.grid._occ3, dtype=np.bool_, order="C"), search.cells, float(tether.step_size),
            prob.flat(start), prob.flat(goal), row, conts0, float(s0.fixed_length), search.anchor,
            int(tether.max_contacts), int(max_labels), np.where(np.isfinite(h), h, 0.0),
            search.motion_class, search.free_index, search.jstat, jrow, deadline.at, *search.packed_args(),
        )
    finally:
        ACTIVE.pop()
    if status == 4:
        raise ValueError(f"tether formed more than max_contacts={tether.max_contacts} contacts")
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
    """Python side of the compiled search: the cost rows of each new contact sequence.

    Joint elements are split by the columns they read (``columns``; all of their row if they
    do not say): those reading no tether column (length 4, contacts 5, bend 7) are tabulated
    once per task (``jstat``, per free cell and motion class); those reading the tether but
    not the move join the per-sequence traverse row (one value per cell); only those reading
    both get a per-sequence (cell, motion class) row.
    """

    def __init__(self, prob: Problem, tether):
        self.prob, self.tether = prob, tether
        self.cells = np.ascontiguousarray(prob.unflat(np.arange(prob.n_pad)).astype(np.float64))
        self.free = prob.free_pad
        self.ids: dict = {}
        self.anchor = np.asarray(tether.anchor, dtype=np.float64)
        self.joint = [e for e in prob.traverse if type(e) is JointFeatureElement]
        self.traverse = [e for e in prob.traverse if type(e) is not JointFeatureElement]
        reads = {id(e): set(getattr(e, "columns", range(6))) for e in self.joint}
        self._static = [e for e in self.joint if not reads[id(e)] & _TETHER]
        self._per_cell = [e for e in self.joint if reads[id(e)] & _TETHER and not reads[id(e)] & {2, 3}]
        self._per_move = [e for e in self.joint if reads[id(e)] & _TETHER and reads[id(e)] & {2, 3}]
        self._moves = {id(e): bool(reads[id(e)] & {2, 3}) for e in self.joint}
        # an element reading the contacts' count but not the tether length or bend costs the
        # same for every contact sequence of that count: computed once per count
        self._by_count = {id(e) for e in self.joint if not reads[id(e)] & {4, 7}}
        self._by_count |= {id(e) for e in self.traverse if e.feature == "tether_contacts"}
        self._count_cache: dict[tuple[int, int], np.ndarray] = {}
        self._stop: dict[tuple, np.ndarray] = {}
        self._motion_classes()
        self.jstat = self._static_table()
        self._bounded = list(self.traverse)  # every one-feature traverse element, for the A* bound
        self._pack()

    def _pack(self) -> None:
        """Move learned tether curves (:class:`risk.decomposed.KnotCurve`) and learned pairs
        over the tether that ignore the move (:class:`risk.decomposed.PairFunction`) into
        tables the compiled search evaluates itself, lazily per (contact sequence, cell).
        ``py_rows``: some element is left whose per-sequence rows Python computes."""
        packed, goal = [], None
        for e in list(self.traverse):
            if type(e) is TraverseFeatureElement and type(e.curve) is KnotCurve:
                packed.append(((_TETHER_COLUMNS[e.feature], -1), e.curve.knots, e.curve.knots[:1],
                               e.curve.hazards[:, None]))
                self.traverse.remove(e)
        for e in list(self._per_cell):
            f = e.fn
            if type(f) is not PairFunction or not set(f.cols) <= {0, 1, 4, 5, 6, 7}:
                continue
            if 6 in f.cols:  # reads the stop flag: one goal for every packed element
                if e.goal is None or (goal is not None and tuple(e.goal) != goal):
                    continue
                goal = tuple(e.goal)
            packed.append((f.cols, f.knots_a, f.knots_b, f.table))
            self._per_cell.remove(e)
        self.py_rows = bool(self.traverse or self._per_cell or self._per_move)
        k = max([max(len(a), len(b)) for _, a, b, _ in packed], default=1)
        p = len(packed)
        self.pk_cols = np.full((p, 2), -1, np.int64)
        self.pk_ka, self.pk_kb = np.zeros((p, k)), np.zeros((p, k))
        self.pk_na, self.pk_nb = np.ones(p, np.int64), np.ones(p, np.int64)
        self.pk_tab = np.zeros((p, k, k))
        for i, (cols, ka, kb, tab) in enumerate(packed):
            self.pk_cols[i] = cols
            self.pk_ka[i, : len(ka)], self.pk_na[i] = ka, len(ka)
            self.pk_kb[i, : len(kb)], self.pk_nb[i] = kb, len(kb)
            self.pk_tab[i, : tab.shape[0], : tab.shape[1]] = tab
        self.cellfeat = np.zeros((len(self.cells), _WIDTH))
        if packed:
            ctx = (self.joint or self._bounded)[0].ctx
            self.cellfeat[:, 0] = self.prob.to_pad(np.asarray(ctx.distance, float))
            self.cellfeat[:, 1] = self.prob.to_pad(np.asarray(ctx.visibility, float))
            if goal is not None:
                self.cellfeat[self.prob.flat(goal), 6] = 1.0

    def packed_args(self) -> tuple:
        """The compiled search's packed-element arguments (``py_rows`` ... ``pk_tab``)."""
        return (self.py_rows, self.cellfeat, float(self.prob.grid.resolution), self.pk_cols, self.pk_ka,
                self.pk_na, self.pk_kb, self.pk_nb, self.pk_tab)

    def _motion_classes(self) -> None:
        """``motion_class[p, j]`` (C+1, C): index into ``motions`` (M, 2) of the distinct
        (action length [m], turn [rad]) of a state reached by move j after move p (row C:
        no previous move, turn 0), from the same functions as ``risk.path_features``."""
        moves, res, c = self.prob.moves, self.prob.grid.resolution, self.prob.C
        self.free_index = np.full(len(self.cells), -1, np.int64)
        self.free_index[self.free] = np.arange(int(self.free.sum()))
        self._idx = np.flatnonzero(self.free)
        if not self.joint:  # nothing reads the classes: one, so a joint row is one 0 per free cell
            self.motions = np.zeros((1, 2))
            self.motion_class = np.zeros((c + 1, c), np.int64)
            return
        zero = np.zeros(moves.shape[1], np.int64)
        pairs = np.zeros((c + 1, c, 2))
        for j in range(c):
            pairs[:, j, 0] = action_length(zero, moves[j], res)
        pairs[:c, :, 1] = move_turns(moves)  # row c: no previous move, turn 0
        self.motions, inv = np.unique(pairs.reshape(-1, 2), axis=0, return_inverse=True)
        self.motion_class = np.ascontiguousarray(inv.reshape(c + 1, c).astype(np.int64))
        ctx = self.joint[0].ctx
        self._dist = self.prob.to_pad(np.asarray(ctx.distance, float))[self.free]
        self._vis = self.prob.to_pad(np.asarray(ctx.visibility, float))[self.free]

    def _rows(self, moves: bool, length: np.ndarray | None, n_contacts: int,
              bend: np.ndarray | None = None) -> np.ndarray:
        """(n_free, M or 1, 8) feature rows: every motion class, or the first only for an
        element that ignores the move; tether columns from ``length`` [m per padded cell],
        ``n_contacts`` and ``bend`` [rad per padded cell] (0 when None: the element does not
        read them); column 6, the stop flag, is 0 here (:meth:`_joint_cost` sets it)."""
        nf, m = len(self._idx), (len(self.motions) if moves else 1)
        rows = np.zeros((nf, m, _WIDTH))
        rows[:, :, 0] = self._dist[:, None]
        rows[:, :, 1] = self._vis[:, None]
        rows[:, :, 2] = self.motions[None, :m, 0]
        rows[:, :, 3] = self.motions[None, :m, 1]
        rows[:, :, 4] = 0.0 if length is None else length[self._idx, None]
        rows[:, :, 5] = float(n_contacts)
        if bend is not None:
            rows[:, :, 7] = bend[self._idx, None]
        return rows

    def _cost(self, e, rows: np.ndarray) -> np.ndarray:
        """(n_free, M) cost of joint element ``e`` on ``rows`` (n_free, M or 1, 8)."""
        nf, m = rows.shape[:2]
        cost = self._joint_cost(e, rows.reshape(-1, _WIDTH), self._idx, m).reshape(nf, m)
        return np.broadcast_to(cost, (nf, len(self.motions)))

    def _static_table(self) -> np.ndarray:
        """Flat (n_free * M) cost of the joint elements that read no tether column."""
        out = np.zeros((len(self._idx), len(self.motions)))
        for e in self._static:
            out += self._cost(e, self._rows(self._moves[id(e)], None, 0))
        return np.ascontiguousarray(out.ravel())

    def static_bound(self) -> np.ndarray:
        """Per padded cell, the least cost of the task-wide joint table over motion classes:
        what entering the cell costs at least (A* bound only; 0 off the free cells). Joint
        elements that read the tether add no bound: a purified pair touches 0 along every
        row and column, so over an unknown tether its least value is 0."""
        m = len(self.motions)
        out = np.zeros(len(self.cells))
        out[self._idx] = self.jstat.reshape(-1, m).min(axis=1) * (1.0 - 1e-9)
        return out

    def _stop_flags(self, goal) -> np.ndarray:
        """(n_free,) 1.0 at ``goal``, 0 elsewhere (the stop column of a joint element)."""
        stop = self._stop.get(tuple(goal))
        if stop is None:
            stop = np.all(self.cells[self._idx] == np.asarray(goal, np.float64), axis=1).astype(np.float64)
            self._stop[tuple(goal)] = stop
        return stop

    def _joint_cost(self, e, flat: np.ndarray, idx: np.ndarray, m: int) -> np.ndarray:
        """``-log(1 - r)`` of joint element ``e`` on (nf * m, 8) rows cut to the element's
        width (6; 7 with the stop flag; 8 with the flag and the bend), the stop flag set from
        its goal; ValueError naming the element and the state for r outside [0, 1)."""
        goal = getattr(e, "goal", None)  # a joint head that reads the stop flag (1 at the goal)
        width = getattr(e, "width", 6 + (goal is not None))
        x = flat[:, :width]
        if goal is not None:
            x = x.copy()
            x[:, 6] = np.repeat(self._stop_flags(goal), m)
        r = e.state_risk(x)
        bad = ~((r >= 0.0) & (r < 1.0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"risk element {e.name!r} returned {r[i]!r} at state "
                f"{tuple(int(v) for v in self.cells[idx[i // m]])}; risk values must lie in [0, 1)"
            )
        return -np.log1p(-r)

    def _counted(self, e, n_contacts: int, compute) -> np.ndarray:
        """``compute()``, once per contact count for an element that reads only the count."""
        if id(e) not in self._by_count:
            return compute()
        key = (id(e), n_contacts)
        if key not in self._count_cache:
            self._count_cache[key] = compute()
        return self._count_cache[key]

    def _traverse_cost(self, e, length: np.ndarray, n_contacts: int, bend: np.ndarray) -> np.ndarray:
        """Per padded cell ``-log(1 - r)`` of a one-feature traverse element (0 off the free
        cells); ValueError naming the element and the state for r outside [0, 1)."""
        x = {"tether_length": length, "tether_bend": bend}.get(e.feature)
        x = np.full(len(self.cells), float(n_contacts)) if x is None else x
        r = np.broadcast_to(np.asarray(e.from_features(x), dtype=float), x.shape)
        bad = self.free & ~((r >= 0.0) & (r < 1.0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"risk element {e.name!r} returned {r[i]!r} at state "
                f"{tuple(int(v) for v in self.cells[i])}; risk values must lie in [0, 1)"
            )
        return np.where(self.free, -np.log1p(-np.where(self.free, r, 0.0)), 0.0)

    def add(self, contacts: np.ndarray, fixed_length: float) -> tuple[np.ndarray, np.ndarray]:
        """Cost rows of a new contact sequence ((k, ndim) cell coordinates, in order from the
        anchor; ``fixed_length``: anchor -> last contact [cells]): (traverse row per padded
        cell, joint row per (free cell, motion class), empty when no element needs one)."""
        cs = tuple(tuple(float(v) for v in c) for c in contacts)
        if cs in self.ids:  # the compiled trie interns first: a repeat is a bug, not a merge
            raise AssertionError(f"contact sequence {cs} interned twice")
        self.ids[cs] = len(self.ids)
        last = np.asarray(cs[-1], np.float64) if cs else self.anchor
        length = (fixed_length + np.linalg.norm(self.cells - last, axis=1)) * self.prob.grid.resolution
        bend = bend_row(self.cells, self.anchor, np.ascontiguousarray(contacts, dtype=np.float64).reshape(
            len(cs), self.cells.shape[1]))
        row = np.zeros(len(self.cells))
        for e in self.traverse:
            row += self._counted(e, len(cs), lambda e=e: self._traverse_cost(e, length, len(cs), bend))
        if self._per_cell:
            rows = None
            for e in self._per_cell:
                def cost(e=e):
                    nonlocal rows
                    rows = self._rows(False, length, len(cs), bend) if rows is None else rows
                    out = np.zeros(len(self.cells))
                    out[self._idx] = self._cost(e, rows)[:, 0]
                    return out
                row += self._counted(e, len(cs), cost)
        jrow = np.zeros(0)
        if self._per_move:
            rows = self._rows(True, length, len(cs), bend)
            jrow = np.ascontiguousarray(sum(self._cost(e, rows) for e in self._per_move).ravel())
        return row, jrow

    def least_contacts(self) -> np.ndarray:
        """Per padded cell, the fewest contacts (0 or 1) any tether state the search can reach
        there has (:func:`planners._exact_core.least_contacts`), computed once per tether
        and move set."""
        key = self.prob.offsets.tobytes()
        per = _LEAST_CONTACTS.setdefault(self.tether, {})
        if key not in per:
            occ = np.array(self.tether.grid._occ3, dtype=np.bool_, order="C")
            per[key] = least_contacts(occ, self.anchor, self.cells, self.free, self.prob.offsets,
                                      float(self.tether.step_size))
        return per[key]

    def traverse_bound(self) -> np.ndarray:
        """Per padded cell, a lower bound of the traverse elements' cost at that cell.

        The taut tether is at least as long as the straight line anchor -> cell, has at
        least :meth:`least_contacts` contacts (1 at most cells the anchor cannot see), and
        bends at least 0. A
        one-feature element's risk is then at least: for an increasing logistic curve, the
        curve at that bound; for a curve with ``lower_bound(lo)`` (the least r over
        ``x >= lo``, e.g. a learned one), that value (otherwise no bound, 0). A packed pair
        (:class:`risk.decomposed.PairFunction` over the tether) adds its least value over
        the tether values the bounds allow, the cell's other features fixed
        (:func:`_pair_bound`). Used only as the A* cost-to-go bound.
        """
        d = np.linalg.norm(self.cells - self.anchor, axis=1) * self.prob.grid.resolution
        cmin = self.least_contacts()
        out = np.zeros(len(self.cells))
        for e in self._bounded:  # a joint element adds cost >= 0: no bound from it, 0
            c = e.curve
            x = {"tether_length": d, "tether_contacts": cmin}.get(e.feature, np.zeros(len(self.cells)))
            if callable(getattr(c, "lower_bound", None)):  # e.g. a learned risk.decomposed.KnotCurve
                r = np.clip(np.asarray(c.lower_bound(x), dtype=float), 0.0, 1.0 - 1e-12)
            elif isinstance(c, LogisticCurve) and c.width > 0:
                r = np.clip(np.asarray(c(x), dtype=float), 0.0, 1.0 - 1e-12)
            else:
                continue
            out += np.where(self.free, -np.log1p(-r), 0.0)
        lows = {4: d, 5: cmin, 7: np.zeros(len(self.cells))}  # the columns known only from below
        idx = self._idx
        for p in range(len(self.pk_cols)):
            a, b = self.pk_cols[p]
            if b < 0:  # a packed curve: bounded with the one-feature elements above
                continue
            na, nb = self.pk_na[p], self.pk_nb[p]
            fn = PairFunction(self.pk_ka[p, :na], self.pk_kb[p, :nb], self.pk_tab[p, :na, :nb], (0, 1))
            out[idx] += _pair_bound(fn, *(self._candidates(col, knots, lows, idx)
                                          for col, knots in ((a, fn.knots_a), (b, fn.knots_b))))
        return out * (1.0 - 1e-9)  # a hair below, so rounding never overestimates

    def _candidates(self, col: int, knots: np.ndarray, lows: dict, idx: np.ndarray) -> np.ndarray:
        """(n_free, K) values of column ``col`` at which a pair's least value over the allowed
        range lies: the cell's own value for a column the cell fixes; for one known only from
        below, the bound and every knot above it (the bound repeated in place of the others)."""
        if col not in lows:
            return self.cellfeat[idx, col][:, None]
        lo = lows[col][idx][:, None]
        return np.concatenate([lo, np.where(knots[None, :] > lo, knots[None, :], lo)], axis=1)


_LEAST_CONTACTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""TautTether -> {move offsets: least contacts per padded cell} (the grid and anchor of a
tether are fixed, as its own memo of steps assumes)."""


def _pair_bound(fn: PairFunction, va: np.ndarray, vb: np.ndarray) -> np.ndarray:
    """Least ``-log(1 - r)`` of pair ``fn`` over the grid of candidate values ``va`` (n, A) x
    ``vb`` (n, B) per cell. The hazard is bilinear on each rectangle of knots, so over a
    range [lo, inf) of an argument (clamped beyond the knots) its least value lies at the
    range's end or at a knot inside it: at one of these candidates."""
    n, ka, kb = va.shape[0], va.shape[1], vb.shape[1]
    rows = np.column_stack([np.repeat(va, kb, axis=1).ravel(), np.tile(vb, (1, ka)).ravel()])
    return (-np.log1p(-fn(rows))).reshape(n, ka * kb).min(axis=1)
