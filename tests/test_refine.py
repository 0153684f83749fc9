"""training/refine.py: plan, fly, refit (issue 29)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import risk
from training import config as C
from training import refine
from training.evaluate import task_seeds
from training.fit_risk import FitConfig, main as fit_main


@pytest.fixture(scope="module")
def fit_run(tmp_path_factory):
    """A tiny decomposed fit (its own collection), the starting point of a refine run."""
    d = tmp_path_factory.mktemp("fit")
    cfg = C.load(FitConfig, None, {
        "name": "t", "collect": {"out": str(d / "trials"), "train_paths": 6, "train_trials": 2,
                                 "eval_paths": 2, "eval_trials": 3, "max_states": 5, "shard_trials": 8,
                                 "workers": 2},
        "model": {"interaction": "pairs", "stop": True, "members": 2, "max_pairs": 1, "max_epochs": 5, "patience": 2},
    })
    return fit_main(cfg, out=d / "run", progress=False)


def _cfg(fit_run, **kw):
    return C.load(refine.RefineConfig, None, {"fit_run": str(fit_run), "rounds": 2, "trials": 3, "neighbours": 1, "detour_trials": 2,
                                              "workers": 2, "tolerance": 0.0, **kw})


def test_refine_runs_rounds_and_never_touches_held_out_data(fit_run, tmp_path, monkeypatch):
    seen = {}
    real = refine.refit

    def spy(fit_cfg, base, plans, extra, model_config):
        from training.fit_risk import split_trials

        is_train, is_val, is_eval = split_trials(base, plans, fit_cfg.seed, fit_cfg.model.val_fraction)
        seen["eval_ids"] = set(base.path_id[is_eval].tolist())
        seen["extra_ids"] = {int(p) for t in extra for p in t.path_id}
        seen["extra_seeds"] = {int(s) for t in extra for s in t.seed}
        return real(fit_cfg, base, plans, extra, model_config)

    monkeypatch.setattr(refine, "refit", spy)
    monkeypatch.setattr(refine, "ci_gap", lambda pred, ci: 1.0)  # never right: a refit every round
    cfg = _cfg(fit_run)
    out = refine.main(cfg, out=tmp_path / "r", progress=False)
    rows = json.loads((out / "rounds.json").read_text())
    summary = json.loads((out / "refine.json").read_text())
    assert (out / "model.pt").is_file() and (out / "rounds.png").is_file() and (out / "rounds.md").is_file()
    assert summary["rounds"] == 2 and summary["status"] == "round cap reached"
    assert summary["trials_spent"] == sum(r["trials"] for r in rows) == rows[-1]["trials_spent"]
    assert (out / "round_1" / "model.pt").is_file() and (out / "round_2" / "model.pt").is_file()
    assert {r["kind"] for r in rows} <= {"planned", "detour"} and {r["task"] for r in rows} == {"green", "red"}
    for r in rows:
        assert r["ci"][0] <= r["observed"] <= r["ci"][1] and 0 <= r["predicted"] < 1
    # the refits added only refine paths, none held out, and no evaluation seed
    assert min(seen["extra_ids"]) >= refine.PATH_ID_BASE and not seen["extra_ids"] & seen["eval_ids"]
    import envs

    from training.collect_trials import resolve

    scene = envs.Scene(envs.load_config(resolve(cfg.scene)))
    ev = {s for t in cfg.tasks for s in task_seeds(scene, t, cfg.eval_seed, cfg.eval_trials)}
    assert not seen["extra_seeds"] & ev
    # a second run on the finished folder resumes: nothing flown again, the same table
    calls = []
    monkeypatch.setattr(refine, "fly_paths", lambda *a, **k: calls.append(a) or [])
    refine.main(cfg, out=out, progress=False)
    assert calls == [] and json.loads((out / "rounds.json").read_text()) == rows


def test_refine_resumes_a_killed_round_without_losing_or_repeating_trials(fit_run, tmp_path, monkeypatch):
    cfg = _cfg(fit_run, rounds=1)
    real = refine.fly_paths
    flown = []

    def count(scene, jobs, *a, **k):
        flown.append(len(jobs))
        return real(scene, jobs, *a, **k)

    monkeypatch.setattr(refine, "fly_paths", count)
    out = refine.main(cfg, out=tmp_path / "r", progress=False)
    total = sum(flown)
    shards = sorted((out / "round_1").glob("path_*.npz"))
    shards[-1].unlink()  # as if killed before the last path's trials were written
    (out / "refine.json").unlink()
    flown.clear()
    refine.main(cfg, out=out, progress=False)
    assert flown == [cfg.detour_trials]  # only the missing (detour) path, once
    assert json.loads((out / "refine.json").read_text())["trials_spent"] == total


def test_refine_stops_when_every_planned_path_is_right(fit_run, tmp_path, monkeypatch):
    monkeypatch.setattr(refine, "ci_gap", lambda pred, ci: 0.0)
    monkeypatch.setattr(refine, "refit", lambda *a: pytest.fail("refitted a converged model"))
    out = refine.main(_cfg(fit_run), out=tmp_path / "r", progress=False)
    summary = json.loads((out / "refine.json").read_text())
    assert summary["rounds"] == 1 and summary["status"].startswith("converged in round 1")
    from risk.learned import load_model

    a, b = load_model(out / "model.pt"), load_model(fit_run / "model.pt")
    np.testing.assert_array_equal(a.curves[0], b.curves[0])  # the model itself, unchanged


def test_detours_are_one_move_and_feasible():
    g = risk.OccupancyGrid(np.zeros((4, 4), bool))
    path = np.array([[0, 0], [1, 0], [2, 0], [3, 0]])
    out = refine.detours(g, path, 8, 5, np.random.default_rng(0))
    assert out and len({tuple(map(tuple, q)) for q in out}) == len(out)
    for q in out:
        g.check_path(q)
        assert (q != path).any(axis=1).sum() == 1 and (q[0] == path[0]).all() and (q[-1] == path[-1]).all()


def test_refine_seeds_skip_the_forbidden_ones():
    first = refine.refine_seeds(1, refine.PATH_ID_BASE, 4, set())
    assert refine.refine_seeds(1, refine.PATH_ID_BASE, 3, {first[1]}) == [first[0], first[2], first[3]]


@pytest.mark.parametrize("over, msg", [
    ({"rounds": 0}, "rounds must be >= 1"),
    ({"kappa": -1}, "kappa"),
    ({"kappa": float("nan")}, "kappa"),
    ({"trials": 0}, "trials must be >= 1"),
    ({"tasks": []}, "tasks"),
])
def test_bad_settings_name_the_key(over, msg):
    with pytest.raises(C.ConfigError, match=msg):
        C.load(refine.RefineConfig, None, over)


def test_a_model_of_another_scene_or_simulator_is_refused_by_key(fit_run, tmp_path):
    with pytest.raises(C.ConfigError, match="scene: the model"):
        refine.main(_cfg(fit_run, scene="configs/stairwell_wide.yaml"), out=tmp_path / "a", progress=False)
    with pytest.raises(C.ConfigError, match="physics: the model"):
        refine.main(_cfg(fit_run, physics="configs/staircase.yaml"), out=tmp_path / "b", progress=False)
    with pytest.raises(ValueError, match="no model.pt: run python training/fit_risk.py"):
        refine.main(_cfg(tmp_path / "none"), out=tmp_path / "c", progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "c").exists()


def test_evaluate_plans_on_the_refined_model_and_names_a_missing_one(fit_run, tmp_path, monkeypatch):
    from training import evaluate

    monkeypatch.setattr(refine, "ci_gap", lambda pred, ci: 0.0)
    r = refine.main(_cfg(fit_run, rounds=1), out=tmp_path / "r", progress=False)
    ev = C.load(evaluate.EvalConfig, None, {"trials": 2, "workers": 2, "fit_run": str(fit_run), "refined_run": str(r),
                                            "methods": ["risk_aware_refined"], "tasks": ["green"]})
    d = evaluate.main(ev, out=tmp_path / "ev", progress=False)
    res = json.loads((d / "results.json").read_text())["tasks"]["green"]["risk_aware_refined"]
    rows = json.loads((r / "rounds.json").read_text())
    planned = next(x for x in rows if x["task"] == "green" and x["kind"] == "planned")
    assert res["predicted_risk"] == pytest.approx(planned["predicted"])  # the same model, the same path
    bad = C.load(evaluate.EvalConfig, None, {"trials": 1, "fit_run": str(fit_run), "refined_run": str(tmp_path / "x"),
                                             "methods": ["risk_aware_refined"]})
    with pytest.raises(ValueError, match="refined_run .* has no model.pt: run python training/refine.py"):
        evaluate.main(bad, out=tmp_path / "ev2", progress=False)


def test_evaluate_refuses_pessimism_without_an_ensemble_before_writing(tmp_path):
    from risk.learned import LearnedRisk
    from training import evaluate

    (tmp_path / "fit").mkdir()
    LearnedRisk(hidden=4).save(tmp_path / "fit" / "model.pt")
    cfg = C.load(evaluate.EvalConfig, None, {"trials": 1, "fit_run": str(tmp_path / "fit"),
                                             "methods": ["risk_aware_pessimistic"]})
    with pytest.raises(ValueError, match="risk_aware_pessimistic: .* no ensemble"):
        evaluate.main(cfg, out=tmp_path / "ev", progress=False)
    assert not (tmp_path / "ev").exists()
