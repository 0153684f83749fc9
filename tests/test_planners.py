"""Tests of planners/: properties against brute force on tiny grids, errors, paper figures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import planners
import risk
from planners import (
    AdditivePlanner,
    Algorithm1Planner,
    ExactTetherPlanner,
    NoPathError,
    RiskAwarePlanner,
    ShortestPathPlanner,
)

LOCALE_ACTION = ("distance", "visibility", "action_length", "turn")


# -- helpers -------------------------------------------------------------------------------
class Wrapped:
    """A custom (non built-in) element: delegates ``__call__`` only, so planners take the slow path."""

    def __init__(self, inner, name=None):
        self.inner = inner
        self.name = name or f"custom_{inner.name}"
        self.category = inner.category

    def __call__(self, history):
        return self.inner(history)


class Mud:
    """Traverse element "mud accumulation" (paper Fig. 7): a muddy cell is risky in
    proportion to the mud already collected on the wheels. Offers the incremental form."""

    name = "mud"
    category = "traverse"

    def __init__(self, muddy: set, base=0.01, mud=0.02, per_mud=0.3):
        self.muddy, self.base, self.mud, self.per_mud = muddy, base, mud, per_mud

    def _r(self, cell, collected):
        return self.mud + self.per_mud * min(collected, 3) if cell in self.muddy else self.base

    def __call__(self, history):
        h = [tuple(int(v) for v in s) for s in np.asarray(history)]
        return self._r(h[-1], sum(c in self.muddy for c in h[:-1]))

    def initial(self, cell):
        return (tuple(int(v) for v in cell), 0)

    def advance(self, state, cell):
        prev, collected = state
        return (tuple(int(v) for v in cell), collected + (prev in self.muddy))

    def value(self, state):
        return self._r(*state)

    def key(self, state):
        return state[1]


class MudCallOnly(Mud):
    """The same element without the incremental form: only ``__call__``."""

    initial = advance = value = key = None


class Const:
    def __init__(self, value, category="locale", name="const"):
        self.value, self.category, self.name = value, category, name

    def __call__(self, history):
        return self.value


def simple_paths(grid: risk.OccupancyGrid, start, goal, connectivity):
    """All simple paths start -> goal (DFS)."""
    moves = risk.neighbour_moves(grid.ndim, connectivity)
    out, path, seen = [], [tuple(start)], {tuple(start)}

    def dfs(u):
        if u == tuple(goal):
            out.append(np.asarray(path))
            return
        for m in moves:
            v = tuple(int(a + b) for a, b in zip(u, m))
            if v not in seen and grid.is_viable(v):
                seen.add(v)
                path.append(v)
                dfs(v)
                path.pop()
                seen.discard(v)

    dfs(tuple(start))
    return out


def brute_min(grid, elements, start, goal, connectivity):
    paths = simple_paths(grid, start, goal, connectivity)
    if not paths:
        return None
    return min(risk.path_risk(risk.risk_table(p, elements)) for p in paths)


def check_plan(plan, grid, elements, start, goal):
    """Plan invariants: endpoints, feasibility, risk == Eq. 3 of the table == recomputed table."""
    assert tuple(plan.path[0]) == tuple(start) and tuple(plan.path[-1]) == tuple(goal)
    grid.check_path(plan.path)
    assert plan.risk == risk.path_risk(plan.table)
    np.testing.assert_allclose(plan.table, risk.risk_table(plan.path, elements), rtol=0, atol=1e-12)
    assert plan.element_names == tuple(e.name for e in elements)
    assert plan.expansions >= 1 and plan.seconds >= 0
    if plan.planner.startswith(("RiskAware", "ExactTether")):
        assert math.isclose(plan.cost, -math.log1p(-plan.risk), rel_tol=1e-9, abs_tol=1e-12)


def is_simple(path):
    return len({tuple(s) for s in path}) == len(path)


@st.composite
def tiny_instances(draw, max_cells=12):
    shape = draw(st.sampled_from([(3, 3), (3, 4), (4, 3)]))
    occ = np.array(draw(st.lists(st.booleans(), min_size=shape[0] * shape[1], max_size=shape[0] * shape[1])))
    occ = occ.reshape(shape) & (np.array(draw(st.lists(st.floats(0, 1), min_size=occ.size, max_size=occ.size))).reshape(shape) < 0.35)
    free = [tuple(int(v) for v in c) for c in np.argwhere(~occ)]
    if len(free) < 2:
        occ[:] = False
        free = [tuple(int(v) for v in c) for c in np.argwhere(~occ)]
    start = draw(st.sampled_from(free))
    goal = draw(st.sampled_from([c for c in free if c != start]))
    conn = draw(st.sampled_from([4, 8]))
    return risk.OccupancyGrid(occ), start, goal, conn


SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# -- property tests against brute force ----------------------------------------------------
@SETTINGS
@given(tiny_instances())
def test_risk_aware_locale_action_is_minimal(inst):
    grid, start, goal, conn = inst
    els = risk.paper_elements(risk.FeatureContext(grid, anchor=start), names=LOCALE_ACTION)
    best = brute_min(grid, els, start, goal, conn)
    planners_ = [RiskAwarePlanner(grid, els, conn), Algorithm1Planner(grid, els, conn),
                 RiskAwarePlanner(grid, els, conn, lookback=3)]
    if best is None:
        for p in planners_:
            with pytest.raises(NoPathError):
                p.plan(start, goal)
        return
    plans = [p.plan(start, goal) for p in planners_]
    for plan in plans:
        check_plan(plan, grid, els, start, goal)
        assert plan.optimal
        # Walks may beat simple paths in principle; never the other way round.
        assert plan.risk <= best + 1e-12
        if is_simple(plan.path):
            assert plan.risk == pytest.approx(best, abs=1e-12)
    assert plans[1].risk == pytest.approx(plans[0].risk, abs=1e-12)  # Alg. 1 agrees
    assert plans[2].risk == pytest.approx(plans[0].risk, abs=1e-12)  # deeper look-back: same optimum


@SETTINGS
@given(tiny_instances())
def test_exact_tether_mode_is_minimal(inst):
    grid, start, goal, conn = inst
    els = risk.paper_elements(risk.FeatureContext(grid, anchor=(0.0, 0.0) if grid.is_viable((0, 0)) else start))
    best = brute_min(grid, els, start, goal, conn)
    if best is None:
        with pytest.raises(NoPathError):
            ExactTetherPlanner(grid, els, conn).plan(start, goal)
        return
    exact = ExactTetherPlanner(grid, els, conn).plan(start, goal)
    check_plan(exact, grid, els, start, goal)
    assert exact.optimal and exact.labels >= exact.expansions
    assert exact.risk <= best + 1e-12
    if is_simple(exact.path):
        assert exact.risk == pytest.approx(best, abs=1e-12)
    paper = RiskAwarePlanner(grid, els, conn).plan(start, goal)  # lookback=2, as the paper
    check_plan(paper, grid, els, start, goal)
    assert not paper.optimal and "not guaranteed" in paper.note
    assert exact.risk <= paper.risk + 1e-12


@settings(max_examples=10, deadline=None)
@given(tiny_instances())
def test_custom_elements_take_slow_path_with_same_result(inst):
    grid, start, goal, conn = inst
    els = risk.paper_elements(risk.FeatureContext(grid, anchor=start), names=LOCALE_ACTION)
    custom = [Wrapped(e) for e in els]
    try:
        fast = RiskAwarePlanner(grid, els, conn).plan(start, goal)
    except NoPathError:
        with pytest.raises(NoPathError):
            RiskAwarePlanner(grid, custom, conn).plan(start, goal)
        return
    slow = RiskAwarePlanner(grid, custom, conn).plan(start, goal)
    check_plan(slow, grid, custom, start, goal)
    assert slow.risk == pytest.approx(fast.risk, abs=1e-12)
    for P in (AdditivePlanner, ShortestPathPlanner, Algorithm1Planner, ExactTetherPlanner):
        check_plan(P(grid, custom, conn).plan(start, goal), grid, custom, start, goal)


def test_baselines_are_never_better_than_risk_aware():
    rng = np.random.default_rng(3)
    occ = rng.random((14, 14)) < 0.2
    occ[0, 0] = occ[13, 13] = False
    grid = risk.OccupancyGrid(occ)
    els = risk.paper_elements(risk.FeatureContext(grid), names=LOCALE_ACTION)
    ours = RiskAwarePlanner(grid, els).plan((0, 0), (13, 13))
    for P in (AdditivePlanner, ShortestPathPlanner):
        plan = P(grid, els).plan((0, 0), (13, 13))
        check_plan(plan, grid, els, (0, 0), (13, 13))
        assert not plan.optimal
        assert plan.risk >= ours.risk - 1e-12
    sp = ShortestPathPlanner(grid).plan((0, 0), (13, 13))
    assert sp.table.shape == (len(sp.path), 0) and sp.risk == 0.0


# -- the paper's figures -------------------------------------------------------------------
def test_additive_planner_path_has_higher_formal_risk():
    """Figs. 5-6: the conventional additive planner keeps away from obstacles with many
    turns; under Eq. 3 (with action elements) the risk-aware path is strictly safer."""
    occ = np.zeros((24, 11), bool)
    occ[8:16, 3:8] = True  # a block in the middle of a room
    grid = risk.OccupancyGrid(occ)
    els = risk.paper_elements(risk.FeatureContext(grid, anchor=(0, 5)), names=LOCALE_ACTION)
    start, goal = (0, 5), (23, 5)
    additive = AdditivePlanner(grid, els, 8).plan(start, goal)
    ours = RiskAwarePlanner(grid, els, 8).plan(start, goal)
    check_plan(additive, grid, els, start, goal)
    check_plan(ours, grid, els, start, goal)
    assert additive.risk > ours.risk + 1e-3
    assert not additive.optimal and ours.optimal
    # ... while by its own additive objective the additive path is the better one
    cost = AdditivePlanner(grid, els, 8)._cell_cost()
    prob = ours.path, additive.path
    flat = RiskAwarePlanner(grid, els, 8).problem.flat
    add_cost = [sum(cost[flat(tuple(c))] for c in p[1:]) for p in prob]
    assert add_cost[1] <= add_cost[0] + 1e-12


def fig7_instance():
    """Two routes to a corridor, then a second mud area (paper Fig. 7)."""
    occ = np.zeros((7, 3), bool)
    occ[1:3, 1] = True
    occ[4:, 1:] = True
    grid = risk.OccupancyGrid(occ)
    muddy = {(1, 0), (5, 0)}
    return grid, muddy, (0, 0), (6, 0)


@pytest.mark.parametrize("cls", [Mud, MudCallOnly])
def test_lookback_two_not_optimal_with_traverse_exact_is(cls):
    grid, muddy, start, goal = fig7_instance()
    els = [cls(muddy)]
    paper = RiskAwarePlanner(grid, els, 4).plan(start, goal)
    exact = RiskAwarePlanner(grid, els, 4, traverse="exact").plan(start, goal)
    # lookback=3 is not enough: the walk A + (3,0)->(3,1)->(3,0) ends with the same two moves as B.
    deeper = RiskAwarePlanner(grid, els, 4, lookback=4).plan(start, goal)
    for p in (paper, exact, deeper):
        check_plan(p, grid, els, start, goal)
    assert brute_min(grid, els, start, goal, 4) == pytest.approx(exact.risk, abs=1e-12)
    assert exact.optimal and not paper.optimal
    assert paper.risk > exact.risk + 0.1  # lookback=2 drives through both mud areas
    assert (1, 0) in map(tuple, paper.path) and (1, 0) not in map(tuple, exact.path)
    assert deeper.risk == pytest.approx(exact.risk)  # Sec. IV.D: deeper look-back recovers it here


def test_tether_exact_never_worse_than_lookback():
    """With the tether elements the exact mode is never worse than the paper's lookback=2."""
    for seed in range(6):
        rng = np.random.default_rng(seed)
        occ = rng.random((7, 7)) < 0.3
        occ[0, 0] = occ[6, 6] = False
        grid = risk.OccupancyGrid(occ)
        els = risk.paper_elements(risk.FeatureContext(grid, anchor=(0, 0)))
        try:
            a = RiskAwarePlanner(grid, els).plan((0, 0), (6, 6))
        except NoPathError:
            continue
        b = ExactTetherPlanner(grid, els).plan((0, 0), (6, 6))
        check_plan(b, grid, els, (0, 0), (6, 6))
        assert b.risk <= a.risk + 1e-12


# -- errors --------------------------------------------------------------------------------
def all_planners(grid, els, conn=8):
    return [RiskAwarePlanner(grid, els, conn), RiskAwarePlanner(grid, els, conn, traverse="exact"),
            RiskAwarePlanner(grid, els, conn, lookback=3), ExactTetherPlanner(grid, els, conn),
            AdditivePlanner(grid, els, conn), ShortestPathPlanner(grid, els, conn),
            Algorithm1Planner(grid, els, conn)]


@pytest.fixture
def small():
    occ = np.zeros((5, 5), bool)
    occ[2, :4] = True
    grid = risk.OccupancyGrid(occ)
    return grid, risk.paper_elements(risk.FeatureContext(grid))


@pytest.mark.parametrize("bad", [(-1, 0), (5, 0), (2, 0), (0, 0, 0), (0.5, 1)])
def test_bad_start_or_goal_raises_value_error(small, bad):
    grid, els = small
    for p in all_planners(grid, els):
        with pytest.raises(ValueError):
            p.plan(bad, (4, 4))
        with pytest.raises(ValueError):
            p.plan((0, 0), bad)


def test_unreachable_goal_raises_no_path_error(small):
    grid = risk.OccupancyGrid(np.array(small[0].occupied) | (np.arange(5)[None, :] == 4) & (np.arange(5)[:, None] == 2))
    els = risk.paper_elements(risk.FeatureContext(grid))
    for p in all_planners(grid, els):
        with pytest.raises(NoPathError, match="not reachable"):
            p.plan((0, 0), (4, 4))


@pytest.mark.parametrize("conn", [0, 5, 6, 26, "8"])
def test_bad_connectivity_raises(small, conn):
    grid, els = small
    for P in (RiskAwarePlanner, ExactTetherPlanner, AdditivePlanner, ShortestPathPlanner, Algorithm1Planner):
        with pytest.raises(ValueError, match="connectivity"):
            P(grid, els, conn)


@pytest.mark.parametrize("value", [math.nan, -0.1, 1.0, 1.5])
@pytest.mark.parametrize("category", ["locale", "action", "traverse"])
def test_bad_element_value_raises_naming_element_and_state(small, value, category):
    grid, els = small
    bad = Const(value, category, name="broken")
    for p in all_planners(grid, [els[0], bad]):
        with pytest.raises(ValueError, match=r"broken.*state"):
            p.plan((0, 0), (4, 4))


def test_bad_value_in_builtin_table_names_element(small):
    grid, els = small
    curve = lambda x: np.full(np.shape(x), np.nan) if np.ndim(x) else math.nan  # noqa: E731
    loc = risk.LocaleFeatureElement("distance", risk.FeatureContext(grid), curve, name="nan_distance")
    with pytest.raises(ValueError, match="nan_distance"):
        RiskAwarePlanner(grid, [loc]).plan((0, 0), (4, 4))


def test_constructor_errors(small):
    grid, els = small
    with pytest.raises(ValueError, match="lookback"):
        RiskAwarePlanner(grid, els, lookback=0)
    with pytest.raises(ValueError, match="traverse"):
        RiskAwarePlanner(grid, els, traverse="full")
    with pytest.raises(ValueError):
        RiskAwarePlanner(grid, [])
    with pytest.raises(ValueError, match="locale"):
        AdditivePlanner(grid, [e for e in els if e.category != "locale"])
    other = risk.OccupancyGrid(np.zeros((6, 6), bool))
    with pytest.raises(ValueError, match="different grid"):
        RiskAwarePlanner(other, els)


def test_label_cap(small):
    grid, els = small
    with pytest.raises(planners.LabelLimitError, match="max_labels"):
        ExactTetherPlanner(grid, els, max_labels=5).plan((0, 0), (4, 4))


# -- misc ----------------------------------------------------------------------------------
def test_plain_array_grid_and_start_equals_goal():
    occ = np.zeros((4, 4), bool)
    ctx = risk.FeatureContext(risk.OccupancyGrid(occ))
    els = risk.paper_elements(ctx, names=LOCALE_ACTION)
    plan = RiskAwarePlanner(occ, els).plan((1, 1), (1, 1))
    assert plan.path.tolist() == [[1, 1]] and plan.table.shape == (1, 4)
    assert plan.risk == risk.path_risk(plan.table)


def test_3d_grid_all_connectivities():
    occ = np.zeros((4, 4, 3), bool)
    occ[2, :3, :] = True
    grid = risk.OccupancyGrid(occ, resolution=0.5)
    els = risk.paper_elements(risk.FeatureContext(grid, anchor=(0, 0, 0)))
    s, g = (0, 0, 0), (3, 0, 0)
    for conn in (6, 18, 26):
        a = RiskAwarePlanner(grid, els[:4], conn).plan(s, g)
        b = Algorithm1Planner(grid, els[:4], conn, stop_at_goal=True).plan(s, g)
        check_plan(a, grid, els[:4], s, g)
        assert a.risk == pytest.approx(b.risk, abs=1e-12)
        e = ExactTetherPlanner(grid, els, conn).plan(s, g)
        check_plan(e, grid, els, s, g)
        assert e.risk <= RiskAwarePlanner(grid, els, conn).plan(s, g).risk + 1e-12


@pytest.mark.parametrize(
    "seed,n,density,thin",
    [(0, 9, 0.25, False), (1, 9, 0.25, False), (2, 9, 0.25, False), (3, 9, 0.25, False), (184, 7, 0.3, True)],
)
def test_compiled_exact_mode_matches_python_label_search(seed, n, density, thin):
    """The compiled search agrees with the label search that steps the tether model. With
    ``thin`` the tether wraps only half of the UAV's obstacles (its own grid); on this
    instance a compiled search that tested unwraps on the UAV's grid kept a contact the
    tether had released, and its cost no longer matched the risk of its path."""
    from planners._labels import label_search

    rng = np.random.default_rng(seed)
    occ = rng.random((n, n)) < density
    occ[0, 0] = occ[n - 1, n - 1] = False
    grid = risk.OccupancyGrid(occ)
    tgrid = risk.OccupancyGrid(occ & (rng.random(occ.shape) < 0.5)) if thin else None
    els = risk.paper_elements(risk.FeatureContext(grid, anchor=(0, 0), tether_grid=tgrid))
    planner = ExactTetherPlanner(grid, els)
    try:
        fast = planner.plan((0, 0), (n - 1, n - 1))
    except NoPathError:
        assert not thin  # the thin instance has a path
        return
    check_plan(fast, grid, els, (0, 0), (n - 1, n - 1))
    slow = label_search(planner.problem, (0, 0), (n - 1, n - 1), mode="exact")
    assert "distinct tether contact sequences" in fast.note  # the compiled path ran
    assert fast.risk == pytest.approx(slow.risk, abs=1e-12)


def test_label_cap_python_path():
    grid, muddy, start, goal = fig7_instance()
    with pytest.raises(planners.LabelLimitError, match="max_labels"):
        ExactTetherPlanner(grid, [Mud(muddy)], 4, max_labels=3).plan(start, goal)


def test_exact_mode_without_traverse_elements_equals_directional_search(small):
    grid, els = small
    la = [e for e in els if e.category != "traverse"]
    a = RiskAwarePlanner(grid, la).plan((0, 0), (4, 4))
    for p in (ExactTetherPlanner(grid, la), RiskAwarePlanner(grid, la, lookback=1, traverse="exact")):
        b = p.plan((0, 0), (4, 4))
        assert b.optimal and b.risk == pytest.approx(a.risk, abs=1e-12)


# -- the joint (interaction) element ---------------------------------------------------------
def _interaction(x):
    """A contact is risky only in a turn; the tether's length only out of view; longer steps."""
    return 0.01 + 0.15 * (x[:, 5] > 0) * (x[:, 3] > 0.1) + 0.02 * x[:, 4] * (1 - x[:, 1]) + 0.03 * x[:, 2]


def _joint_elements(grid, anchor):
    ctx = risk.FeatureContext(grid, anchor=anchor)
    return risk.paper_elements(ctx, names=("distance", "turn")) + [risk.JointFeatureElement(ctx, _interaction)]


def _check_exact_is_minimal(inst, make_elements):
    """The exact planner on ``inst`` with ``make_elements(grid, anchor, goal)``: its plan's
    invariants hold and its risk is the brute-force minimum over simple paths."""
    grid, start, goal, conn = inst
    els = make_elements(grid, (0.0, 0.0) if grid.is_viable((0, 0)) else start, goal)
    best = brute_min(grid, els, start, goal, conn)
    if best is None:
        return
    exact = ExactTetherPlanner(grid, els, conn).plan(start, goal)
    check_plan(exact, grid, els, start, goal)
    assert exact.risk <= best + 1e-12
    if is_simple(exact.path):
        assert exact.risk == pytest.approx(best, abs=1e-12)


@SETTINGS
@given(tiny_instances())
def test_exact_mode_with_a_joint_element_is_minimal(inst):
    _check_exact_is_minimal(inst, lambda grid, anchor, goal: _joint_elements(grid, anchor))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_exact_mode_with_a_joint_element_matches_label_search(seed):
    """The compiled search tabulates the joint element per motion class; the label search
    steps its incremental form (JointState). Same optimum, and the cost is the plan's risk."""
    from planners._labels import label_search

    rng = np.random.default_rng(seed)
    n = 9
    occ = rng.random((n, n)) < 0.25
    occ[0, 0] = occ[n - 1, n - 1] = False
    grid = risk.OccupancyGrid(occ)
    els = _joint_elements(grid, (0, 0))
    planner = ExactTetherPlanner(grid, els)
    fast = planner.plan((0, 0), (n - 1, n - 1))
    check_plan(fast, grid, els, (0, 0), (n - 1, n - 1))
    assert "distinct tether contact sequences" in fast.note  # the compiled path ran
    slow = label_search(planner.problem, (0, 0), (n - 1, n - 1), mode="exact")
    check_plan(slow, grid, els, (0, 0), (n - 1, n - 1))  # its cost (incremental form) == its risk (__call__)
    assert fast.risk == pytest.approx(slow.risk, abs=1e-12)
    # never worse than the path planned without the interaction, scored with it
    other = ExactTetherPlanner(grid, els[:2]).plan((0, 0), (n - 1, n - 1)).path
    assert fast.risk <= risk.path_risk(risk.risk_table(other, els)) + 1e-12


# -- the stop element and a joint element that reads the stop flag ---------------------------
def _stop_interaction(x):
    """Like _interaction, plus a stop at the goal that is risky near a wall (7th column)."""
    return _interaction(x[:, :6]) + 0.2 * x[:, 6] * (x[:, 0] < 1.5)


def _stop_elements(grid, anchor, goal):
    ctx = risk.FeatureContext(grid, anchor=anchor)
    stop = risk.StopElement(ctx, goal, lambda f: 0.002 + 0.1 * np.asarray(f))
    return (risk.paper_elements(ctx, names=("distance", "turn"))
            + [stop, risk.JointFeatureElement(ctx, _stop_interaction, goal=goal)])


@SETTINGS
@given(tiny_instances())
def test_exact_mode_with_the_stop_element_is_minimal(inst):
    _check_exact_is_minimal(inst, _stop_elements)


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_exact_mode_with_the_stop_flag_matches_label_search(seed):
    """The compiled search puts the stop flag into the joint rows at the goal; the label
    search steps JointFeatureElement.value. Same optimum, cost == risk."""
    from planners._labels import label_search

    rng = np.random.default_rng(seed)
    n = 9
    occ = rng.random((n, n)) < 0.25
    occ[0, 0] = occ[n - 1, n - 1] = False
    grid, goal = risk.OccupancyGrid(occ), (n - 1, n - 1)
    els = _stop_elements(grid, (0, 0), goal)
    planner = ExactTetherPlanner(grid, els)
    fast = planner.plan((0, 0), goal)
    check_plan(fast, grid, els, (0, 0), goal)
    slow = label_search(planner.problem, (0, 0), goal, mode="exact")
    check_plan(slow, grid, els, (0, 0), goal)
    assert fast.risk == pytest.approx(slow.risk, abs=1e-12)
    # the flag is read: a joint element without it scores the same path lower
    flagless = els[:3] + [risk.JointFeatureElement(els[0].ctx, lambda x: _stop_interaction(np.column_stack([x, 0 * x[:, 0]])))]
    assert risk.path_risk(risk.risk_table(fast.path, flagless)) < fast.risk


def test_joint_element_bad_value_names_element_and_state(small):
    grid, _ = small
    ctx = risk.FeatureContext(grid, anchor=(0, 0))
    bad = risk.JointFeatureElement(ctx, lambda x: np.full(len(x), 1.5), name="joint_bad")
    with pytest.raises(ValueError, match="joint_bad"):
        ExactTetherPlanner(grid, [bad]).plan((0, 0), (4, 4))
    wrong = risk.JointFeatureElement(ctx, lambda x: np.zeros(1), name="joint_shape")
    with pytest.raises(ValueError, match="joint_shape.*shape"):
        wrong.state_risk(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="rows must have shape"):
        bad.state_risk(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="fn must be callable"):
        risk.JointFeatureElement(ctx, 3.0)
