"""The tether-bend element (``risk.features.TETHER_BEND``): the feature, its elements, the
exact planner's packed and Python rows against brute force, and the fit's config."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import risk
from planners._exact_core import bend_row, packed_cost
from risk.decomposed import DecomposedRisk
from risk.features import TETHER_BEND, feature_rows, tether_bend_column
from risk.grid import neighbour_moves
from risk.tether import fixed_bend, vertex_angle
from tests.test_decomposed import KNOTS
from tests.test_learned_planning import _search, _walk, exact_against_brute_force, pillar_plans

NAMES = (*risk.FEATURE_NAMES, "stop", TETHER_BEND)
BEND_KNOTS = {**KNOTS, TETHER_BEND: [0.0, 0.5, 1.5, 3.2]}
# a packed pair (distance, bend), a bend x move pair (Python rows per motion class), a bend x
# stop pair (packed with the goal) and a tether pair without the bend (packed as before)
BEND_PAIRS = (("distance", TETHER_BEND), ("turn", TETHER_BEND), ("stop", TETHER_BEND),
              ("tether_length", "tether_contacts"))


def bend_model(seed=0, members=2, scale=0.3):
    rng = np.random.default_rng(seed)
    curves = [rng.uniform(0, scale, (members, len(BEND_KNOTS[n]))) for n in NAMES]
    curves[NAMES.index(TETHER_BEND)] *= 3  # the bend matters enough to change plans
    pk = [(np.asarray(BEND_KNOTS[a]), np.asarray(BEND_KNOTS[b])) for a, b in BEND_PAIRS]
    tabs = [rng.uniform(0, scale, (members, len(a), len(b))) for a, b in pk]
    return DecomposedRisk(NAMES, [BEND_KNOTS[n] for n in NAMES], curves, BEND_PAIRS, pk, tabs).purified()


def _polyline_bend(points) -> float:
    """Sum of the turning angles of a polyline, from scratch."""
    total = 0.0
    for a, b, c in zip(points[:-2], points[1:-1], points[2:]):
        u, v = np.subtract(b, a), np.subtract(c, b)
        total += np.arccos(np.clip(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)), -1, 1))
    return float(total)


def _wall_scene():
    occ = np.zeros((12, 12), bool)
    occ[4, 0:8] = True  # a wall the tether wraps round its end
    occ[8, 4:12] = True  # and a second, the other way
    grid = risk.OccupancyGrid(occ)
    return grid, risk.FeatureContext(grid, anchor=(0.0, 0.0))


def _zigzag():
    return [(0, c) for c in range(0, 10)] + [(r, 9) for r in range(1, 8)] + [(7, c) for c in range(8, 1, -1)] \
        + [(r, 2) for r in range(8, 12)] + [(11, c) for c in range(3, 12)]


def test_bend_is_the_polyline_turning_and_splits_into_fixed_and_last():
    grid, ctx = _wall_scene()
    t = ctx.tether
    states = t.run(_zigzag())
    assert max(s.n_contacts for s in states) >= 2, "the path must wrap two edges"
    for s in states:
        poly = t.polyline(s)
        assert t.bend(s) == pytest.approx(_polyline_bend(poly), abs=1e-12)
        if s.n_contacts:
            cont = np.array(s.contacts)
            prev = np.asarray(t.anchor) if s.n_contacts == 1 else cont[-2]
            assert fixed_bend(np.asarray(t.anchor), cont) + vertex_angle(prev, cont[-1], np.asarray(s.position, float)) \
                == t.bend(s)
        else:
            assert t.bend(s) == 0.0
    assert vertex_angle(np.zeros(2), np.zeros(2), np.ones(2)) == 0.0  # a zero-length side bends 0


def test_bend_column_and_feature_rows():
    grid, ctx = _wall_scene()
    path = np.array(_zigzag())
    col = tether_bend_column(ctx, path)
    np.testing.assert_array_equal(col, [ctx.tether.bend(s) for s in ctx.tether.run(path)])
    assert col[0] == 0.0 and col.max() > np.pi / 2
    rows = feature_rows(ctx, path, ("turn", TETHER_BEND, "stop"))
    np.testing.assert_array_equal(rows[:, 1], col)
    np.testing.assert_array_equal(rows[:, 0], risk.path_features(ctx, path)[:, 3])
    with pytest.raises(ValueError, match="needs the scene.*tether bend"):
        feature_rows(None, path, (TETHER_BEND,), risk.path_features(ctx, path))


def test_bend_row_of_the_planner_is_the_tether_bend():
    """What the exact search computes per (contact sequence, cell) is TautTether.bend."""
    grid, ctx = _wall_scene()
    t = ctx.tether
    cells = np.argwhere(~grid.occupied).astype(float)
    seen = 0
    for s in t.run(_zigzag()):
        cont = np.array(s.contacts, float).reshape(s.n_contacts, 2)
        row = bend_row(cells, np.asarray(t.anchor), cont)
        i = int(np.flatnonzero((cells == np.asarray(s.position)).all(axis=1))[0])
        assert row[i] == t.bend(s)
        seen += s.n_contacts > 0
    assert seen > 10


def test_bend_elements_agree_with_the_model_rows():
    """The model's planner elements (a TraverseFeatureElement for the curve, 8-column joint
    elements for the pairs) give the model's own risk table on a wrapping path, by
    ``__call__`` and by the incremental form."""
    grid, ctx = _wall_scene()
    path = np.array(_zigzag())
    m = bend_model(seed=1)
    els = m.elements(ctx, goal=tuple(path[-1]))
    assert [e.name for e in els] == list(m.element_names)
    bend_el = els[NAMES.index(TETHER_BEND)]
    assert isinstance(bend_el, risk.TraverseFeatureElement) and bend_el.category == "traverse"
    assert all(e.width == 8 for e in els if isinstance(e, risk.JointFeatureElement))
    want = m.risk(m.rows(ctx, path))
    np.testing.assert_allclose(risk.risk_table(path, els), want, rtol=0, atol=1e-12)
    for k, e in enumerate(els):
        if e.category != "traverse":
            continue
        st_ = e.initial(path[0])
        got = [e.value(st_)]
        for c in path[1:]:
            st_ = e.advance(st_, c)
            got.append(e.value(st_))
        np.testing.assert_allclose(got, want[:, k], rtol=0, atol=1e-12)


def test_bend_element_needs_its_curve_and_joint_rows_have_eight_columns():
    grid, ctx = _wall_scene()
    with pytest.raises(ValueError, match="no default curve"):
        risk.TraverseFeatureElement(TETHER_BEND, ctx)
    with pytest.raises(ValueError, match="unknown feature 'tether_bend'"):
        risk.LocaleFeatureElement(TETHER_BEND, ctx, curve=lambda x: 0 * x)
    e = risk.JointFeatureElement(ctx, lambda x: 0.1 * np.ones(len(x)), name="j", columns=(0, 7), bend=True)
    assert e.width == 8
    with pytest.raises(ValueError, match=r"shape \(n, 8\)"):
        e.state_risk(np.zeros((2, 7)))


def test_packed_bend_cost_is_the_elements_own_cost():
    rng = np.random.default_rng(0)
    mean = bend_model(seed=2).mean()
    x = np.column_stack([rng.uniform(-0.5, 3, 40), rng.uniform(-0.2, 1.2, 40), rng.uniform(0, 2, 40),
                         rng.uniform(0, 3.5, 40), rng.uniform(-1, 8, 40), rng.integers(0, 4, 40),
                         rng.integers(0, 2, 40), rng.uniform(-0.5, 4, 40)]).astype(float)
    for name in ("distance:tether_bend", "stop:tether_bend"):
        f = mean.pair_fn(name, 8)
        assert 7 in f.cols
        pk = (np.array([f.cols]), f.knots_a[None], np.array([len(f.knots_a)]), f.knots_b[None],
              np.array([len(f.knots_b)]), f.table[None])
        np.testing.assert_allclose([packed_cost(r, *pk) for r in x], -np.log1p(-f(x)), rtol=0, atol=1e-15)
    c = mean.curve(TETHER_BEND)
    pk = (np.array([[7, -1]]), c.knots[None], np.array([len(c.knots)]), c.knots[None, :1], np.array([1]),
          c.hazards[None, :, None])
    np.testing.assert_allclose([packed_cost(r, *pk) for r in x], -np.log1p(-c(x[:, 7])), rtol=0, atol=1e-15)


def test_exact_search_with_the_bend_is_the_brute_force_minimum():
    """Curves and pairs over the bend, packed and left to Python: the exact planner's risk
    is the brute-force minimum, and both searches agree."""
    bent = sum(int(tether_bend_column(ctx, plan.path).max() > 0)
               for ctx, plan in exact_against_brute_force(bend_model, seed=5, instances=10))
    assert bent, "no plan bent the tether: the test checks nothing about the bend"


def test_packed_and_python_rows_agree_in_3d_with_the_bend():
    grid, els, _ = pillar_plans(bend_model(seed=3, scale=0.05))
    prob, search = _search(grid, els, 26)
    # packed: 3 tether curves (length, contacts, bend) + distance:bend, stop:bend, length:contacts
    assert len(search.pk_cols) == 6 and search.py_rows  # turn:bend is left to Python rows


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=20, deadline=None)
def test_tether_bound_with_the_bend_is_below_every_walk(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((9, 9)) < 0.3
    occ[0, 0] = False
    grid = risk.OccupancyGrid(occ)
    ctx = risk.FeatureContext(grid, anchor=(0.0, 0.0))
    goal = tuple(int(v) for v in np.argwhere(~occ)[-1])
    els = bend_model(seed=seed % 1000).elements(ctx, goal=goal)
    prob, search = _search(grid, els, 8)
    bound = search.traverse_bound()
    bounded = [k for k, e in enumerate(els) if "tether" in e.name and not {"turn", "action_length"} & set(e.name.split(":"))]
    moves = neighbour_moves(2, 8)
    for _ in range(4):
        walk = _walk(grid, moves, rng, 30)
        idx = [prob.flat(c) for c in walk]
        cost = -np.log1p(-risk.risk_table(walk, els)[:, bounded]).sum(axis=1)
        assert (cost >= bound[idx] - 1e-12).all()


def test_fit_config_adds_the_bend_to_the_tether_cause_sets():
    from training import config as C
    from training.fit_risk import FitConfig

    cfg = C.load(FitConfig, None, {"model": {"interaction": "pairs", "stop": True, "tether_bend": True}})
    assert cfg.feature_names == NAMES
    causes = cfg.element_causes()
    assert TETHER_BEND in causes["tether_contact"] and TETHER_BEND in causes["loss_of_control"]
    assert TETHER_BEND not in causes["collision_wall"]
    with pytest.raises(C.ConfigError, match="model.tether_bend needs model.interaction: pairs"):
        C.load(FitConfig, None, {"model": {"interaction": "mlp", "tether_bend": True}})
    with pytest.raises(C.ConfigError, match="model.tether_bend must be true or false"):
        C.load(FitConfig, None, {"model": {"interaction": "pairs", "tether_bend": "yes"}})


def test_bend_model_file_round_trips_and_reports(tmp_path):
    grid, ctx = _wall_scene()
    m = bend_model(seed=4)
    m.save(tmp_path / "m.pt")
    back = DecomposedRisk.load(tmp_path / "m.pt")
    assert back.feature_names == NAMES and back.pair_names == m.pair_names
    path = np.array(_zigzag())
    np.testing.assert_array_equal(back.risk(back.rows(ctx, path)), m.risk(m.rows(ctx, path)))
    rep = risk.risk_report(path, m.elements(ctx, goal=tuple(path[-1])))
    assert rep.path_risk == pytest.approx(risk.path_risk(m.risk(m.rows(ctx, path))), abs=1e-12)


def test_every_feature_a_model_can_read_has_a_unit():
    from risk.features import EXTRA_FEATURES, EXTRA_UNITS

    assert set(EXTRA_UNITS) == set(EXTRA_FEATURES) and EXTRA_UNITS[TETHER_BEND] == "rad"
    assert set(risk.FEATURE_UNITS) == set(risk.FEATURE_NAMES)


def test_joint_row_layout_is_one_table():
    """Models, elements and the exact planner read the same columns: the six, stop, bend."""
    from planners.exact_tether import _TETHER_COLUMNS, _WIDTH
    from risk.elements import JOINT_COLUMNS, joint_width

    m = bend_model(seed=0)
    assert m.pair_columns("distance:tether_bend") == (0, 7) and m.pair_columns("stop:tether_bend") == (6, 7)
    assert _TETHER_COLUMNS == {"tether_length": 4, "tether_contacts": 5, TETHER_BEND: 7} and _WIDTH == 8
    assert [joint_width(g, b) for g in (False, True) for b in (False, True)] == [6, 8, 7, 8]
    assert list(JOINT_COLUMNS)[:6] == list(risk.FEATURE_NAMES)
    fw = DecomposedRisk((*risk.FEATURE_NAMES, "free_width"), [BEND_KNOTS[n] for n in risk.FEATURE_NAMES] + [[0.0, 1.0]],
                        [np.zeros((1, len(BEND_KNOTS[n]))) for n in risk.FEATURE_NAMES] + [np.zeros((1, 2))],
                        (("distance", "free_width"),), [(np.asarray(KNOTS["distance"]), np.array([0.0, 1.0]))],
                        [np.zeros((1, 4, 2))])
    with pytest.raises(ValueError, match="no joint element's row holds"):
        fw.pair_columns("distance:free_width")
