"""benchmarks/attribution.py: the ablation's families scored by a model (issue 28)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import attribution  # noqa: E402

from tests.test_decomposed import synthetic_model  # noqa: E402


def _ablation(tmp_path, rates: dict) -> Path:
    prof = {fam: {lab: {"rate": r, "ci95": [max(0.0, r - 0.05), min(1.0, r + 0.05)], "trials": 60}
                  for lab, r in levels.items()} for fam, levels in rates.items()}
    f = tmp_path / "ablation.json"
    f.write_text(json.dumps({"settings": {"all_on": {"profile": prof}}}))
    return f


def test_attribution_scores_every_family_and_names_a_missing_input(tmp_path):
    import failure_profile as fp

    from envs.scene import Scene

    fams = fp.families(Scene(fp.profile_config()))
    rates = {fam: {lab: 0.1 + 0.4 * i for i, (lab, _) in enumerate(fams[fam])} for fam in attribution.FAMILY_FEATURE}
    rates["turn"] = {lab: 0.05 for lab, _ in fams["turn"]}  # no observed effect
    model = synthetic_model(seed=3, members=2)
    model.save(tmp_path / "m.pt")
    res = attribution.main(["--model", str(tmp_path / "m.pt"), "--ablation", str(_ablation(tmp_path, rates)),
                            "--out", str(tmp_path / "out")])
    assert set(res["families"]) == set(attribution.FAMILY_FEATURE)
    assert "turn" not in res["families_with_effect"] and "distance" in res["families_with_effect"]
    d = res["families"]["distance"]
    assert d["elements"] == ["distance", "distance:turn", "distance:stop"]
    # the share is of the predicted change in -log survival, first level to last
    import risk

    ctx = Scene(fp.profile_config()).feature_context
    first, last = (model.risk(model.rows(ctx, fams["distance"][i][1])) for i in (0, -1))
    dh = -np.log1p(-last).sum(0) + np.log1p(-first).sum(0)
    cols = [model.element_names.index(e) for e in risk.elements_of_feature(model, "distance")]
    assert d["share_of_change"] == pytest.approx(dh[cols].sum() / dh.sum())
    assert d["predicted_change"] == pytest.approx(dh.sum())
    assert res["levels"] == sum(len(f["levels"]) for f in res["families"].values())
    assert 0 <= res["levels_right"] <= res["levels"]
    assert (tmp_path / "out" / "attribution.png").is_file()
    assert json.loads((tmp_path / "out" / "attribution.json").read_text()) == res
    with pytest.raises(ValueError, match="does not exist: run python benchmarks/ablation.py"):
        attribution.main(["--model", str(tmp_path / "m.pt"), "--ablation", str(tmp_path / "none.json"),
                          "--out", str(tmp_path / "o2")])
    rates["distance"].pop(next(iter(rates["distance"])))
    with pytest.raises(ValueError, match="no level"):
        attribution.main(["--model", str(tmp_path / "m.pt"), "--ablation", str(_ablation(tmp_path, rates)),
                          "--out", str(tmp_path / "o3")])
