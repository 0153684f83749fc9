"""training/: statistics, configs, shards, resumable collection, an end-to-end fit."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import risk
from training import config as C
from training.collect_trials import CollectConfig, collect
from training.fit_risk import FitConfig, main, parse
from training.metrics import brier, ece, wilson_interval
from training.shards import ShardError, Trials, load_trials, read_shard, write_shard

ROOT = Path(__file__).resolve().parents[1]


def test_wilson_against_known_values():
    lo, hi = wilson_interval(8, 10)
    assert (round(float(lo), 4), round(float(hi), 4)) == (0.4902, 0.9433)
    lo, hi = wilson_interval(0, 20)
    assert float(lo) == 0.0 and round(float(hi), 4) == 0.1611
    lo, hi = wilson_interval(np.array([5, 50]), np.array([10, 100]))
    np.testing.assert_allclose(lo, [0.2366, 0.4038], atol=1e-4)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_ci_gap_signs():
    from training.metrics import ci_gap

    assert ci_gap(0.5, (0.4, 0.6)) == 0.0
    assert ci_gap(0.65, (0.4, 0.6)) == pytest.approx(0.05)
    assert ci_gap(0.3, (0.4, 0.6)) == pytest.approx(-0.1)
    with pytest.raises(ValueError, match="low <= high"):
        ci_gap(0.5, (0.6, 0.4))


def test_state_hazards_count_the_trials_that_reach_each_state():
    from training.metrics import state_hazards

    # 10 trials of a 4-state path: 1 fails at the hover (s_0), 3 at s_2, 2 at s_3; 4 succeed
    h = state_hazards([2, 0, 3, 2, 2, 3], 4, 10)
    assert h["at_risk"] == [10, 9, 9, 6] and h["failures"] == [1, 0, 3, 2]
    assert h["rate"] == pytest.approx([0.1, 0.0, 1 / 3, 2 / 6])
    lo, hi = wilson_interval(3, 9)
    assert (h["ci_low"][2], h["ci_high"][2]) == pytest.approx((float(lo), float(hi)))
    # the survival the hazards imply is the path's observed success rate
    assert np.prod([1 - r for r in h["rate"]]) == pytest.approx(4 / 10)
    # a state no trial reaches has no rate
    h = state_hazards([0, 0], 3, 2)
    assert h["at_risk"] == [2, 0, 0] and h["rate"][1:] == [None, None] and h["ci_low"][2] is None
    for bad, match in ((([4], 4, 10), "outside 0..3"), (([-1], 4, 10), "outside"), (([0, 1, 2], 4, 2), "3 failures in 2"),
                       (([], 0, 10), "n_states >= 1"), (([], 4, 0), "trials >= 1")):
        with pytest.raises(ValueError, match=match):
            state_hazards(*bad)


def test_state_hazard_figure_draws_planned_paths_and_skips_closed_loop_rows(tmp_path):
    from training import figures
    from training.metrics import state_hazards

    row = {"state_hazard": state_hazards([0, 0], 3, 2), "state_risk": [0.1, 0.2, 0.3], "predicted_risk": 0.5,
           "failure_rate": 1.0}  # no trial reaches s_1, s_2: those states have no observed hazard
    results = {"tasks": {"green": {"shortest": row, "rl": {"predicted_risk": None}}, "red": {"additive": row}}}
    figures.eval_state_hazards(tmp_path / "h.png", results)
    assert (tmp_path / "h.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no planned path"):
        figures.eval_state_hazards(tmp_path / "x.png", {"tasks": {"green": {"rl": {"predicted_risk": None}}}})
    assert not (tmp_path / "x.png").exists()


def test_ece_and_brier_hand_cases():
    pred = np.array([0.05, 0.05, 0.95, 0.95])
    y = np.array([0, 1, 1, 1])
    # bins: [0, .1): mean pred .05, observed .5 -> .45; [.9, 1]: .95 vs 1 -> .05; weights 1/2
    assert ece(pred, y) == pytest.approx(0.25)
    assert brier(pred, y) == pytest.approx((0.05**2 + 0.95**2 + 0.05**2 + 0.05**2) / 4)
    with pytest.raises(ValueError):
        ece([], [])


@pytest.mark.parametrize("text, key", [
    ("collect: {eval_trials: -3}", "collect.eval_trials"),
    ("model: {lr: fast}", "model.lr"),
    ("modle: {}", "modle"),
    ("causes: {oscillation: [wind]}", "causes.oscillation"),
    ("causes: {stuck: distance}", "causes.stuck must be a list"),
])
def test_config_errors_name_the_key(tmp_path, text, key):
    f = tmp_path / "c.yaml"
    f.write_text(text + "\n")
    with pytest.raises(C.ConfigError, match=key):
        C.load(FitConfig, f)


def test_overrides_apply_over_a_sectioned_file():
    cfg, _ = parse(["--config", str(ROOT / "configs" / "quick.yaml"), "collect.eval_trials=7"])
    assert cfg.collect.eval_trials == 7 and cfg.name == "quick"


def _trials(n=3):
    return Trials(
        job=np.arange(n), path_id=np.zeros(n, int), seed=np.arange(n) + 10, fail=np.array([-1, 1, 0])[:n],
        reason=np.array(["", "oscillation", "stuck"])[:n], length=np.full(n, 2),
        cells=np.zeros((2 * n, 3), int), features=np.ones((2 * n, 6)),
    )


def test_shard_round_trip_and_corruption(tmp_path):
    f = tmp_path / "shard_00000.npz"
    write_shard(f, _trials(), {"collect_hash": "h"})
    t, meta = read_shard(f)
    assert meta == {"collect_hash": "h"} and list(t.reason) == ["", "oscillation", "stuck"]
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temporary file left
    g = tmp_path / "shard_00001.npz"
    g.write_bytes(f.read_bytes()[:200])
    with pytest.raises(ShardError, match="shard_00001.npz is corrupt"):
        load_trials(tmp_path)
    with pytest.raises(ShardError, match="collect_hash"):
        load_trials(tmp_path, expect={"collect_hash": "other"})
    with pytest.raises(ShardError, match="empty"):
        load_trials(tmp_path / "nothing")
    with pytest.raises(ShardError, match="missing"):
        read_shard(tmp_path / "shard_09999.npz")


def test_evaluate_readme_header_names_the_command_with_its_overrides():
    from training.evaluate import parse as parse_eval

    cfg, _, readme, cmd = parse_eval(["--readme", "trials=5", "methods=[rl]"])
    assert readme and cfg.trials == 5 and cfg.methods == ["rl"]
    assert cmd == "python training/evaluate.py trials=5 'methods=[rl]'"


def test_trials_from_records_keeps_each_flight_and_its_states():
    from types import SimpleNamespace as R

    recs = [R(path=np.zeros((3, 3), int), features=np.full((3, 6), 0.5), failed_state=None, failure_reason=None),
            R(path=np.ones((2, 3), int), features=np.full((2, 6), 2.0), failed_state=1, failure_reason="stuck")]
    t = Trials.from_records([4, 5], [7, 8], [11, 12], recs)
    assert list(t.fail) == [-1, 1] and list(t.reason) == ["", "stuck"] and list(t.length) == [3, 2]
    assert t.trial_features(1)[0, 0] == 2.0 and t.trial_cells(0).shape == (3, 3)
    assert list(Trials.concat([_trials(), t]).job) == [0, 1, 2, 4, 5]
    with pytest.raises(ShardError, match="empty"):
        Trials.from_records([], [], [], [])
    with pytest.raises(ValueError, match="2 records need as many"):
        Trials.from_records([4], [7, 8], [11, 12], recs)


def _tiny(out, **kw):
    d = dict(out=str(out), train_paths=2, train_trials=2, eval_paths=1, eval_trials=4, max_states=4,
             shard_trials=2, workers=1)
    d.update(kw)
    return C.load(CollectConfig, None, d)


def _sorted(t: Trials):
    o = np.argsort(t.job)
    return t.job[o], t.seed[o], t.fail[o], t.reason[o]


def test_collect_resume_after_kill_loses_and_duplicates_nothing(tmp_path):
    ref = load_trials(collect(_tiny(tmp_path / "ref"), progress=False))[0]
    out = tmp_path / "run"
    code = (
        "import sys; from training.collect_trials import main; "
        f"main(['--out', r'{out}', '--workers', '1', 'train_paths=2', 'train_trials=2', 'eval_paths=1', "
        "'eval_trials=4', 'max_states=4', 'shard_trials=2'])"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("shard_*.npz"))) < 2:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # main process and worker die mid-collection
    proc.wait()
    n_before = len(list(out.glob("shard_*.npz")))
    assert 2 <= n_before < 4
    with pytest.raises(ShardError, match="--resume"):
        collect(_tiny(out), resume=False, progress=False)
    collect(_tiny(out), resume=True, progress=False)
    got = load_trials(out)[0]
    assert len(got) == len(ref) == 8
    assert len(set(got.job.tolist())) == 8
    for a, b in zip(_sorted(got), _sorted(ref)):
        np.testing.assert_array_equal(a, b)
    # another config in the same folder is refused
    with pytest.raises(ShardError, match="another config"):
        collect(_tiny(out, eval_trials=5), resume=True, progress=False)


@pytest.mark.parametrize("interaction, stop", [(False, False), (True, True), ("pairs", True)])
def test_fit_end_to_end_small(tmp_path, interaction, stop):
    cfg = C.load(FitConfig, None, {
        "name": "t", "collect": {"out": str(tmp_path / "trials"), "train_paths": 5, "train_trials": 3,
                                 "eval_paths": 2, "eval_trials": 4, "max_states": 5, "shard_trials": 8,
                                 "workers": 2},
        "model": {"max_epochs": 5, "patience": 3, "interaction": interaction, "stop": stop, "members": 3},
    })
    d = main(cfg, out=tmp_path / "run", progress=False)
    m = json.loads((d / "metrics.json").read_text())
    assert m["trials"] == {"train": 12, "val": 3, "eval": 8}
    assert 0 <= m["ece"] <= 1 and 0 <= m["brier"] <= 1
    assert set(m["held_out_paths"]) == {"0", "1"}
    for f in ("model.pt", "config.yaml", "reliability.png", "curves.png", "viewpoints.png", "viewpoints.txt",
              "loss.png"):
        assert (d / f).is_file(), f
    hist = json.loads((d / "history.json").read_text())
    kind = cfg.model.kind
    assert m["model"] == kind
    assert set(hist) == {"learned", "additive", "black_box"} - ({"black_box"} if kind == "mlp" else set()) \
        - ({"learned"} if kind == "pairs" else set())
    assert sum(m["shares"].values()) == pytest.approx(1.0)
    assert m["one_feature_share"] == pytest.approx(sum(m["shares"][n] for n in cfg.feature_names))
    from risk.learned import LearnedRisk, load_model

    model = load_model(d / "model.pt")
    assert model.config["run"]["name"] == "t"
    assert set(m["shares"]) == set(model.element_names)
    if kind == "pairs":
        assert model.members == 3 and m["members"] == 3 and m["pairs"] == list(model.pair_names)
        assert len(m["pair_ranking"]) == 21 and 0 <= m["interval"]["ci"] <= 1 and 0 <= m["interval"]["members_ci"] <= 1
        assert all(d_["interval_low"] <= d_["interval_high"] for d_ in m["held_out_paths"].values())
        assert m["black_box"]["one_feature_share"] < 1
    else:
        assert [r["epoch"] for r in hist["learned"]] == list(range(1, m["epochs"] + 1))
        assert min(r["val_nll"] for r in hist["learned"]) == pytest.approx(m["val_nll"], rel=1e-6)
        assert isinstance(model, LearnedRisk) and model.interaction is interaction
    assert (model.feature_names[-1] == "stop") is stop and len(model.feature_names) == 6 + stop
    txt = (d / "viewpoints.txt").read_text()
    assert "viewpoint:green" in txt and "path risk (Eq. 3)" in txt and "share of -log survival" in txt
    assert ("interaction" in txt) is (kind == "mlp")  # the report has a column per element
    assert ("stop" in txt) is stop


@pytest.mark.parametrize("model, match", [
    ({"interaction": "tree"}, "model.interaction must be one of"),
    ({"interaction": "pairs", "members": 0}, "model.members"),
    ({"interaction": "pairs", "min_z": -1.0}, "model.min_z"),
    ({"interaction": "pairs", "min_z": float("inf")}, "model.min_z"),
    ({"interaction": "pairs", "stop": True, "pairs": ["distance:wind"]}, "model.pairs: .*unknown element 'wind'"),
    ({"interaction": "pairs", "pairs": ["turn:turn"]}, "repeats the element 'turn'"),
    ({"interaction": "mlp", "pairs": ["distance:turn"]}, "model.pairs is set but"),
])
def test_model_kind_settings_are_checked(model, match):
    with pytest.raises(C.ConfigError, match=match):
        C.load(FitConfig, None, {"model": model})


def test_stop_element_config_and_cause_sets():
    cfg = C.load(FitConfig, None, {"model": {"stop": True}})
    assert cfg.feature_names[-1] == "stop"
    causes = cfg.element_causes()
    assert set(causes) == set(cfg.causes) and all(els[-1] == "stop" for els in causes.values())
    assert "stop" not in cfg.causes["oscillation"]  # the config itself is left as written
    # a set that names stop itself is kept as written, and the others are not extended
    own = C.load(FitConfig, None, {"model": {"stop": True}, "causes": {"collision_wall": ["distance", "stop"],
                                                                       "oscillation": ["turn"]}})
    assert own.element_causes() == {"collision_wall": ["distance", "stop"], "oscillation": ["turn"]}
    assert C.load(FitConfig, None, {}).element_causes() == C.load(FitConfig, None, {}).causes
    with pytest.raises(C.ConfigError, match="set model.stop"):
        C.load(FitConfig, None, {"causes": {"collision_wall": ["stop"]}})
    from training.fit_risk import input_rows

    f, cells = np.arange(18.0).reshape(3, 6), np.array([[0, 0, 0], [0, 0, 1], [0, 1, 1]])
    assert input_rows(tuple(risk.FEATURE_NAMES)) is None
    np.testing.assert_array_equal(input_rows(cfg.feature_names)(f, cells), np.column_stack([f, [0, 0, 1]]))


def test_results_table_and_readme_block(tmp_path):
    from training.evaluate import README_END, README_START, markdown, update_readme

    d = {"trials": 10, "successes": 7, "success_rate": 0.7, "success_ci": [0.397, 0.892], "failure_rate": 0.3,
         "failure_ci": [0.108, 0.603], "failure_reasons": {"oscillation": 2, "stuck": 1}}
    results = {"tasks": {"green": {
        "risk_aware_learned": d | {"predicted_risk": 0.31, "plan_seconds": 0.5},
        "rl": d | {"predicted_risk": None, "train_seconds": 12.0, "inference_seconds_per_episode": 0.002},
    }}}
    table = markdown(results)
    assert "| green | risk_aware_learned | 0.700 [0.397, 0.892] | 0.310 (in CI) |" in table
    assert "by the learned model: 1 of 1." in table
    over = {"tasks": {"red": {"additive": d | {"predicted_risk": 0.65, "plan_seconds": 0.1}}}}
    assert "0.650 (over by 0.047)" in markdown(over) and "by the learned model: 0 of 1." in markdown(over)
    both = {"tasks": {"red": {"risk_aware_learned": d | {"predicted_risk": 0.31, "plan_seconds": 0.1,
                                                         "predicted_by": "learned"},
                              "additive": d | {"predicted_risk": 0.65, "plan_seconds": 0.1, "predicted_by": "refined"}}}}
    t2 = markdown(both)
    assert "0.650 (over by 0.047) [refined]" in t2 and "(learned, pessimistic rows): 1 of 1" in t2
    assert "the other planners' paths): 0 of 1." in t2
    assert "oscillation 2, stuck 1" in table and "n/a (closed loop)" in table
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{README_START}\nold\n{README_END}\ntail\n")
    update_readme(readme, table, cmd="python training/evaluate.py")
    text = readme.read_text()
    assert "old" not in text and "risk_aware_learned" in text and text.endswith("tail\n")
    with pytest.raises(ValueError, match="results:start"):
        update_readme(_no_block(tmp_path), table, cmd="x")


def test_per_task_agent_config_and_goal_check():
    """rl_per_task needs a run for every task, and that run must have trained on the task's
    viewpoint alone; each method reads its own run folder."""
    from training import evaluate

    with pytest.raises(C.ConfigError, match=r"rl_task_runs has no run for task\(s\) \['red'\]"):
        C.load(evaluate.EvalConfig, None, {"rl_task_runs": {"green": "runs/g"}})
    # Without rl_per_task among the methods, a partial mapping is fine (nothing raised).
    C.load(evaluate.EvalConfig, None, {"methods": ["rl"], "rl_task_runs": {"green": "runs/g"}})
    ev = C.load(evaluate.EvalConfig, None, {"rl_run": "runs/all", "rl_task_runs": {"green": "runs/g", "red": "runs/r"}})
    assert ev.rl_folder("rl", "red") == ev.rl_folder("rl_stochastic", "red") == "runs/all"
    assert ev.rl_folder("rl_per_task", "red") == "runs/r"
    evaluate.check_task_agent({"goals": [[8, 2, 9]]}, "red", (8, 2, 9), "runs/r")
    for goals in ([[8, 8, 10], [8, 2, 9]], [[8, 8, 10]], []):
        with pytest.raises(ValueError, match="rl_per_task on 'red'"):
            evaluate.check_task_agent({"goals": goals}, "red", (8, 2, 9), "runs/r")


def test_task_seeds_depend_on_the_task_not_on_the_task_list():
    """A task's trial seeds come from its name in the scene, so ``tasks=[red]`` flies the same
    seeds as the red rows of the full table, and the default table keeps its streams."""
    import envs
    from training.collect_trials import trial_seed
    from training.evaluate import task_seeds

    scene = envs.Scene(envs.load_config(ROOT / "configs/staircase.yaml"))
    assert list(scene.viewpoint_cells) == ["red", "green"]  # scene order is not the stream order
    green, red = (task_seeds(scene, t, 1000, 5) for t in ("green", "red"))
    assert green == [trial_seed(1000, 0, k) for k in range(5)]
    assert red == [trial_seed(1000, 1, k) for k in range(5)]
    assert not set(green) & set(red) and len(set(red)) == 5
    assert task_seeds(scene, "red", 1000, 3) == red[:3] and task_seeds(scene, "red", 1001, 5) != red
    with pytest.raises(ValueError, match="unknown task 'blue'"):
        task_seeds(scene, "blue", 1000, 5)


def _no_block(tmp_path):
    f = tmp_path / "plain.md"
    f.write_text("no markers\n")
    return f


@pytest.mark.slow
def test_quick_end_to_end(tmp_path):
    """fit_risk, refine, train_rl and evaluate on tiny settings, chained (several minutes)."""
    from training import evaluate, train_rl

    fit_cfg = C.load(FitConfig, None, {
        "name": "t", "collect": {"out": str(tmp_path / "trials"), "train_paths": 5, "train_trials": 3,
                                 "eval_paths": 2, "eval_trials": 4, "max_states": 5, "shard_trials": 8},
        "model": {"interaction": "pairs", "stop": True, "members": 2, "max_epochs": 5, "patience": 2}})
    main(fit_cfg, out=tmp_path / "fit", progress=False)
    rl_cfg = C.load(train_rl.RLConfig, None, {"total_timesteps": 64, "n_envs": 1, "n_steps": 32,
                                              "batch_size": 16, "checkpoint_every": 0})
    train_rl.main(rl_cfg, out=tmp_path / "rl")
    rl_cfg = C.load(train_rl.RLConfig, None, {**C.to_dict(rl_cfg), "tasks": ["green"]})
    train_rl.main(rl_cfg, out=tmp_path / "rl_green")
    rl_cfg = C.load(train_rl.RLConfig, None, {**C.to_dict(rl_cfg), "tasks": ["red"]})
    train_rl.main(rl_cfg, out=tmp_path / "rl_red")
    from training import refine

    refine.main(C.load(refine.RefineConfig, None, {"fit_run": str(tmp_path / "fit"), "rounds": 1, "trials": 3,
                                                   "detour_trials": 2, "neighbours": 1}),
                out=tmp_path / "refine", progress=False)
    ev = C.load(evaluate.EvalConfig, None, {"trials": 3, "fit_run": str(tmp_path / "fit"),
                                            "refined_run": str(tmp_path / "refine"),
                                            "rl_run": str(tmp_path / "rl"),
                                            "rl_task_runs": {t: str(tmp_path / f"rl_{t}") for t in ("green", "red")}})
    d = evaluate.main(ev, out=tmp_path / "eval", progress=False)
    res = json.loads((d / "results.json").read_text())
    assert set(res["tasks"]) == {"green", "red"}
    for per in res["tasks"].values():
        assert set(per) == set(evaluate.METHODS)
        for m in per.values():
            assert m["trials"] == 3 and 0 <= m["success_rate"] <= 1
    assert (d / "paths.png").is_file() and (d / "failures.png").is_file()


def test_train_rl_resumes_from_checkpoint(tmp_path):
    """An interrupted RL run continues from its newest checkpoint instead of step 0."""
    from training import train_rl

    cfg = C.load(train_rl.RLConfig, None, {"total_timesteps": 64, "n_envs": 1, "n_steps": 32,
                                           "batch_size": 16, "checkpoint_every": 32, "max_episode_steps": 8})
    train_rl.main(cfg, out=tmp_path)
    assert train_rl.latest_checkpoint(tmp_path / "checkpoints", "ppo")[1] == 64
    import csv

    rows = list(csv.DictReader((tmp_path / "logs" / "progress.csv").open()))
    assert [int(r["time/total_timesteps"]) for r in rows] == [32, 64]  # SB3's own log, one row a rollout
    assert "rollout/success_rate" in rows[0] and (tmp_path / "logs" / "progress.json").is_file()
    other = C.load(train_rl.RLConfig, None, {**C.to_dict(cfg), "learning_rate": 1e-3})
    with pytest.raises(C.ConfigError, match="learning_rate"):
        train_rl.main(other, out=tmp_path, resume=True)  # another config: refuse to mix
    longer = C.load(train_rl.RLConfig, None, {**C.to_dict(cfg), "total_timesteps": 80})
    train_rl.main(longer, out=tmp_path, resume=True)
    info = json.loads((tmp_path / "train.json").read_text())
    assert info["resumed_from_steps"] == 64
    # the training time counts the first part too (SB3's time_elapsed at step 64 of its log)
    first = max(float(r["time/time_elapsed"]) for r in rows)
    assert info["train_seconds"] == pytest.approx(first + info["train_seconds_this_part"])
    assert train_rl.earlier_seconds(tmp_path, 32) == min(float(r["time/time_elapsed"]) for r in rows)
    assert (tmp_path / "logs_resumed_at_64" / "progress.csv").is_file()
    assert len((tmp_path / "logs" / "progress.csv").read_text().splitlines()) == 3  # the first part's kept
    from stable_baselines3 import PPO

    # PPO finishes its 32-step rollout: 80 asked, 96 taken, and train.json says so.
    assert PPO.load(tmp_path / "model.zip", device="cpu").num_timesteps == 96 == info["env_steps"]
    assert info["total_timesteps"] == 80 and 64 + train_rl.steps_to_run(longer, 80 - 64) == 96


def _potential(dist: np.ndarray, cell, coef: float) -> float | None:
    d = dist[tuple(cell)]
    return -coef * d if np.isfinite(d) else None


def test_goal_shaping_telescopes_to_progress():
    """Progress shaping: shaped return = true return + gamma^T phi(s_T) - phi(s_0) with
    phi = -coef * D and phi(s_T) kept when a flight fails (0 only at the goal), so
    failing closer to the goal scores higher; set_coef(0) gives back the env's reward."""
    import gymnasium as gym

    import envs  # noqa: F401
    from training.train_rl import GoalShaping
    from training.train_rl import geodesic_distance as train_rl_geodesic

    coef, gamma = 0.1, 0.9
    env = GoalShaping(gym.make("TetheredStair-v0", max_episode_steps=5), coef, gamma)
    rng = np.random.default_rng(3)
    finals = []
    for seed in (0, 1, 2):
        obs, info = env.reset(seed=seed)
        goal = env.unwrapped.goal
        dist = train_rl_geodesic(env.unwrapped.grid, goal, 26)
        phi0 = _potential(dist, info["cell"], coef)
        shaped = true = 0.0
        t, done = 0, False
        while not done:
            _, r, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
            reached = term and info["failure_reason"] is None
            shaped += gamma**t * r
            true += gamma**t * float(reached)
            t += 1
            done = term or trunc
        phi_t = -coef * env.distance(info["cell"])
        finals.append(phi_t)
        assert phi0 is not None
        assert shaped == pytest.approx(true + gamma**t * phi_t - phi0, abs=1e-9)
    assert any(f != 0 for f in finals)  # at least one episode ended off the goal, phi kept
    env.set_coef(0.0)
    env.reset(seed=5)
    _, r, *_ = env.step(0)
    assert r in (0.0, 1.0)
    with pytest.raises(ValueError, match="shaping coefficient"):
        env.set_coef(-1.0)
    env.close()


def test_episode_progress_towards_the_goal():
    """Greedy moves down the free-space distance: progress = 1 - D(closest)/D(start) > 0,
    reported in Monitor's end-of-episode record (what the learning curve plots)."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    import envs  # noqa: F401
    from training.train_rl import GoalShaping

    env = GoalShaping(Monitor(gym.make("TetheredStair-v0", max_episode_steps=2)), 0.0, 0.99)
    _, info = env.reset(seed=0)
    assert env.progress == 0.0
    d0 = env.distance(info["cell"])
    u = env.unwrapped
    for _ in range(2):
        cell = np.asarray(info["cell"])
        a = int(np.argmin([env.distance(cell + m) for m in u.moves]))
        _, r, term, trunc, info = env.step(a)
        assert r in (0.0, 1.0)  # coef 0: the env's own reward
        if term or trunc:
            break
    ep = info["episode"]
    assert 0.0 <= ep["progress"] <= 1.0 and ep["progress"] == env.progress
    assert info["failure_reason"] is None  # seed 0 flies both moves (deterministic)
    assert ep["progress"] == pytest.approx(1 - env.distance(info["cell"]) / d0) and ep["progress"] > 0
    env.close()


def test_shaping_anneals_to_zero():
    from training.train_rl import RLConfig, shaping_coef

    cfg = RLConfig(total_timesteps=1000, shaping=0.05, shaping_until=0.5)
    assert shaping_coef(cfg, 0) == pytest.approx(0.05)
    assert shaping_coef(cfg, 250) == pytest.approx(0.025)
    assert shaping_coef(cfg, 500) == 0.0 and shaping_coef(cfg, 900) == 0.0
    with pytest.raises(C.ConfigError, match="shaping_until"):
        C.load(RLConfig, None, {"shaping_until": 0})


def test_geodesic_distance_goes_around_walls():
    """The shaping's distance field: 0 at the goal, a move's length per step in the open, and
    longer than the straight line where a wall is in the way; inf in a walled-off pocket."""
    import risk
    from training.train_rl import geodesic_distance

    occ = np.zeros((7, 7, 1), bool)
    occ[3, 0:6, 0] = True  # a wall with a gap at y = 6
    occ[0:2, 5, 0] = True
    occ[1, 6, 0] = True  # (0, 6) is walled in
    grid = risk.OccupancyGrid(occ, resolution=1.0)
    d = geodesic_distance(grid, (0, 0, 0), 26)
    assert d[0, 0, 0] == 0 and d[1, 1, 0] == pytest.approx(np.sqrt(2)) and d[2, 0, 0] == 2
    assert d[4, 0, 0] > 4 + 1  # the straight line would be 4 cells; the way round is longer
    assert np.isinf(d[0, 6, 0]) and np.isinf(d[3, 0, 0])
    with pytest.raises(ValueError, match="not a free cell"):
        geodesic_distance(grid, (3, 0, 0), 26)


def test_rl_episodes_greedy_and_sampled_are_seeded(tmp_path):
    """Both RL rows of the evaluation replay exactly from the episode seed; the sampled
    policy's draws come from that seed too (not from the process's torch state)."""
    import torch

    from training import evaluate, train_rl

    cfg = C.load(train_rl.RLConfig, None, {"total_timesteps": 64, "n_envs": 1, "n_steps": 32,
                                           "batch_size": 16, "checkpoint_every": 0, "max_episode_steps": 6})
    train_rl.main(cfg, out=tmp_path)
    agent = evaluate._init_agent(str(ROOT / "configs/staircase.yaml"), str(tmp_path / "model.zip"), max_steps=6)
    goal = (8, 8, 10)

    def replay(det):
        eps = evaluate._episodes(agent, [(0, goal, 5, det), (1, goal, 6, det)])
        return [(i, {k: v for k, v in r.items() if k != "inference_seconds"}) for i, r in eps]

    for det in (True, False):
        torch.manual_seed(1)
        first = replay(det)
        torch.manual_seed(2)  # another process state: must not matter
        assert replay(det) == first
        assert all(len(r["cells"]) >= 2 for _, r in first)  # the agent moved


def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    from training import atomic

    f = tmp_path / "out.json"
    f.write_text("old")
    atomic.write_text(f, "new")
    assert f.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_evaluate_without_a_fit_run_names_the_command(tmp_path):
    from training import evaluate

    cfg = C.load(evaluate.EvalConfig, None, {"trials": 1, "fit_run": str(tmp_path / "none"), "methods": ["shortest"]})
    with pytest.raises(ValueError, match="run python training/fit_risk.py"):
        evaluate.main(cfg, out=tmp_path / "ev", progress=False)


def test_planning_model_reads_the_results_fit_run(tmp_path):
    from training.evaluate import planning_model

    f = tmp_path / "results.json"
    f.write_text(json.dumps({"tasks": {}, "config": {"fit_run": str(tmp_path / "fit")}}))
    assert planning_model(f) == tmp_path / "fit" / "model.pt"
    f.write_text(json.dumps({"tasks": {}}))
    with pytest.raises(ValueError, match="not a results file"):
        planning_model(f)


def test_wilson_interval_holds_the_observed_rate_exactly():
    """At 0 or n failures rounding left the bound 5.6e-17 past the rate (0 of 3: lower
    bound above 0.0); the interval must hold the rate itself, for every count."""
    from training.metrics import wilson_interval

    for n in (1, 3, 7, 60, 200):
        k = np.arange(n + 1)
        lo, hi = wilson_interval(k, np.full(n + 1, n))
        assert np.all(lo <= k / n) and np.all(k / n <= hi)
        assert lo[0] == 0.0 and hi[-1] == 1.0


def test_ece_of_counts_is_ece_on_the_trials_and_the_null_floor_behaves():
    from training.metrics import ece, ece_null, ece_of_counts

    rng = np.random.default_rng(3)
    r = rng.uniform(0, 1, 12)
    n = rng.integers(1, 30, 12)
    k = rng.binomial(n, rng.uniform(0, 1, 12))
    pred = np.repeat(r, n)
    y = np.concatenate([np.r_[np.ones(a), np.zeros(b - a)] for a, b in zip(k, n)])
    assert ece_of_counts(k, n, r) == pytest.approx(ece(pred, y), abs=1e-12)
    # a calibrated model on many trials per path: the floor vanishes; path over-dispersion raises it
    few = ece_null(r, np.full(12, 10), 0.0, seed=1)
    many = ece_null(r, np.full(12, 100_000), 0.0, seed=1)
    wide = ece_null(r, np.full(12, 100_000), 0.2, seed=1)
    assert many["median"] < 0.005 < few["median"] and wide["median"] > 0.05
    assert ece_null(r, np.full(12, 10), 0.0, seed=1) == few  # seeded
    assert ece_null(r, np.full(12, 100), 0.0, observed=0.5, seed=1)["p_value"] == 0.0
    for bad, msg in (({"dispersion": 1.0}, "dispersion"), ({"dispersion": float("nan")}, "dispersion"),
                     ({"draws": 0}, "draws")):
        with pytest.raises(ValueError, match=msg):
            ece_null(r, np.full(12, 10), **({"dispersion": 0.0} | bad))
    with pytest.raises(ValueError, match="predicted must be probabilities"):
        ece_null(np.r_[r[:-1], 1.5], np.full(12, 10), 0.0)
    with pytest.raises(ValueError, match="trials >= 1"):
        ece_null(r, np.zeros(12, int), 0.0)


def _plan_trials(plans: dict, per_path: int = 3):
    """Trials of ``plans`` (path id -> cells), ``per_path`` each, all successes."""
    from training.shards import Trials

    ids = np.repeat(sorted(plans), per_path)
    cells = [np.asarray(plans[int(i)]["cells"], dtype=np.int64) for i in ids]
    return Trials(job=np.arange(len(ids)), path_id=ids.astype(np.int64), seed=np.arange(len(ids)),
                  fail=np.full(len(ids), -1), reason=np.array([""] * len(ids)),
                  length=np.array([len(c) for c in cells]), cells=np.concatenate(cells),
                  features=np.zeros((sum(len(c) for c in cells), 6)))


def test_held_out_paths_that_repeat_a_training_path_are_not_held_out():
    """Held out means paths the model never trained on: an eval path with the cells of a
    training path is scored neither way; its trials are in no mask."""
    from training.fit_risk import repeated_paths, split_trials

    a, b, c, d = ([[0, 0, 0], [0, 0, i]] for i in range(1, 5))
    plans = {0: {"split": "eval", "cells": a}, 1: {"split": "eval", "cells": c}, 2: {"split": "eval", "cells": a},
             3: {"split": "train", "cells": b}, 4: {"split": "train", "cells": c}, 5: {"split": "train", "cells": d}}
    assert repeated_paths(plans) == {1}
    trials = _plan_trials(plans)
    tr, va, ev = split_trials(trials, plans, seed=0, val_fraction=0.34)
    assert sorted(set(trials.path_id[ev].tolist())) == [0, 2]  # a repeat within the eval paths stays
    assert not (tr | va | ev)[trials.path_id == 1].any()
    assert sorted(set(trials.path_id[tr | va].tolist())) == [3, 4, 5] and not (tr & va).any()
    plans[0]["cells"] = plans[2]["cells"] = b
    with pytest.raises(ValueError, match="every held-out path repeats a training path"):
        split_trials(_plan_trials(plans), plans, seed=0, val_fraction=0.34)


def test_validation_is_split_by_route_not_by_path_id():
    """Two path ids that drew one route are one unit: never one on each side of the
    train / validation split (main's split by path id put 36 of 128 validation paths on a
    route it also fitted); the validation routes fill the requested share of training paths."""
    from training.fit_risk import route_ids, split_trials

    routes = [[[0, 0, 0], [0, 0, i]] for i in range(1, 11)]
    plans = {0: {"split": "eval", "cells": [[0, 0, 0], [0, 1, 0]]}}
    for pid in range(1, 21):  # 20 training path ids on 10 routes: each route drawn twice
        plans[pid] = {"split": "train", "cells": routes[(pid * 7) % 10]}
    trials = _plan_trials(plans)
    r = route_ids(trials)
    assert len(set(r[trials.path_id > 0].tolist())) == 10
    for pid in range(1, 21):  # the route id is the smallest path id of the route
        twin = min(q for q in range(1, 21) if plans[q]["cells"] == plans[pid]["cells"])
        assert set(r[trials.path_id == pid].tolist()) == {twin}
    for seed in range(5):
        tr, va, _ = split_trials(trials, plans, seed=seed, val_fraction=0.2)
        assert not set(r[tr].tolist()) & set(r[va].tolist())
        assert len(set(trials.path_id[va].tolist())) == 4  # 2 routes of 2 path ids: 20% of 20 paths
    assert [split_trials(trials, plans, 3, 0.2)[1].tolist()] == [split_trials(trials, plans, 3, 0.2)[1].tolist()]
    plans = {0: plans[0], 1: plans[1], 2: {"split": "train", "cells": plans[1]["cells"]}}
    with pytest.raises(ValueError, match="two distinct training routes"):
        split_trials(_plan_trials(plans), plans, seed=0, val_fraction=0.2)