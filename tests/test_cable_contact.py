"""benchmarks/cable_contact.py: per state of a planned path, the cable's contact share against the feature."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import cable_contact  # noqa: E402

import envs  # noqa: E402
import risk  # noqa: E402


def test_states_account_for_every_trial_and_the_feature_is_the_paths():
    out = cable_contact.main(["--task", "green", "--method", "shortest", "--trials", "3"], progress=False)
    st = out["states"]
    scene = envs.Scene(envs.load_config())
    path = np.array([s["cell"] for s in st])
    assert tuple(path[0]) == scene.start_cell and tuple(path[-1]) == scene.viewpoint_cells["green"]
    feats = risk.path_features(scene.feature_context, path)
    assert [s["contacts_feature"] for s in st] == feats[:, 5].astype(int).tolist()
    assert st[0]["reached"] == 3 and st[0]["touch_share"] is None  # the hover has no move
    for a, b in zip(st, st[1:]):  # a trial reaches the next state unless it failed at this one
        assert b["reached"] == a["reached"] - a["failed"]
    assert sum(s["failed"] for s in st) == round(out["observed_failure"] * 3)
    assert all(s["failed"] == sum(s["reasons"].values()) for s in st)
    shares = [s["touch_share"] for s in st[1:] if s["reached"]]
    assert shares and all(0.0 <= v <= 1.0 for v in shares)
    # the same seeds, the same flights
    again = cable_contact.main(["--task", "green", "--method", "shortest", "--trials", "3"], progress=False)
    assert again == out


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="unknown task 'blue'"):
        cable_contact.main(["--task", "blue", "--method", "shortest", "--trials", "1"], progress=False)
    with pytest.raises(SystemExit):
        cable_contact.parse(["--trials", "0"])
    with pytest.raises(SystemExit):
        cable_contact.parse(["--method", "rl"])


def test_scoring_model_gives_each_state_its_risk_and_they_make_the_paths(tmp_path):
    from tests.test_decomposed import synthetic_model

    model = synthetic_model(seed=3, members=2)
    f = tmp_path / "model.pt"
    model.save(f)
    args = ["--task", "green", "--method", "shortest", "--trials", "2"]
    plain = cable_contact.main(args, progress=False)
    assert "predicted" not in plain and all("predicted" not in s for s in plain["states"])
    out = cable_contact.main([*args, "--score", str(f)], progress=False)
    st = out["states"]
    scene = envs.Scene(envs.load_config())
    path = np.array([s["cell"] for s in st])
    r = model.risk(model.rows(scene.feature_context, path))
    assert [s["predicted"] for s in st] == pytest.approx((1 - np.prod(1 - r, axis=1)).tolist(), abs=1e-12)
    assert out["predicted"] == pytest.approx(1 - np.prod([1 - s["predicted"] for s in st]), abs=1e-12)
    for s, row in zip(st, r):
        assert set(s["elements"]) == {n for n, v in zip(model.element_names, row) if v >= 0.005}
    # the flights do not depend on the scoring model
    assert [(s["reached"], s["failed"]) for s in st] == [(s["reached"], s["failed"]) for s in plain["states"]]
    with pytest.raises(ValueError, match="nothing.pt"):
        cable_contact.main([*args, "--score", str(tmp_path / "nothing.pt")], progress=False)
