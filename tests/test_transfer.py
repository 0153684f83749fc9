"""configs/stairwell_wide.yaml (the second scene) and benchmarks/transfer.py."""

import importlib.util
import json
from pathlib import Path

import pytest
import torch
import yaml

import envs
from envs.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
WIDE = ROOT / "configs" / "stairwell_wide.yaml"
DEFAULT = ROOT / "configs" / "staircase.yaml"
SCENE_SECTIONS = ("name", "grid", "scene")


def _transfer():
    spec = importlib.util.spec_from_file_location("transfer", ROOT / "benchmarks" / "transfer.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_non_scene_sections_equal_the_default_scene():
    """Only the geometry may differ: physics, tether, disturbances and failure thresholds are
    the default scene's, resolved and as written (a section is set in both files or in neither)."""
    a, b = (envs.load_config(f).to_dict() for f in (DEFAULT, WIDE))
    assert set(a) == set(b)
    for key in set(a) - set(SCENE_SECTIONS):
        assert a[key] == b[key], f"section {key!r} of {WIDE.name} differs from {DEFAULT.name}"
    ra, rb = (yaml.safe_load(f.read_text()) for f in (DEFAULT, WIDE))
    assert {k: v for k, v in ra.items() if k not in SCENE_SECTIONS} == {
        k: v for k, v in rb.items() if k not in SCENE_SECTIONS}


def test_wide_scene_builds_and_its_viewpoints_are_reachable():
    import risk
    from planners import RiskAwarePlanner

    scene = envs.Scene(envs.load_config(WIDE))
    assert sorted(scene.viewpoint_cells) == ["under", "well"] and scene.goal_cell == scene.viewpoint_cells["well"]
    ctx = scene.feature_context
    els = risk.paper_elements(ctx, names=("distance", "visibility", "action_length", "turn"))
    for cell in scene.viewpoint_cells.values():
        path = RiskAwarePlanner(ctx.grid, els, connectivity=scene.cfg.grid.connectivity).plan(scene.start_cell, cell).path
        assert tuple(path[0]) == scene.start_cell and tuple(path[-1]) == cell
    assert ctx.visibility[scene.viewpoint_cells["under"]] < ctx.visibility[scene.viewpoint_cells["well"]]


def test_viewpoint_inside_a_wall_is_refused_by_name():
    cfg = envs.load_config(WIDE, **{"scene.viewpoints": {"under": [1.625, 2.875, 1.125],
                                                         "well": [2.0, 0.6, 0.3]}})  # inside flight A
    with pytest.raises(ConfigError, match=r"scene\.viewpoints\.well = \[2\.0, 0\.6, 0\.3\].*occupied"):
        envs.Scene(cfg)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    from risk.learned import LearnedRisk

    torch.manual_seed(0)
    f = tmp_path_factory.mktemp("model") / "model.pt"
    LearnedRisk(hidden=4, config={"run": {"collect": {"scene": "configs/staircase.yaml"}}}).save(f)
    return f


def test_transfer_end_to_end_tiny(tmp_path, model_file):
    out = tmp_path / "out"
    res = _transfer().main(["--scene", str(WIDE), "--model", str(model_file), "--paths", "2", "--trials", "3",
                            "--workers", "1", "--out", str(out)])
    assert json.loads((out / "transfer.json").read_text()) == json.loads(json.dumps(res))
    assert (out / "transfer.png").stat().st_size > 0
    assert {"scene", "model", "model_scene", "seed", "paths", "trials_per_path", "trials", "failures", "base_rate",
            "learned", "default_curves", "constant", "tolerance", "inside_ci", "within_tolerance",
            "per_path"} <= set(res)
    rows = res["per_path"]
    assert res["paths"] == len(rows) == 2 and res["trials"] == 6 and res["model_scene"] == "configs/staircase.yaml"
    assert [r["family"] for r in rows] == ["viewpoint:under", "viewpoint:well"]
    assert sum(r["trials"] for r in rows) == res["trials"] and sum(r["failures"] for r in rows) == res["failures"]
    assert res["inside_ci"] == sum(r["inside_ci"] for r in rows) <= res["within_tolerance"]
    assert res["within_tolerance"] == sum(r["within_tolerance"] for r in rows)
    for r in rows:
        assert r["ci"][0] <= r["observed"] <= r["ci"][1] and r["observed"] == r["failures"] / r["trials"]
        assert 0 <= r["predicted"] < 1 and 0 <= r["predicted_default_curves"] < 1
    base = sum(r["failures"] for r in rows) / sum(r["trials"] for r in rows)
    assert res["base_rate"] == pytest.approx(base)
    assert res["constant"]["brier"] == pytest.approx(base * (1 - base)) and res["constant"]["ece"] == pytest.approx(0)
    for k in ("learned", "default_curves"):
        assert 0 <= res[k]["ece"] <= 1 and 0 <= res[k]["brier"] <= 1


@pytest.mark.parametrize("args,msg", [
    (["--paths", "0"], "--paths must be >= 1"),
    (["--trials", "0"], "--trials must be >= 1"),
    (["--scene", "configs/no_such_scene.yaml"], "scene file .*no_such_scene.yaml does not exist"),
    (["--model", "runs/no_such_run/model.pt"], "model file .*no_such_run/model.pt does not exist"),
])
def test_transfer_bad_inputs_name_the_problem(tmp_path, model_file, args, msg):
    base = ["--model", str(model_file), "--out", str(tmp_path / "out")]
    with pytest.raises(ValueError, match=msg):
        _transfer().main(base + args)
    assert not (tmp_path / "out").exists()  # refused before anything is written
