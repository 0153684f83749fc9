"""configs/stairwell_wide.yaml (the second scene) and benchmarks/transfer.py."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import envs
from envs.config import ConfigError
from risk import FEATURE_NAMES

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


def test_transfer_planners_mode_scores_every_planners_path_on_shared_seeds(tmp_path):
    """--planners: every viewpoint x planner, flown with the viewpoint's seeds (identical
    paths of two planners get identical outcomes), counted per planner."""
    from tests.test_decomposed import synthetic_model

    f = tmp_path / "m.pt"
    synthetic_model(seed=1, members=3).save(f)
    t = _transfer()
    res = t.main(["--scene", str(WIDE), "--model", str(f), "--planners", "--trials", "2", "--workers", "1",
                  "--out", str(tmp_path / "out")])
    rows = res["per_path"]
    assert res["mode"] == "planners" and res["kappa"] == 1.0
    assert [(r["task"], r["family"]) for r in rows] == [(v, m) for v in ("under", "well") for m in t.PLANNERS]
    assert set(res["planners"]) == set(t.PLANNERS)
    for m, d in res["planners"].items():
        mine = [r for r in rows if r["family"] == m]
        assert d["paths"] == 2 and d["inside_ci"] == sum(r["inside_ci"] for r in mine)
        assert set(d["success"]) == {"under", "well"}
    plans = t.planned_paths(WIDE, None, synthetic_model(seed=1, members=3), 1.0)
    for r, p in zip(rows, plans):  # each planned row carries its route
        np.testing.assert_array_equal(r["cells"], p["cells"])
    by = {(p["task"], p["family"]): p for p in plans}
    for (task, m), p in by.items():  # same viewpoint, same path -> same outcome (same seeds)
        for m2 in t.PLANNERS:
            q = by[(task, m2)]
            if np.array_equal(p["cells"], q["cells"]):
                a = next(r for r in rows if r["task"] == task and r["family"] == m)
                b = next(r for r in rows if r["task"] == task and r["family"] == m2)
                assert a["failures"] == b["failures"]
    assert all(r["plan_seconds"] >= 0 for r in rows)


@pytest.mark.parametrize("args,msg", [
    (["--kappa", "-1"], "--kappa: kappa must be finite and >= 0"),
    (["--planners", "--free-width"], "--planners and --free-width"),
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


# -- --free-width: refit with the free width on the model's own trials -----------------------------
REASONS = ("collision_wall", "loss_of_control", "tether_contact", "stuck", "near_collision")


def _fake_collection(folder: Path, collect_hash: str = "h0"):
    """A complete collection folder (plan.json + one shard) of 4 training and 1 held-out path
    of the default scene, 4 trials each, with features of the scene and made-up outcomes (no
    flying); returns its CollectConfig."""
    import numpy as np

    import risk
    from training.collect_trials import CollectConfig, plan_paths
    from training.shards import PLAN_FILE, ShardPlan, Trials, shard_name, write_shard

    cfg = CollectConfig(scene=str(DEFAULT), out=str(folder), train_paths=4, train_trials=4, eval_paths=1,
                        eval_trials=4, max_states=6, shard_trials=100)
    plan = {"config": {"seed": cfg.seed, "shard_trials": cfg.shard_trials}, "code_version": "test",
            "paths": plan_paths(cfg)}
    folder.mkdir(parents=True)
    (folder / PLAN_FILE).write_text(json.dumps(plan))
    jobs = ShardPlan.from_plan(plan).shards[0]
    ctx = envs.Scene(envs.load_config(DEFAULT)).feature_context
    cells = {p["path_id"]: np.asarray(p["cells"]) for p in plan["paths"]}
    rng = np.random.default_rng(0)
    fail = [int(rng.integers(len(cells[pid]))) if rng.random() < 0.4 else -1 for _, pid, _, _ in jobs]
    trials = Trials(job=jobs[:, 0], path_id=jobs[:, 1], seed=jobs[:, 3], fail=np.array(fail),
                    reason=np.array([REASONS[j % len(REASONS)] if f >= 0 else "" for j, f in enumerate(fail)]),
                    length=np.array([len(cells[pid]) for pid in jobs[:, 1]]),
                    cells=np.concatenate([cells[pid] for pid in jobs[:, 1]]),
                    features=np.concatenate([risk.path_features(ctx, cells[pid]) for pid in jobs[:, 1]]))
    write_shard(folder / shard_name(0), trials, {"code_version": "test", "collect_hash": collect_hash,
                                                 "plan_hash": ShardPlan.from_plan(plan).hash, "shard": 0,
                                                 "jobs": jobs[:, 0].tolist()})
    return cfg


def _fitted_model_file(path: Path, collect, interaction: bool = False, collect_hash: str = "h0",
                       stop: bool = False) -> Path:
    """A model file whose config is a fit_risk run of ``collect`` (tiny, few epochs)."""
    from risk.learned import LearnedRisk
    from training import config as C
    from training.fit_risk import FitConfig, ModelConfig

    run = FitConfig(collect=collect, model=ModelConfig(hidden=2, max_epochs=3, patience=2, val_fraction=0.5,
                                                       interaction=interaction, stop=stop))
    torch.manual_seed(0)
    LearnedRisk(run.feature_names, hidden=2, interaction=interaction,
                config={"scene_config_hash": collect_hash, "run": C.to_dict(run)}).save(path)
    return path


def _no_flying(mod, monkeypatch):
    """Replace the flights by a fixed outcome pattern: trial k of path i fails when (i + k) % 3 == 0."""
    import numpy as np

    def fly(scene, plans, trials, seed, workers, physics=None):
        return (np.arange(len(plans))[:, None] + np.arange(trials)[None, :]) % 3 == 0

    monkeypatch.setattr(mod, "fly", fly)


@pytest.mark.parametrize("interaction, stop", [(False, False), (True, True)])
def test_transfer_free_width_refits_on_the_models_own_trials(tmp_path, monkeypatch, interaction, stop):
    collect = _fake_collection(tmp_path / "trials")
    model = _fitted_model_file(tmp_path / "model.pt", collect, interaction, stop=stop)
    mod = _transfer()
    _no_flying(mod, monkeypatch)
    fits = []
    real_fit = mod.fit_learned_risk
    monkeypatch.setattr(mod, "fit_learned_risk", lambda *a, **k: fits.append(k) or real_fit(*a, **k))
    out = tmp_path / "out"
    res = mod.main(["--scene", str(WIDE), "--model", str(model), "--paths", "2", "--trials", "3",
                    "--out", str(out), "--free-width"])
    assert json.loads((out / "transfer.json").read_text()) == json.loads(json.dumps(res))
    fw = res["free_width"]
    own = list(FEATURE_NAMES) + (["stop"] if stop else [])
    assert fw["feature_names"] == own + ["free_width"]
    assert fw["interaction"] is interaction and fw["trials_folder"] == str(tmp_path / "trials")
    assert fw["trials"] == {"train": 8, "val": 8, "eval": 4}  # fit_risk's split: 2 + 2 paths x 4, 1 held out
    assert "free_width" in fw["causes"]["collision_wall"] and "free_width" not in fw["causes"]["tether_contact"]
    # the run's cause sets as fit_risk used them: with the stop element, stop joins every set
    assert ("stop" in fw["causes"]["tether_contact"]) == stop
    for k in ("ece", "brier"):
        assert 0 <= fw["learned"][k] <= 1 and 0 <= fw["in_scene"]["free_width"][k] <= 1
    rows = res["per_path"]
    assert fw["inside_ci"] == sum(r["inside_ci_free_width"] for r in rows) <= fw["within_tolerance"]
    assert fw["within_tolerance"] == sum(r["within_tolerance_free_width"] for r in rows)
    assert all(0 <= r["predicted_free_width"] < 1 for r in rows)
    # One refit: the model's kind (its joint head too) with the free width as one more column,
    # with the same hyper-parameters and seed as the model's run.
    assert len(fits) == 1
    k = fits[0]
    assert k["hidden"] == 2 and k["max_epochs"] == 3 and k["patience"] == 2 and k["seed"] == 0
    assert k["interaction"] is interaction and k["feature_names"] == tuple(own) + ("free_width",)
    # The six-feature entries are those of a run without the option.
    plain = mod.main(["--scene", str(WIDE), "--model", str(model), "--paths", "2", "--trials", "3",
                      "--out", str(tmp_path / "plain")])
    for k in ("learned", "default_curves", "constant", "inside_ci", "within_tolerance"):
        assert plain[k] == res[k]
    assert "free_width" not in plain and "predicted_free_width" not in plain["per_path"][0]


def test_transfer_free_width_refits_a_decomposed_model_as_fit_risk_would(tmp_path, monkeypatch):
    """A curves-and-pairs model gets a free-width curve: fit_risk's decomposed fit on the
    model's own trials and split, its pairs setting and seed, the free width one more column."""
    from tests.test_decomposed import synthetic_model
    from training import config as C
    from training.fit_risk import FitConfig, ModelConfig

    collect = _fake_collection(tmp_path / "trials")
    run = FitConfig(collect=collect, model=ModelConfig(interaction="pairs", members=2, pairs=["distance:stop"],
                                                       val_fraction=0.5, stop=True))
    model = synthetic_model(members=2)
    model.config = {"scene_config_hash": "h0", "run": C.to_dict(run)}
    model.save(tmp_path / "model.pt")
    mod = _transfer()
    _no_flying(mod, monkeypatch)
    fits = []
    real_fit = mod.fit_decomposed
    monkeypatch.setattr(mod, "fit_decomposed", lambda *a, **k: fits.append(a) or real_fit(*a, **k))
    res = mod.main(["--scene", str(WIDE), "--model", str(tmp_path / "model.pt"), "--paths", "2", "--trials", "3",
                    "--out", str(tmp_path / "out"), "--free-width"])
    fw = res["free_width"]
    names = list(FEATURE_NAMES) + ["stop", "free_width"]
    assert fw["feature_names"] == names and fw["interaction"] == "pairs"
    assert fw["trials"] == {"train": 8, "val": 8, "eval": 4}
    assert fw["fit"]["pairs"] == ["distance:stop"]  # the run's fixed pairs, no selection
    assert set(fw["fit"]["shares"]) == set(names) | {"distance:stop"}
    assert sum(fw["fit"]["shares"].values()) == pytest.approx(1.0)
    assert fw["fit"]["one_feature_share"] == pytest.approx(sum(fw["fit"]["shares"][n] for n in names))
    assert len(fits) == 1
    train, val, fnames, cfg = fits[0]
    assert tuple(fnames) == tuple(names) and cfg.members == 2 and cfg.seed == 0
    assert train.feats.shape[2] == val.feats.shape[2] == len(names)
    assert all(0 <= r["predicted_free_width"] < 1 for r in res["per_path"])
    # a model that has the column already is refused, naming it
    from risk.decomposed import DecomposedRisk
    from tests.test_decomposed import KNOTS

    knots = [KNOTS[n] for n in names[:-1]] + [[0.5, 2.0]]
    DecomposedRisk(names, knots, [np.full((1, len(k)), 0.01) for k in knots]).save(tmp_path / "fw.pt")
    with pytest.raises(ValueError, match="'free_width' column already"):
        mod.check_args(mod.parse(["--model", str(tmp_path / "fw.pt"), "--free-width"]))


def test_free_width_column_uses_each_scenes_own_grid(tmp_path):
    """The refit's rows: the model's columns, then the free width of the context given."""
    import numpy as np

    import risk
    from risk.features import free_width_column

    mod = _transfer()
    ctx = envs.Scene(envs.load_config(WIDE)).feature_context
    scene = envs.Scene(envs.load_config(WIDE))
    path = [scene.start_cell, tuple(np.add(scene.start_cell, (0, 0, -1)))]
    f = risk.path_features(ctx, path)
    rows = mod.model_rows(tuple(risk.FEATURE_NAMES) + ("stop", "free_width"), ctx)(f, path)
    assert rows.shape == (2, 8)
    np.testing.assert_array_equal(rows[:, :6], f)
    np.testing.assert_array_equal(rows[:, 6], [0, 1])
    np.testing.assert_array_equal(rows[:, 7], free_width_column(ctx, path))
    np.testing.assert_array_equal(mod.model_rows(("turn", "distance"), ctx)(f, path), f[:, [3, 0]])


def test_transfer_free_width_missing_or_foreign_trials_name_the_folder(tmp_path, monkeypatch):
    from training.collect_trials import CollectConfig
    from training.shards import PLAN_FILE

    mod = _transfer()
    _no_flying(mod, monkeypatch)
    base = ["--scene", str(WIDE), "--paths", "2", "--trials", "3", "--out", str(tmp_path / "out"), "--free-width"]
    missing = _fitted_model_file(tmp_path / "m1.pt", CollectConfig(scene=str(DEFAULT), out=str(tmp_path / "none")))
    with pytest.raises(ValueError, match=r"training trials .* \(collect\.out = .*none\) are missing.*"
                                         r"python training/fit_risk.py"):
        mod.main(base + ["--model", str(missing)])
    collect = _fake_collection(tmp_path / "trials")
    plan_file = tmp_path / "trials" / PLAN_FILE
    full = plan_file.read_text()
    plan = json.loads(full)
    plan["config"]["shard_trials"] = 10  # the same 20 jobs in 2 shards: one is missing
    plan_file.write_text(json.dumps(plan))
    with pytest.raises(ValueError, match=r"trials in .*trials are incomplete \(1 of 2 shards\).*fit_risk.py"):
        mod.main(base + ["--model", str(_fitted_model_file(tmp_path / "m0.pt", collect))])
    plan_file.write_text(full)
    (tmp_path / "trials" / "shard_00000.npz").rename(tmp_path / "trials" / "shard_00001.npz")
    with pytest.raises(ValueError, match="not planned"):
        mod.main(base + ["--model", str(_fitted_model_file(tmp_path / "m2.pt", collect))])
    (tmp_path / "trials" / "shard_00001.npz").rename(tmp_path / "trials" / "shard_00000.npz")
    with pytest.raises(ValueError, match="collect_hash='h0', expected 'other'"):
        mod.main(base + ["--model", str(_fitted_model_file(tmp_path / "m3.pt", collect, collect_hash="other"))])
    with pytest.raises(ValueError, match=r"holds no fit_risk.py run config"):
        from risk.learned import LearnedRisk

        LearnedRisk(hidden=2, config={}).save(tmp_path / "m4.pt")
        mod.main(base + ["--model", str(tmp_path / "m4.pt")])
    assert not (tmp_path / "out").exists()  # refused before anything is written
