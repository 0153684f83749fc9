"""benchmarks/ece_floor.py: the ECE of an exactly calibrated model on a results file's design."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import ece_floor  # noqa: E402

from tests.test_decomposed import synthetic_model  # noqa: E402
from training.metrics import ece_null  # noqa: E402


def _metrics(tmp_path, r, n, observed, phi) -> Path:
    f = tmp_path / "metrics.json"
    f.write_text(json.dumps({"ece": observed, "dispersion": phi,
                             "held_out_paths": {str(i): {"predicted": a, "trials": b} for i, (a, b) in enumerate(zip(r, n))}}))
    return f


def test_reads_both_kinds_and_matches_the_library(tmp_path, capsys):
    rng = np.random.default_rng(0)
    r, n = rng.uniform(0.05, 0.95, 20).tolist(), [50] * 20
    m = _metrics(tmp_path, r, n, 0.06, 0.1)
    model = synthetic_model(seed=1, members=2)
    model.dispersion = 0.1
    model.save(tmp_path / "m.pt")
    t = tmp_path / "transfer.json"
    t.write_text(json.dumps({"model": str(tmp_path / "m.pt"), "learned": {"ece": 0.06},
                             "per_path": [{"predicted": a, "trials": b} for a, b in zip(r, n)]}))
    a, b = ece_floor.main([str(m), str(t), "--design", "40x10", "--draws", "500"])
    want = ece_null(r, n, 0.1, 0.06, draws=500, seed=0)
    assert a["over_dispersed"] == want == b["over_dispersed"]  # the same design, the same phi, either file
    assert a["binomial"]["median"] < a["over_dispersed"]["median"]
    assert a["design_40x10"]["draws"] == 500 and "p_value" not in a["design_40x10"]
    assert len(capsys.readouterr().out.strip().splitlines()) == 2  # one JSON line per file


def test_bad_input_is_one_clear_error(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a readable JSON results file"):
        ece_floor.main([str(bad)])
    bad.write_text(json.dumps({"ece": 0.1}))
    with pytest.raises(ValueError, match="not a metrics.json of fit_risk.py or a transfer.json"):
        ece_floor.main([str(bad)])
    m = _metrics(tmp_path, [0.5], [10], 0.1, 0.1)
    for args in (["--design", "10"], ["--design", "0x5"], ["--draws", "0"]):
        with pytest.raises(SystemExit):
            ece_floor.main([str(m), *args])
