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
        seen["extra_pairs"] = {(int(p), int(s)) for t in extra for p, s in zip(t.path_id, t.seed)}
        seen["extra_n"] = sum(len(t) for t in extra)
        return real(fit_cfg, base, plans, extra, model_config)

    monkeypatch.setattr(refine, "refit", spy)
    monkeypatch.setattr(refine, "ci_gap", lambda pred, ci: 1.0)  # never right: a refit every round
    cfg = _cfg(fit_run)
    out = refine.main(cfg, out=tmp_path / "r", progress=False)
    rows = json.loads((out / "rounds.json").read_text())
    summary = json.loads((out / "refine.json").read_text())
    assert (out / "model.pt").is_file() and (out / "rounds.png").is_file() and (out / "rounds.md").is_file()
    assert summary["rounds"] == 2 and summary["status"] == "round cap reached"
    flown_once = {(r["flown_in_round"], r["path_hash"]): r["trials"] for r in rows}  # a shard counts once
    assert summary["trials_spent"] == sum(flown_once.values()) == rows[-1]["trials_spent"]
    assert len(seen["extra_pairs"]) == seen["extra_n"]  # no trial fitted twice
    assert (out / "round_1" / "model.pt").is_file() and (out / "round_2" / "model.pt").is_file()
    kinds = {r["kind"] for r in rows}
    assert {"planned", "rival:risk_aware_default", "rival:additive", "rival:shortest"} <= kinds <= \
        {"planned", "detour", "rival:risk_aware_default", "rival:additive", "rival:shortest"}
    assert {r["task"] for r in rows} == {"green", "red"}
    # the rivals' paths do not change with the model: flown in round 1 only, reused in round 2
    assert {r["flown_in_round"] for r in rows if r["round"] == 2 and r["kind"].startswith("rival:")} == {1}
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
    plan = json.loads((out / "round_1" / "plan.json").read_text())
    lost = next(p for p in plan if shards[-1].name == f"path_{p['path_id']}.npz")
    flown.clear()
    refine.main(cfg, out=out, progress=False)
    assert flown == [lost["trials"]]  # only the missing path, once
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


def test_a_rival_path_off_its_ci_keeps_refine_going(fit_run, tmp_path, monkeypatch):
    """The check covers the rivals' paths, not only the learned planner's: a rival predicted
    outside its CI means no convergence; and a round with no new path to fly ends the run."""
    import envs

    from training.collect_trials import resolve
    from risk.learned import load_model
    from training.evaluate import plan_task

    scene = envs.Scene(envs.load_config(resolve("configs/staircase.yaml")))
    shortest = {refine.path_hash(plan_task("shortest", scene, None, scene.start_cell, scene.viewpoint_cells[t])[0])
                for t in ("green", "red")}
    real_risk = refine.risk_of
    monkeypatch.setattr(refine, "risk_of", lambda m, ctx, cells: 0.999 if refine.path_hash(cells) in shortest
                        else real_risk(m, ctx, cells))
    monkeypatch.setattr(refine, "ci_gap", lambda pred, ci: 1.0 if pred == 0.999 else 0.0)
    fits = []
    monkeypatch.setattr(refine, "refit", lambda fit_cfg, base, plans, extra, mc: fits.append(len(extra)) or
                        load_model(fit_run / "model.pt"))  # the same model: the same plans
    out = refine.main(_cfg(fit_run, rounds=3, neighbours=0, rivals=["shortest"]), out=tmp_path / "r", progress=False)
    summary = json.loads((out / "refine.json").read_text())
    rows = json.loads((out / "rounds.json").read_text())
    assert fits == [4]  # round 1: planned + shortest per task; round 2 flies nothing new
    assert summary["rounds"] == 2 and summary["status"].startswith("stopped in round 2: no new path")
    assert summary["trials_spent"] == 4 * 3 and all(r["flown_in_round"] == 1 for r in rows)
    assert [r["within_tolerance"] for r in rows if r["kind"] == "rival:shortest"] == [False] * 4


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
    ({"rivals": ["risk_aware_learned"]}, "rivals: unknown or repeated"),
    ({"rivals": ["shortest", "shortest"]}, "rivals: unknown or repeated"),
    ({"rivals": "shortest"}, "rivals must be a list"),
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
    h = res["state_hazard"]  # per state: the trials reaching it and failing there, from the flights
    assert len(h["at_risk"]) == len(res["path"]) == len(res["state_risk"]) and h["at_risk"][0] == res["trials"]
    assert sum(h["failures"]) == res["trials"] - res["successes"]
    assert sorted(res["failed_states"]) == [i for i, k in enumerate(h["failures"]) for _ in range(k)]
    assert (d / "state_hazards.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the model-free planners' paths are predicted by predict_with's model (refit here, so it differs)
    monkeypatch.setattr(refine, "ci_gap", lambda pred, ci: 1.0)
    r2 = refine.main(_cfg(fit_run, rounds=1, rivals=[]), out=tmp_path / "r2", progress=False)
    from risk.learned import load_model

    import envs
    from training.collect_trials import resolve

    ctx = envs.Scene(envs.load_config(resolve("configs/staircase.yaml"))).feature_context
    got = {}
    for by in ("refined", "learned"):
        ev = C.load(evaluate.EvalConfig, None, {"trials": 2, "workers": 2, "fit_run": str(fit_run), "refined_run": str(r2),
                                                "methods": ["shortest"], "tasks": ["green"], "predict_with": by})
        res = json.loads((evaluate.main(ev, out=tmp_path / f"ev_{by}", progress=False) / "results.json").read_text())
        got[by] = res["tasks"]["green"]["shortest"]
        assert got[by]["predicted_by"] == by
    for by, run in (("refined", r2), ("learned", fit_run)):
        assert got[by]["predicted_risk"] == pytest.approx(refine.risk_of(load_model(run / "model.pt"), ctx,
                                                                         got[by]["path"]))
    assert got["refined"]["predicted_risk"] != pytest.approx(got["learned"]["predicted_risk"], abs=1e-9)
    with pytest.raises(C.ConfigError, match="predict_with must be one of"):
        C.load(evaluate.EvalConfig, None, {"predict_with": "mine"})
    bad = C.load(evaluate.EvalConfig, None, {"trials": 1, "fit_run": str(fit_run), "refined_run": str(tmp_path / "x"),
                                             "methods": ["shortest"]})
    with pytest.raises(ValueError, match="refined_run .* has no model.pt: .* predict_with=learned"):
        evaluate.main(bad, out=tmp_path / "ev3", progress=False)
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
