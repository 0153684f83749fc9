"""benchmarks/curve_gain.py: each curve's validation gain and z in the curves-only model."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import curve_gain  # noqa: E402

from risk.decomposed_fit import DecomposedFitConfig  # noqa: E402
from tests.test_decomposed import NAMES, planted  # noqa: E402


def test_a_planted_curve_gains_and_a_feature_with_no_effect_does_not():
    train, _ = planted(300, 6, 0)
    val, _ = planted(150, 6, 1)
    res = curve_gain.curve_gains(train, val, NAMES, DecomposedFitConfig(members=1, max_steps=600))
    assert set(res) == set(NAMES)
    # the planted hazard reads distance and stop only: their curves carry it
    assert res["distance"]["gain"] > 0.01 and res["distance"]["z"] > 1.645
    assert res["stop"]["gain"] > 0.01 and res["stop"]["z"] > 1.645
    for name in ("visibility", "action_length", "turn"):
        assert res[name]["z"] < 1.645, name


def test_a_folder_without_a_collection_is_named(tmp_path):
    with pytest.raises(ValueError, match="not a collection folder"):
        curve_gain.main(["--trials", str(tmp_path)])
