"""benchmarks/bench_decomposed_fit.py: the decomposed fit's time on a collection, and its step's cost."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_decomposed_fit  # noqa: E402

from risk.decomposed_fit import DecomposedFitConfig  # noqa: E402
from tests.test_decomposed import NAMES, planted  # noqa: E402


def test_the_dense_reference_computes_the_fits_loss():
    train, _ = planted(80, 6, 0)
    res = bench_decomposed_fit.step_seconds(train, NAMES, [("distance", "stop")], DecomposedFitConfig(members=3), steps=1)
    assert set(res) == {"sparse", "dense"}
    assert res["sparse"]["loss"] == pytest.approx(res["dense"]["loss"], rel=1e-12)
    assert res["sparse"]["loss"] > 0 and res["sparse"]["seconds"] > 0


def test_bad_input_is_named(tmp_path):
    with pytest.raises(ValueError, match="not a collection folder"):
        bench_decomposed_fit.main(["--trials", str(tmp_path)])
    with pytest.raises(ValueError, match="--dense-steps"):
        bench_decomposed_fit.main(["--trials", str(tmp_path), "--dense-steps", "-1"])
