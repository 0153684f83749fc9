"""Eq. 1-3 and the paper's Tables I and II."""

import numpy as np
import pytest

from risk import RiskReport, additive_risk, path_risk, state_risk
from risk.paper import GREEN_PATH, GREEN_STATE, PAPER_COLUMNS, RED_PATH, RED_STATE


def test_paper_table_path_risks():
    assert round(path_risk(RED_PATH), 3) == 0.714
    assert round(path_risk(GREEN_PATH), 3) == 0.575


@pytest.mark.parametrize("table,state", [(RED_PATH, RED_STATE), (GREEN_PATH, GREEN_STATE)])
def test_paper_state_column(table, state):
    np.testing.assert_array_equal(np.round(state_risk(table), 2), state)


def test_additive_prefers_red_path_as_the_paper_says():
    # Sec. V.B: the additive (state-only) representation ranks the paths the other way
    # round for locale risks: red keeps lower distance/visibility risk.
    locale = slice(0, 2)
    red_mean = additive_risk(RED_PATH[:, locale]) / len(RED_PATH)
    green_mean = additive_risk(GREEN_PATH[:, locale]) / len(GREEN_PATH)
    assert red_mean < green_mean
    assert path_risk(GREEN_PATH) < path_risk(RED_PATH)


def test_eq3_matches_direct_product():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 0.3, size=(20, 4))
    assert path_risk(t) == pytest.approx(1 - np.prod(1 - t), rel=1e-12)
    np.testing.assert_allclose(state_risk(t), 1 - np.prod(1 - t, axis=1), rtol=1e-12)
    assert additive_risk(t) == pytest.approx(t.sum())


def test_log1p_keeps_precision_for_tiny_risks():
    # 1e6 states of r = 1e-12: naive 1 - prod(1 - r) loses everything to rounding.
    t = np.full((1_000_000, 1), 1e-12)
    assert path_risk(t) == pytest.approx(1e-6, rel=1e-6)
    assert state_risk(t[:3])[0] == pytest.approx(1e-12, rel=1e-9)


def test_path_risk_is_monotone_in_every_entry():
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 0.5, size=(6, 3))
    base = path_risk(t)
    t2 = t.copy()
    t2[3, 1] += 0.1
    assert path_risk(t2) > base


@pytest.mark.parametrize("bad", [np.nan, 1.0, -0.1, 1.5, np.inf])
def test_bad_values_name_state_and_element(bad):
    t = np.full((4, 3), 0.1)
    t[2, 1] = bad
    with pytest.raises(ValueError, match=r"state 2") as e:
        RiskReport.from_table(t, ["a", "b", "c"])
    assert "'b'" in str(e.value)
    for f in (path_risk, state_risk, additive_risk):
        with pytest.raises(ValueError, match="state 2"):
            f(t)


def test_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        path_risk(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="shape"):
        path_risk(np.zeros((0, 3)))


def test_report_text_has_paper_columns():
    rep = RiskReport.from_table(RED_PATH, PAPER_COLUMNS)
    text = rep.to_text()
    assert "State" in text and "Cont. #" in text
    assert "0.714" in text
    assert text.splitlines()[2].split()[-1] == "0.04"
    assert rep.as_array().shape == (11, 7)
