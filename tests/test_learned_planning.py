"""Planning on the learned model (issue 29): the compiled tether step, the packed learned
elements of the exact search, and their agreement with the elements' own values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import risk
from planners import ExactTetherPlanner
from planners._exact_core import packed_cost
from risk.decomposed import DecomposedRisk, KnotCurve, PairFunction
from tests.test_decomposed import KNOTS, NAMES
from tests.test_planners import brute_min, check_plan

TETHER_PAIRS = (("distance", "tether_length"), ("tether_length", "tether_contacts"),
                ("visibility", "tether_contacts"), ("distance", "stop"), ("distance", "turn"))


def tether_model(seed=0, members=2, scale=0.3):
    """Curves and pairs with tether columns, large enough that the tether changes the plan."""
    rng = np.random.default_rng(seed)
    curves = [rng.uniform(0, scale, (members, len(KNOTS[n]))) for n in NAMES]
    pk = [(np.asarray(KNOTS[a]), np.asarray(KNOTS[b])) for a, b in TETHER_PAIRS]
    tabs = [rng.uniform(0, scale, (members, len(a), len(b))) for a, b in pk]
    return DecomposedRisk(NAMES, [KNOTS[n] for n in NAMES], curves, TETHER_PAIRS, pk, tabs).purified()


class _Opaque:
    """The same function without its type: the search cannot pack it and asks Python."""

    def __init__(self, f):
        self.f = f

    def __call__(self, x):
        return self.f(x)


def _unpacked(elements):
    out = []
    for e in elements:
        if isinstance(getattr(e, "curve", None), KnotCurve) and e.category == "traverse":
            e = type(e)(e.feature, e.ctx, curve=_Opaque(e.curve), name=e.name)
        elif isinstance(getattr(e, "fn", None), PairFunction):
            e = risk.JointFeatureElement(e.ctx, _Opaque(e.fn), name=e.name, goal=e.goal, columns=e.columns,
                                         bend=e.bend)
        out.append(e)
    return out


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=40, deadline=None)
def test_packed_cost_is_the_elements_own_cost(seed):
    """What the compiled search adds for a packed curve or pair is -log(1 - r) of the
    element's own value, on rows inside and outside the knots."""
    rng = np.random.default_rng(seed)
    m = tether_model(seed=int(rng.integers(1000)))
    mean = m.mean()
    x = np.column_stack([rng.uniform(-0.5, 3, 30), rng.uniform(-0.2, 1.2, 30), rng.uniform(0, 2, 30),
                         rng.uniform(0, 3.5, 30), rng.uniform(-1, 8, 30), rng.integers(0, 4, 30),
                         rng.integers(0, 2, 30)]).astype(float)
    for name in mean.pair_names:
        f = mean.pair_fn(name, 7)
        pk = (np.array([f.cols]), f.knots_a[None], np.array([len(f.knots_a)]), f.knots_b[None],
              np.array([len(f.knots_b)]), f.table[None])
        got = np.array([packed_cost(row, *pk) for row in x])
        np.testing.assert_allclose(got, -np.log1p(-f(x)), rtol=0, atol=1e-15)
    for col, name in ((4, "tether_length"), (5, "tether_contacts")):
        c = mean.curve(name)
        pk = (np.array([[col, -1]]), c.knots[None], np.array([len(c.knots)]), c.knots[None, :1], np.array([1]),
              c.hazards[None, :, None])
        got = np.array([packed_cost(row, *pk) for row in x])
        np.testing.assert_allclose(got, -np.log1p(-c(x[:, col])), rtol=0, atol=1e-15)


def test_exact_search_on_learned_tether_pairs_is_the_brute_force_minimum():
    """Curves and pairs that read the tether length and contacts (packed, evaluated in the
    compiled search): the exact planner's risk is the brute-force minimum, and equals the
    plan of the same elements left to Python."""
    seen_wraps = sum(int(risk.path_features(ctx, plan.path)[:, 5].max() > 0 or "1 distinct" not in plan.note)
                     for ctx, plan in exact_against_brute_force(tether_model, seed=11, instances=8))
    assert seen_wraps, "no instance made the tether wrap: the test checks nothing about contacts"


def exact_against_brute_force(make_model, seed: int, instances: int):
    """On random 4 x 4 grids, the exact plan on ``make_model(seed=i)``'s elements is the
    brute-force minimum and equals the plan of the same elements left to Python; yields
    (ctx, plan) of each instance with a path, for the caller's check that it tested something."""
    rng = np.random.default_rng(seed)
    for trial in range(instances):
        m = make_model(seed=trial)
        occ = rng.random((4, 4)) < 0.3
        occ[0, 0] = occ[3, 3] = False
        grid = risk.OccupancyGrid(occ)
        ctx = risk.FeatureContext(grid, anchor=(0.0, 0.0))
        els = m.elements(ctx, goal=(3, 3))
        best = brute_min(grid, els, (0, 0), (3, 3), 4)
        if best is None:
            continue
        plan = ExactTetherPlanner(grid, els, 4).plan((0, 0), (3, 3))
        check_plan(plan, grid, els, (0, 0), (3, 3))
        assert plan.risk == pytest.approx(best, abs=1e-12)
        slow = ExactTetherPlanner(grid, _unpacked(els), 4).plan((0, 0), (3, 3))
        assert slow.risk == pytest.approx(plan.risk, abs=1e-12)
        yield ctx, plan


def pillar_plans(model):
    """(grid, elements, plan) of ``model`` in a 3D scene with pillars, (0, 0, 0) to (6, 6, 0),
    26-connected, after checking that the packed search and the Python-row search (the same
    elements, unpackable) find the same risk."""
    occ = np.zeros((7, 7, 3), bool)
    occ[2, 1:6, :2] = True
    occ[4, 0:4, :] = True
    occ[4, 5:7, 1:] = True
    grid = risk.OccupancyGrid(occ)
    ctx = risk.FeatureContext(grid, anchor=(0.0, 0.0, 0.0))
    els = model.elements(ctx, goal=(6, 6, 0))
    fast = ExactTetherPlanner(grid, els, 26).plan((0, 0, 0), (6, 6, 0))
    slow = ExactTetherPlanner(grid, _unpacked(els), 26).plan((0, 0, 0), (6, 6, 0))
    check_plan(fast, grid, els, (0, 0, 0), (6, 6, 0))
    assert fast.risk == pytest.approx(slow.risk, abs=1e-12)
    return grid, els, fast


def test_packed_and_python_rows_agree_in_3d_with_many_contact_sequences():
    """A 3D scene with pillars: the packed search and the Python-row search find the same
    risk, and the search met several contact sequences."""
    grid, els, fast = pillar_plans(tether_model(seed=3, scale=0.05))
    assert int(fast.note.rsplit("; ", 1)[1].split()[0]) > 1
    # the first search packed every learned element, the second none of the tether ones
    from planners._problem import Problem
    from planners.exact_tether import _fast_tether, _TetherSearch

    for e, packed in ((els, True), (_unpacked(els), False)):
        prob = Problem(grid, e, 26)
        search = _TetherSearch(prob, _fast_tether(prob))
        assert search.py_rows is not packed and len(search.pk_cols) == (5 if packed else 0)  # 2 curves + 3 tether pairs


def test_compiled_tether_step_is_the_tether_of_the_features():
    """risk.tether.tether_step (what the search calls) gives the contacts TautTether.step
    gives along random walks, which path_features reads."""
    from risk.grid import neighbour_moves
    from risk.tether import TautTether, tether_step

    occ = np.zeros((9, 9, 4), bool)
    occ[3, 2:7, :3] = True
    occ[6, 0:5, :] = True
    grid = risk.OccupancyGrid(occ)
    t = TautTether(grid, anchor=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    moves = neighbour_moves(3, 26)
    wraps = 0
    for _ in range(30):
        c = (0, 0, 0)
        s = t.start(c)
        for _ in range(25):
            nxt = [tuple(np.add(c, mv)) for mv in moves if grid.is_viable(np.add(c, mv))]
            new = nxt[rng.integers(len(nxt))]
            cont = np.array(s.contacts, float).reshape(len(s.contacts), 3)
            arr, fl, status, _ = tether_step(grid._occ3, np.zeros(3), cont, s.fixed_length, np.array(c, float),
                                             np.array(new, float), t.step_size, t.max_contacts)
            s = t.step(s, new)
            assert status == 0 and tuple(map(tuple, arr.tolist())) == s.contacts and fl == s.fixed_length
            wraps += s.n_contacts > 0
            c = new
    assert wraps > 20


# -- the A* bound over the tether ---------------------------------------------------------------
def _search(grid, els, connectivity):
    from planners._problem import Problem
    from planners.exact_tether import _fast_tether, _TetherSearch

    prob = Problem(grid, els, connectivity)
    return prob, _TetherSearch(prob, _fast_tether(prob))


def _walk(grid, moves, rng, steps):
    c = tuple(0 for _ in range(grid.ndim))
    out = [c]
    for _ in range(steps):
        nxt = [tuple(int(v) for v in np.add(c, mv)) for mv in moves if grid.is_viable(np.add(c, mv))]
        if not nxt:  # walled in
            break
        c = nxt[rng.integers(len(nxt))]
        out.append(c)
    return out


@given(st.integers(0, 2**31 - 1), st.booleans())
@settings(max_examples=30, deadline=None)
def test_tether_bound_is_below_every_state_a_walk_reaches(seed, three_d):
    """What the exact search's A* bound assumes holds on every state of random walks (2D
    8-connected, 3D 26-connected): the tether has at least ``least_contacts`` contacts at the
    cell, and the per-cell traverse bound (learned tether curves and pairs over the tether, at
    their least over the lengths and contacts the bounds allow) is at most the state's own
    cost of those elements."""
    from risk.grid import neighbour_moves

    rng = np.random.default_rng(seed)
    shape, conn = ((7, 7, 3), 26) if three_d else ((9, 9), 8)
    occ = rng.random(shape) < 0.3
    occ[(0,) * len(shape)] = False
    grid = risk.OccupancyGrid(occ)
    ctx = risk.FeatureContext(grid, anchor=(0.0,) * len(shape))
    goal = tuple(int(v) for v in np.argwhere(~occ)[-1])
    els = tether_model(seed=seed % 1000).elements(ctx, goal=goal)
    prob, search = _search(grid, els, conn)
    least, bound = search.least_contacts(), search.traverse_bound()
    bounded = [k for k, e in enumerate(els) if "tether" in e.name and not {"turn", "action_length"} & set(e.name.split(":"))]
    moves = neighbour_moves(len(shape), conn)
    for _ in range(4):
        walk = _walk(grid, moves, rng, 30)
        idx = [prob.flat(c) for c in walk]
        contacts = risk.path_features(ctx, walk)[:, 5]
        assert (contacts >= least[idx]).all()
        cost = -np.log1p(-risk.risk_table(walk, els)[:, bounded]).sum(axis=1)
        assert (cost >= bound[idx] - 1e-12).all()


def test_least_contacts_is_one_behind_a_wall_and_zero_in_sight(monkeypatch):
    """A wall between the anchor and the far side: the cells behind it need a contact, those
    the anchor sees do not, and the traverse bound behind the wall is above the bound that
    assumes no contact (the hand-set contacts curve rises with contacts)."""
    occ = np.zeros((7, 7), bool)
    occ[3, 0:5] = True  # a wall from the anchor's side, open at y = 5, 6
    grid = risk.OccupancyGrid(occ)
    ctx = risk.FeatureContext(grid, anchor=(0.0, 0.0))
    prob, search = _search(grid, risk.paper_elements(ctx), 8)
    least = search.least_contacts()
    assert least[prob.flat((6, 0))] == 1.0 and least[prob.flat((5, 1))] == 1.0
    assert least[prob.flat((2, 2))] == 0.0 and least[prob.flat((0, 6))] == 0.0
    assert least[prob.flat((3, 0))] == 0.0  # occupied: no state there
    bound = search.traverse_bound()
    monkeypatch.setattr(search, "least_contacts", lambda: np.zeros_like(least))
    assumed_none = search.traverse_bound()
    assert (bound >= assumed_none).all() and (bound > assumed_none + 1e-6)[least > 0].any()


@given(st.lists(st.tuples(st.integers(0, 2**50), st.integers(0, 2**40)), max_size=300))
@settings(max_examples=40, deadline=None)
def test_open_addressing_map_is_a_dict(items):
    """The search's int64 -> int64 tables (contact transitions) behave as a dict through
    overwrites and growth: every key's last value, -1 for a key never put."""
    from planners._exact_core import _map_get, _map_grown, _map_new, _map_put

    keys, vals = _map_new(4)
    ref: dict = {}
    for k, v in items:
        assert _map_put(keys, vals, k, v) == (k not in ref)
        ref[k] = v
        if 2 * len(ref) > keys.shape[0]:
            keys, vals = _map_grown(keys, vals)
    assert all(_map_get(keys, vals, k) == v for k, v in ref.items())
    assert _map_get(keys, vals, 2**51) == -1


# -- pessimism (kappa) -------------------------------------------------------------------------
def test_pessimistic_model_is_the_mean_at_kappa_zero_and_grows_with_kappa():
    m = tether_model(seed=2, members=5)
    rows = np.random.default_rng(0).uniform(0, 3, (40, len(NAMES)))
    rows[:, -1] = rows[:, -1] > 2
    assert m.pessimistic(0.0) is m.mean()
    r0 = m.mean().risk(rows).sum(-1)
    r1, r2 = (m.pessimistic(k).risk(rows).sum(-1) for k in (1.0, 2.0))
    assert (r1 >= r0 - 1e-12).all() and (r2 >= r1 - 1e-12).all() and (r2 > r0).any()
    # on states at knots (interpolation exact there): each element's hazard is the members'
    # mean + kappa * std (ddof 1), and purifying the upper model kept the state totals
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.choice(KNOTS[n], 50) for n in NAMES]).astype(float)
    mh = m.member_hazards(x)
    want = (mh.mean(0) + 1.5 * mh.std(0, ddof=1)).sum(-1)
    np.testing.assert_allclose(m.pessimistic(1.5).hazards(x).sum(-1), want, rtol=1e-12, atol=1e-12)
    assert m.member(0).pessimistic(3.0).risk(rows).sum() == pytest.approx(m.member(0).risk(rows).sum())


@pytest.mark.parametrize("kappa", [-0.1, float("nan"), float("inf"), "much"])
def test_bad_kappa_is_refused_by_name(kappa):
    from training import config as C
    from training.evaluate import EvalConfig

    with pytest.raises(ValueError, match="kappa"):
        tether_model().elements(risk.FeatureContext(risk.OccupancyGrid(np.zeros((3, 3), bool))), goal=(2, 2),
                                kappa=kappa)
    with pytest.raises(C.ConfigError, match="planner.kappa"):
        C.load(EvalConfig, None, {"planner": {"kappa": kappa}})


def test_black_box_model_refuses_pessimism():
    from risk.learned import LearnedRisk

    ctx = risk.FeatureContext(risk.OccupancyGrid(np.zeros((3, 3), bool)))
    with pytest.raises(ValueError, match="no ensemble"):
        LearnedRisk(risk.FEATURE_NAMES).elements(ctx, kappa=1.0)


def test_pessimistic_plan_minimises_the_upper_risk():
    """The plan on the upper model is the brute-force minimum of the upper risk, and its
    upper risk is at least its mean risk."""
    m = tether_model(seed=7, members=4)
    occ = np.zeros((4, 4), bool)
    occ[1, 0:3] = occ[2, 2] = True  # a wall the tether wraps
    grid = risk.OccupancyGrid(occ)
    ctx = risk.FeatureContext(grid, anchor=(0.0, 0.0))
    up = m.elements(ctx, goal=(3, 3), kappa=2.0)
    best = brute_min(grid, up, (0, 0), (3, 3), 4)
    plan = ExactTetherPlanner(grid, up, 4).plan((0, 0), (3, 3))
    assert plan.risk == pytest.approx(best, abs=1e-12)
    mean_risk = risk.path_risk(risk.risk_table(plan.path, m.elements(ctx, goal=(3, 3))))
    assert plan.risk >= mean_risk - 1e-12
