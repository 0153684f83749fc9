"""The stop element (risk.features.STOP): the path's last state, where the UAV stops.

The planners see it through ``LearnedRisk.elements(ctx, goal)``: a locale element and a
joint head with the flag as a seventh column. Every form a planner uses (``cell_risk``, the
joint element's incremental ``value``, ``__call__`` on a history) must give what the model
gives on the path's feature rows, where the flag is 1 at the last state.
"""

import numpy as np
import pytest
import torch

import risk
from risk import (
    FEATURE_NAMES,
    FeatureContext,
    OccupancyGrid,
    StopElement,
    feature_rows,
    path_features,
    risk_table,
)
from risk.features import STOP, stop_column
from risk.learned import LearnedRisk

SEVEN = FEATURE_NAMES + (STOP,)


def _ctx():
    occ = np.zeros((7, 7), bool)
    occ[3, 1:4] = True
    return FeatureContext(OccupancyGrid(occ))


def _model(seed=0, interaction=True):
    torch.manual_seed(seed)
    m = LearnedRisk(SEVEN, interaction=interaction, mean=np.full(7, 0.3), std=np.full(7, 0.7))
    with torch.no_grad():  # random but moderate risks, the stop head clearly above the rest
        for p in m.parameters():
            p.normal_(0, 0.5)
        m.heads.b3.fill_(-3.0)
        m.heads.b3[SEVEN.index(STOP)] = 1.0
    m.eval()
    return m


def test_stop_column_and_feature_rows():
    ctx = _ctx()
    path = [(0, 0), (1, 1), (2, 2), (2, 3)]
    np.testing.assert_array_equal(stop_column(path), [0, 0, 0, 1])
    six = path_features(ctx, path)
    rows = feature_rows(ctx, path, SEVEN)
    np.testing.assert_array_equal(rows[:, :6], six)
    np.testing.assert_array_equal(rows[:, 6], [0, 0, 0, 1])
    # any order and subset; the stored features give the same rows without the scene
    np.testing.assert_array_equal(feature_rows(None, path, (STOP, "turn"), six), np.column_stack([rows[:, 6], six[:, 3]]))
    with pytest.raises(ValueError, match="unknown features"):
        feature_rows(ctx, path, ("speed",))
    with pytest.raises(ValueError, match="needs the scene"):
        feature_rows(None, path, SEVEN)
    with pytest.raises(ValueError, match="free width"):
        feature_rows(None, path, ("free_width",), six)
    with pytest.raises(ValueError, match="shape"):
        feature_rows(ctx, path, SEVEN, six[:2])


def test_stop_element_cell_risk_and_call():
    ctx = _ctx()
    curve = lambda x: 0.01 + 0.5 * np.asarray(x)  # noqa: E731
    e = StopElement(ctx, (5, 5), curve)
    assert e.category == "locale" and e.name == STOP
    risk.check_element(e)
    cr = e.cell_risk()
    assert cr.shape == ctx.grid.shape and cr[5, 5] == pytest.approx(0.51)
    assert np.count_nonzero(cr != pytest.approx(0.01)) == 1
    assert e([(4, 4), (5, 5)]) == pytest.approx(0.51) and e([(4, 4), (5, 4)]) == pytest.approx(0.01)
    with pytest.raises(ValueError):
        StopElement(ctx, (3, 2), curve)  # an occupied goal
    with pytest.raises(ValueError, match="callable"):
        StopElement(ctx, (5, 5), 0.3)


@pytest.mark.parametrize("interaction", [True, False])
def test_elements_match_the_models_rows_on_a_path(interaction):
    ctx, m = _ctx(), _model(interaction=interaction)
    path = np.array([[0, 0], [1, 1], [2, 2], [2, 3], [2, 4], [3, 5], [4, 5]])
    goal = tuple(path[-1])
    els = m.elements(ctx, goal=goal)
    assert [e.name for e in els] == list(m.element_names)
    want = m.risk(m.rows(ctx, path))
    np.testing.assert_allclose(risk_table(path, els), want, rtol=1e-6, atol=1e-9)
    # the planners' incremental forms: cell_risk for the locale element, initial/advance/value for the joint
    stop = els[SEVEN.index(STOP)]
    np.testing.assert_allclose([stop.cell_risk()[tuple(c)] for c in path], want[:, SEVEN.index(STOP)], rtol=1e-6)
    if interaction:
        j = els[-1]
        s = j.initial(path[0])
        vals = [j.value(s)]
        for c in path[1:]:
            s = j.advance(s, c)
            vals.append(j.value(s))
        np.testing.assert_allclose(vals, want[:, -1], rtol=1e-6, atol=1e-9)
        assert want[-1, -1] != pytest.approx(m.risk(m.rows(ctx, path[:-1]))[-1, -1])  # the flag matters


def test_planner_cost_is_the_models_path_risk():
    from planners import RiskAwarePlanner

    ctx, m = _ctx(), _model(3)
    start, goal = (0, 0), (6, 2)
    els = m.elements(ctx, goal=goal)
    plan = RiskAwarePlanner(ctx.grid, els, connectivity=8, traverse="exact").plan(start, goal)
    assert tuple(plan.path[-1]) == goal
    assert plan.risk == pytest.approx(risk.path_risk(m.risk(m.rows(ctx, plan.path))), rel=1e-6)


def test_elements_need_the_goal_and_files_round_trip(tmp_path):
    ctx, m = _ctx(), _model()
    with pytest.raises(ValueError, match="needs the task's goal"):
        m.elements(ctx)
    f = tmp_path / "m.pt"
    m.save(f)
    m2 = LearnedRisk.load(f)
    assert m2.feature_names == SEVEN and m2.interaction
    path = [(0, 0), (1, 1), (2, 2)]
    np.testing.assert_array_equal(m2.risk(m2.rows(ctx, path)), m.risk(m.rows(ctx, path)))
    with pytest.raises(ValueError, match="no planner element"):
        LearnedRisk(SEVEN[:6] + ("free_width",)).elements(ctx, goal=(6, 6))
    with pytest.raises(ValueError, match="interaction head needs the six features"):
        LearnedRisk((STOP,) + FEATURE_NAMES, interaction=True)
