"""Planner inputs and budgets: a look-back whose state space is absurd is a ValueError
before anything of that size is computed; every planner honours ``time_limit`` (also in
its compiled loops) with :class:`planners.PlanningTimeout`; start/goal cells are checked by
one function, a ValueError naming the argument for anything but in-grid integer cells."""

from __future__ import annotations

import math
import pickle
import re
import time

import numpy as np
import pytest
from test_planners import Mud as _Mud  # noqa: E402  (tests/ is on sys.path under pytest)

import planners
import planners._core as core
import planners._exact_core as exact_core
import risk
from planners import (
    AdditivePlanner,
    Algorithm1Planner,
    ExactTetherPlanner,
    PlanningTimeout,
    RiskAwarePlanner,
    ShortestPathPlanner,
)
from planners.risk_aware import MAX_LOOKBACK_STATES, _max_lookback

LOCALE_ACTION = ("distance", "visibility", "action_length", "turn")


# -- helpers -------------------------------------------------------------------------------
class Flat:
    """A built-in-like locale element (``cell_risk``: the compiled path) of constant risk,
    cheap on large grids (no distance transform or visibility)."""

    name, category = "flat", "locale"

    def __init__(self, shape, r=0.01):
        self.r = np.full(shape, r)

    def cell_risk(self):
        return self.r

    def __call__(self, history):
        return float(self.r[tuple(np.asarray(history)[-1])])


class Turns:
    """A built-in-like action element (``move_pair_risk``): every move costs a little."""

    name, category = "turns", "action"

    def move_pair_risk(self, moves):
        return np.full((len(moves) + 1, len(moves)), 0.001)

    def __call__(self, history):
        return 0.0 if len(history) < 2 else 0.001


def Mud(muddy):
    """The traverse element "mud" of test_planners (incremental form, no tether: the Python
    label search), at the rates these tests were written with."""
    return _Mud(muddy, base=0.01, mud=0.02, per_mud=0.1)


@pytest.fixture(scope="module")
def small():
    occ = np.zeros((5, 5), bool)
    occ[2, :4] = True
    grid = risk.OccupancyGrid(occ)
    return grid, risk.paper_elements(risk.FeatureContext(grid, anchor=(0, 0)))


def entry_points(grid, els, **kw):
    """One planner per public class and per search each class can run, on ``grid``."""
    la = [e for e in els if e.name in LOCALE_ACTION]
    mud = [la[0], Mud({(1, 4), (3, 4)})]
    return {
        "RiskAwarePlanner compiled": RiskAwarePlanner(grid, la, 8, **kw),
        "RiskAwarePlanner lookback=3 compiled": RiskAwarePlanner(grid, la, 8, lookback=3, **kw),
        "RiskAwarePlanner lookback label search": RiskAwarePlanner(grid, els, 8, lookback=3, **kw),
        "RiskAwarePlanner exact compiled": RiskAwarePlanner(grid, els, 8, traverse="exact", **kw),
        "ExactTetherPlanner compiled": ExactTetherPlanner(grid, els, 8, **kw),
        "ExactTetherPlanner label search": ExactTetherPlanner(grid, mud, 8, **kw),
        "AdditivePlanner": AdditivePlanner(grid, els, 8, **kw),
        "ShortestPathPlanner": ShortestPathPlanner(grid, els, 8, **kw),
        "Algorithm1Planner": Algorithm1Planner(grid, la, 8, **kw),
    }


CLASSES = [RiskAwarePlanner, ExactTetherPlanner, AdditivePlanner, ShortestPathPlanner, Algorithm1Planner]


class JumpingClock:
    """Stand-in for the ``time`` module of a compiled core: the real clock for the first
    ``after`` reads, then one 1e9 s ahead, so the core's own deadline check fires
    deterministically (``reads`` counts the reads)."""

    def __init__(self, after: int):
        self.reads = 0
        self.after = after

    def perf_counter(self):
        self.reads += 1
        return time.perf_counter() + (1e9 if self.reads > self.after else 0.0)


# -- look-back ---------------------------------------------------------------------------------
def test_huge_lookback_is_a_value_error_naming_size_and_cap(small):
    grid, els = small
    la = [e for e in els if e.name in LOCALE_ACTION]
    # (C+1)**(10**8 - 1) alone would not finish: the check is in log space.
    for traverse in ("lookback", "exact"):
        with pytest.raises(ValueError, match=r"lookback=100000000 .*9\^99999999.*10\^9542425.*2\^32") as e:
            RiskAwarePlanner(grid, la, 8, lookback=10**8, traverse=traverse)
        assert str(MAX_LOOKBACK_STATES) in str(e.value)


def test_lookback_cap_boundary(small):
    grid, els = small
    prob = RiskAwarePlanner(grid, els[:4], 8).problem
    n = _max_lookback(prob)
    assert prob.n_pad * (prob.C + 1) ** (n - 1) <= MAX_LOOKBACK_STATES < prob.n_pad * (prob.C + 1) ** n
    assert RiskAwarePlanner(grid, els[:4], 8, lookback=n).lookback == n  # constructs: nothing is allocated yet
    with pytest.raises(ValueError, match=rf"lookback={n + 1} .*at most {n} on this grid"):
        RiskAwarePlanner(grid, els[:4], 8, lookback=n + 1)
    # 3D, 26-connected: a much smaller look-back reaches the cap
    g3 = risk.OccupancyGrid(np.zeros((30, 30, 30), bool))
    with pytest.raises(ValueError, match=r"lookback=6 .*27\^5"):
        RiskAwarePlanner(g3, [Flat(g3.shape)], 26, lookback=6)


@pytest.mark.parametrize("bad", [True, False, 0, -1, 2.0, 1.5, "2", None, math.nan, np.bool_(True)])
def test_lookback_must_be_a_positive_int_not_bool(small, bad):
    grid, els = small
    with pytest.raises(ValueError, match="lookback must be an integer >= 1"):
        RiskAwarePlanner(grid, els[:4], 8, lookback=bad)


def test_numpy_int_lookback_plans_like_int(small):
    grid, els = small
    a = RiskAwarePlanner(grid, els[:4], 8, lookback=np.int64(3)).plan((0, 0), (4, 4))
    b = RiskAwarePlanner(grid, els[:4], 8, lookback=3).plan((0, 0), (4, 4))
    assert a.path.tolist() == b.path.tolist() and a.planner == b.planner == "RiskAwarePlanner(lookback=3)"


# -- time_limit: arguments -------------------------------------------------------------------
@pytest.mark.parametrize("bad", [0, 0.0, -1.0, math.nan, True, "1", [1.0], -math.inf])
@pytest.mark.parametrize("cls", CLASSES)
def test_bad_time_limit_is_a_value_error_naming_it(small, cls, bad):
    grid, els = small
    with pytest.raises(ValueError, match="time_limit"):
        cls(grid, els, 8, time_limit=bad)


@pytest.mark.parametrize("ok", [None, 5, 0.5, np.float64(2.0), math.inf])
def test_good_time_limit_values(small, ok):
    grid, els = small
    for cls in CLASSES:
        assert cls(grid, els, 8, time_limit=ok).time_limit == (None if ok is None else float(ok))


def test_generous_time_limit_gives_the_same_plan_as_none(small):
    grid, els = small
    free = entry_points(grid, els)
    limited = entry_points(grid, els, time_limit=60.0)
    for key, p in free.items():
        a, b = p.plan((0, 0), (4, 4)), limited[key].plan((0, 0), (4, 4))
        assert a.path.tolist() == b.path.tolist(), key
        assert a.risk == b.risk and a.cost == b.cost and a.planner == b.planner, key
        assert (a.expansions, a.labels, a.note) == (b.expansions, b.labels, b.note), key


def test_planning_timeout_is_exported_and_picklable():
    assert "PlanningTimeout" in planners.__all__ and issubclass(PlanningTimeout, RuntimeError)
    e = pickle.loads(pickle.dumps(PlanningTimeout("X", 0.5, 0.51, 7)))
    assert (e.planner, e.time_limit, e.elapsed, e.expansions) == ("X", 0.5, 0.51, 7)
    assert "X exceeded its time_limit=0.5 s" in str(e)


# -- time_limit: the compiled loops check the clock themselves -----------------------------------
def test_directional_core_stops_at_its_deadline(monkeypatch):
    """The clock is read every CHECK_EVERY expansions, and only with a finite deadline."""
    g = risk.OccupancyGrid(np.zeros((60, 60), bool))
    prob = RiskAwarePlanner(g, [Flat(g.shape)], 8).problem
    args = (prob.free_pad, prob.offsets, prob.locale_cost(prob.locale), prob.action_cost(prob.action), 9,
            prob.flat((0, 0)), prob.flat((59, 59)))
    full = core.directional_dijkstra(*args, math.inf)
    assert full[0] >= 0 and full[3] > 3 * core.CHECK_EVERY
    assert core.directional_dijkstra(*args, 0.0)[0] == core.TIMED_OUT  # past: stops before expanding
    assert core.directional_dijkstra(*args, 0.0)[3] == 0
    clock = JumpingClock(after=2)  # reads at 0 and CHECK_EVERY expansions pass, the third stops it
    monkeypatch.setattr(core, "time", clock)
    found, _, _, expansions, _ = core.directional_dijkstra(*args, time.perf_counter() + 60.0)
    assert (found, expansions, clock.reads) == (core.TIMED_OUT, 2 * core.CHECK_EVERY, 3)
    clock.reads = 0  # an infinite deadline never reads the clock
    assert core.directional_dijkstra(*args, math.inf)[3] == full[3] and clock.reads == 0


def _tether32():
    """A 32x32 exact tether-aware search of the hand-set elements (Python cost rows per
    contact sequence): 5,785 expansions (more than CHECK_EVERY) and 0.5 s without a limit,
    start (0, 0), goal (31, 31)."""
    rng = np.random.default_rng(0)
    occ = rng.random((32, 32)) < 0.2
    occ[0, 0] = occ[-1, -1] = False
    grid = risk.OccupancyGrid(occ)
    return grid, risk.paper_elements(risk.FeatureContext(grid, anchor=(0, 0)))


@pytest.mark.parametrize("where", ["periodic", "callback"])
def test_exact_core_stops_at_its_deadline(monkeypatch, where):
    """Both clock reads of the compiled exact search turn into PlanningTimeout: the one every
    CHECK_EVERY expansions (``planners._core.clock``) and the one after each Python
    call-back (``planners._exact_core``)."""
    grid, els = _tether32()
    module = core if where == "periodic" else exact_core
    monkeypatch.setattr(module, "time", JumpingClock(after=1 if where == "periodic" else 5))
    with pytest.raises(PlanningTimeout, match=r"ExactTetherPlanner exceeded its time_limit=60 s") as e:
        ExactTetherPlanner(grid, els, 8, time_limit=60.0).plan((0, 0), (31, 31))
    assert e.value.expansions >= 1
    if where == "periodic":
        assert e.value.expansions == core.CHECK_EVERY


# -- time_limit: every planner, real clock -------------------------------------------------------
def _empty(*shape):
    return risk.OccupancyGrid(np.zeros(shape, bool))


def _paper(grid, names=None):
    ctx = risk.FeatureContext(grid, anchor=(0,) * grid.ndim)
    return risk.paper_elements(ctx) if names is None else risk.paper_elements(ctx, names=names)


def _muddy60():
    return Mud({(i, j) for i in range(60) for j in range(60) if (7 * i + 3 * j) % 5 == 0})


# id: (planner name in the error, make(time_limit) -> planner, start, goal). Each takes
# seconds without a limit (measured on the shared 2-core machine: 3-10 s; lookback=4 ~145 s),
# and is built only when its test runs. Compiled ones are large 3D 26-connected grids of
# cheap elements (26 relaxations per expansion), ~50-80 MB of search arrays at most.
SLOW = {
    "compiled lookback=2": ("RiskAwarePlanner(lookback=2)", lambda tl: RiskAwarePlanner(
        g := _empty(32, 32, 32), [Flat(g.shape), Turns()], 26, time_limit=tl), (0, 0, 0), (31, 31, 31)),
    "compiled lookback=3": ("RiskAwarePlanner(lookback=3)", lambda tl: RiskAwarePlanner(
        g := _empty(10, 10, 10), [Flat(g.shape), Turns()], 26, lookback=3, time_limit=tl), (0, 0, 0), (9, 9, 9)),
    "label search lookback=4, tether": ("RiskAwarePlanner(lookback=4)", lambda tl: RiskAwarePlanner(
        g := _empty(20, 20), _paper(g), 8, lookback=4, time_limit=tl), (0, 0), (19, 19)),
    "exact compiled": ("ExactTetherPlanner", lambda tl: ExactTetherPlanner(
        *_tether32(), 8, time_limit=tl), (0, 0), (31, 31)),
    "exact compiled via RiskAwarePlanner": ("RiskAwarePlanner(traverse='exact')", lambda tl: RiskAwarePlanner(
        *_tether32(), 8, traverse="exact", time_limit=tl), (0, 0), (31, 31)),
    "exact label search": ("ExactTetherPlanner", lambda tl: ExactTetherPlanner(
        _empty(60, 60), [_muddy60()], 8, time_limit=tl), (0, 0), (59, 59)),
    "additive": ("AdditivePlanner", lambda tl: AdditivePlanner(
        g := _empty(90, 90, 90), [Flat(g.shape)], 26, time_limit=tl), (0, 0, 0), (89, 89, 89)),
    "shortest": ("ShortestPathPlanner", lambda tl: ShortestPathPlanner(
        _empty(90, 90, 90), (), 26, time_limit=tl), (0, 0, 0), (89, 89, 89)),
    "algorithm 1": ("Algorithm1Planner", lambda tl: Algorithm1Planner(
        g := _empty(12, 12), _paper(g, LOCALE_ACTION), 8, time_limit=tl), (0, 0), (11, 11)),
}


@pytest.fixture(scope="module")
def warm(small):
    """Load the compiled searches once, so their first-call cost is not what is timed."""
    grid, els = small
    for p in entry_points(grid, els).values():
        p.plan((0, 0), (4, 4))


@pytest.mark.parametrize("kind", list(SLOW))
def test_time_limit_raises_promptly_for_every_planner(warm, kind):
    name, make, s, g = SLOW[kind]
    planner = make(0.05)
    t = time.perf_counter()
    with pytest.raises(PlanningTimeout, match=rf"^{re.escape(name)} exceeded its time_limit=0.05 s") as e:
        planner.plan(s, g)
    took = time.perf_counter() - t
    assert took < 1.0  # vs seconds (minutes for lookback=4) without the limit
    assert e.value.planner == name and e.value.time_limit == 0.05
    assert 0.05 <= e.value.elapsed <= took


# -- cells -------------------------------------------------------------------------------------
BAD_CELLS = [("a", 0), (10**30, 0), (True, False), (1.0, 0), (np.nan, 0), (0, np.inf), (np.float64(1), 0),
             (np.bool_(True), 0), (None, 0), ("0", "0"), "ab", 3, (0,), (0, 0, 0), (-1, 0), (0, -(10**30))]


@pytest.mark.parametrize("cell", BAD_CELLS, ids=repr)
@pytest.mark.parametrize("arg", ["start", "goal"])
def test_bad_cell_is_a_value_error_naming_argument_and_value(small, cell, arg):
    grid, els = small
    for key, p in entry_points(grid, els).items():
        args = (cell, (4, 4)) if arg == "start" else ((0, 0), cell)
        with pytest.raises(ValueError, match=rf"^{arg}\b") as e:
            p.plan(*args)
        assert repr(cell) in str(e.value), key


@pytest.mark.parametrize("cell", [(2, 0), (2, 3)])
def test_occupied_cell_named(small, cell):
    grid, els = small
    for p in entry_points(grid, els).values():
        with pytest.raises(ValueError, match=rf"^goal \({cell[0]}, {cell[1]}\) is an occupied"):
            p.plan((0, 0), cell)


def test_numpy_integer_cells_plan_like_int_cells(small):
    grid, els = small
    cells = [((np.int64(0), np.int32(0)), np.array([4, 4])), (np.array([0, 0], np.uint8), [np.int16(4), 4])]
    for key, p in entry_points(grid, els).items():
        ref = p.plan((0, 0), (4, 4))
        for s, g in cells:
            plan = p.plan(s, g)
            assert plan.path.tolist() == ref.path.tolist() and plan.risk == ref.risk, key


def test_every_entry_point_uses_the_one_cell_check(small, monkeypatch):
    from planners import _problem

    grid, els = small
    assert _problem.check_cell(grid, (np.int8(2), 4), "x") == (2, 4)
    with pytest.raises(ValueError, match=r"^where \(True, 0\): coordinate 0 is True of type bool"):
        _problem.check_cell(grid, (True, 0), "where")
    seen = []
    real = _problem.check_cell

    def spy(grid, cell, name):
        seen.append(name)
        return real(grid, cell, name)

    monkeypatch.setattr(_problem, "check_cell", spy)
    for key, p in entry_points(grid, els).items():
        seen.clear()
        p.plan((0, 0), (4, 4))
        assert "start" in seen and "goal" in seen, key
