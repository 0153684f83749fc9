"""Risk element interface, built-in elements' fast forms, curves, the report."""

from pathlib import Path

import numpy as np
import pytest

import risk
from risk import (
    DEFAULT_CURVES,
    FeatureContext,
    LogisticCurve,
    OccupancyGrid,
    RiskElement,
    load_curves,
    neighbour_moves,
    paper_elements,
    path_risk,
    risk_report,
    risk_table,
)

ROOT = Path(__file__).resolve().parents[1]


def test_public_imports():
    from risk import RiskElement, additive_risk, path_risk, state_risk  # noqa: F401


@pytest.fixture
def scene():
    occ = np.zeros((10, 9), bool)
    occ[4:6, 3:6] = True
    occ[8, 0:3] = True
    g = OccupancyGrid(occ, resolution=0.5)
    return FeatureContext(g, camera=(0, 8), anchor=(0, 0))


PATH = [(0, 0), (1, 1), (2, 2), (3, 2), (3, 3), (3, 4), (3, 5), (3, 6), (4, 7), (5, 7), (6, 6), (7, 5)]


def test_paper_elements_meet_the_protocol(scene):
    els = paper_elements(scene)
    assert [e.name for e in els] == list(risk.FEATURE_NAMES)
    assert [e.category for e in els] == ["locale", "locale", "action", "action", "traverse", "traverse"]
    for e in els:
        assert isinstance(e, RiskElement)
        v = e(np.array(PATH))
        assert 0.0 <= v < 1.0


def test_table_matches_per_prefix_calls(scene):
    els = paper_elements(scene)
    t = risk_table(PATH, els)
    p = np.array(PATH)
    ref = np.array([[e(p[: i + 1]) for e in els] for i in range(len(p))])
    np.testing.assert_allclose(t, ref, rtol=1e-12)


def test_joint_element_table_is_its_per_prefix_calls(scene):
    """A joint element (with and without the stop flag) gets its table from one feature pass:
    the same values as calling it on each prefix, the stop flag only at the goal."""
    w = np.array([0.3, -0.2, 0.5, 0.1, 0.05, 0.4])

    def fn(x):
        z = x[:, :6] @ w + (0.7 * x[:, 6] if x.shape[1] == 7 else 0.0)
        return 0.5 / (1.0 + np.exp(-z))

    p = np.array(PATH)
    for goal in (None, PATH[-1], PATH[4]):
        e = risk.JointFeatureElement(scene, fn, name="j", goal=goal)
        ref = np.array([e(p[: i + 1]) for i in range(len(p))])
        np.testing.assert_array_equal(risk_table(PATH, [e])[:, 0], ref)
        if goal is not None:
            stop = [i for i, c in enumerate(PATH) if c == goal]
            base = risk.JointFeatureElement(scene, fn, name="j")
            diff = np.flatnonzero(risk_table(PATH, [e])[:, 0] != risk_table(PATH, [base])[:, 0])
            assert diff.tolist() == stop


@pytest.mark.parametrize("nd, conn", [(2, 8), (3, 26)])
def test_move_turns_is_turn_angle_of_every_move_pair(nd, conn):
    """The cached turn table is turn_angle of each (previous move, move), read-only, and the
    same array on the next call."""
    from risk.elements import move_turns
    from risk.features import turn_angle

    m = neighbour_moves(nd, conn).astype(float)
    t = move_turns(m)
    zero = np.zeros(nd)
    want = [[turn_angle(zero, m[p], m[p] + m[j]) for j in range(len(m))] for p in range(len(m))]
    np.testing.assert_array_equal(t, want)
    assert move_turns(m.copy()) is t and not t.flags.writeable
    assert t[0, 0] == 0.0 and np.isclose(t.max(), np.pi)


def test_locale_fast_form(scene):
    for e in paper_elements(scene, names=("distance", "visibility")):
        cr = e.cell_risk()
        for c in PATH:
            assert cr[c] == pytest.approx(e(np.array([c])))


def test_action_move_pair_table(scene):
    moves = neighbour_moves(2, 8)
    for e in paper_elements(scene, names=("action_length", "turn")):
        tab = e.move_pair_risk(moves)
        assert tab.shape == (9, 8)
        s = np.array([2, 7])  # all its neighbours are free
        for pj in range(8):
            for j in range(8):
                a, b = s - moves[pj], s
                c = b + moves[j]
                assert tab[pj, j] == pytest.approx(e(np.array([a, b, c])))
        for j in range(8):  # row C: no previous move (state s_1)
            assert tab[8, j] == pytest.approx(e(np.array([s, s + moves[j]])))


def test_action_element_reads_only_last_three_states(scene):
    e = paper_elements(scene, names=("turn",))[0]
    p = np.array(PATH)
    assert e(p) == e(p[-3:])


def test_traverse_incremental_form(scene):
    for e in paper_elements(scene, names=("tether_length", "tether_contacts")):
        st = e.initial(PATH[0])
        vals = [e.value(st)]
        for c in PATH[1:]:
            st = e.advance(st, c)
            vals.append(e.value(st))
        np.testing.assert_allclose(vals, risk_table(PATH, [e])[:, 0])


def test_custom_element_works_and_bad_values_are_named(scene):
    class Mud:
        name = "mud"
        category = "traverse"

        def __call__(self, history):
            return 0.01 * len(history)

    t = risk_table(PATH, [Mud()])
    np.testing.assert_allclose(t[:, 0], 0.01 * np.arange(1, len(PATH) + 1))

    class Broken(Mud):
        name = "broken"

        def __call__(self, history):
            return np.nan if len(history) == 4 else 0.1

    with pytest.raises(ValueError, match=r"'broken' at state 3"):
        risk_table(PATH, [Broken()])

    class TooBig(Mud):
        name = "too_big"

        def __call__(self, history):
            return 1.0

    with pytest.raises(ValueError, match=r"'too_big' at state 0"):
        risk_report(PATH, [TooBig()])

    class NoCategory:
        name = "x"
        category = "weather"

        def __call__(self, history):
            return 0.0

    with pytest.raises(ValueError, match="category"):
        risk_table(PATH, [NoCategory()])


def test_history_shape_errors(scene):
    e = paper_elements(scene)[0]
    with pytest.raises(ValueError, match="history"):
        e(np.array([1, 2]))
    with pytest.raises(ValueError, match="history"):
        e(np.zeros((2, 3), int))
    with pytest.raises(ValueError, match="outside"):
        e(np.array([[20, 0]]))


def test_curves_are_monotone_and_bounded():
    x = {
        "distance": np.linspace(0, 5, 200),
        "visibility": np.linspace(0, 1, 200),
        "action_length": np.linspace(0, 3, 200),
        "turn": np.linspace(0, np.pi, 200),
        "tether_length": np.linspace(0, 40, 200),
        "tether_contacts": np.arange(0, 6),
    }
    for name, c in DEFAULT_CURVES.items():
        r = c(x[name])
        assert np.all((r >= 0) & (r < 1))
        d = np.diff(r)
        if c.width > 0:
            assert np.all(d >= 0) and d.sum() > 0, name
        else:
            assert np.all(d <= 0) and d.sum() < 0, name


def test_bad_curves():
    with pytest.raises(ValueError, match="r_min < r_max"):
        LogisticCurve(0.2, 0.1, 0, 1)
    with pytest.raises(ValueError, match="r_max"):
        LogisticCurve(0.0, 1.0, 0, 1)
    with pytest.raises(ValueError, match="width"):
        LogisticCurve(0.0, 0.5, 0, 0)
    with pytest.raises(ValueError, match="midpoint"):
        LogisticCurve(0.0, 0.5, np.nan, 1)


def test_configs_yaml_equals_embedded_defaults():
    assert load_curves(ROOT / "configs" / "risk_curves.yaml") == DEFAULT_CURVES


def test_load_curves_errors(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("distance: {r_max: 1.5}\n")
    with pytest.raises(ValueError, match="distance"):
        load_curves(f)
    f.write_text("wind: {r_max: 0.5}\n")
    with pytest.raises(ValueError, match="unknown risk element 'wind'"):
        load_curves(f)
    f.write_text("turn: {slope: 0.5}\n")
    with pytest.raises(ValueError, match="slope"):
        load_curves(f)
    with pytest.raises(ValueError, match="does not exist"):
        load_curves(tmp_path / "missing.yaml")


def test_report_of_a_scene_path(scene):
    rep = risk_report(PATH, paper_elements(scene))
    assert rep.table.shape == (len(PATH), 6)
    assert rep.path_risk == pytest.approx(path_risk(rep.table))
    assert "tether_contacts" in str(rep)
