"""Training on more than one scene (``extra_train``), configs/staircase_boom.yaml, and the
over-dispersion bound of the intervals (``model.dispersion_confidence``)."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import envs
from training import config as C
from training.fit_risk import EXTRA_ID_BASE, FitConfig, extra_trials, fit_split, main
from training.shards import Trials

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "configs" / "staircase.yaml"
BOOM = ROOT / "configs" / "staircase_boom.yaml"


def test_boom_scene_is_the_staircase_with_the_camera_moved():
    """Only the scene's name and the camera differ: same geometry, robot, anchor, tasks and
    physics, so what the extra scene teaches is line of sight apart from the tether."""
    a, b = (envs.load_config(f).to_dict() for f in (DEFAULT, BOOM))
    assert a["scene"]["robot"]["camera"] != b["scene"]["robot"]["camera"]
    a["scene"]["robot"].pop("camera"), b["scene"]["robot"].pop("camera")
    a.pop("name"), b.pop("name")
    assert a == b
    ra, rb = (yaml.safe_load(f.read_text()) for f in (DEFAULT, BOOM))
    assert {k: v for k, v in ra.items() if k != "name" and k != "scene"} == {
        k: v for k, v in rb.items() if k != "name" and k != "scene"}


def _study(name: str):
    """A script of studies/ as a module (studies/ is not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "studies" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_boom_scene_separates_occlusion_from_the_bent_tether():
    """What the scene is for (studies/occlusion_bend.py): in the staircase an occluded state
    is a state with a bent tether; with the boom low, many occluded states have a straight one."""
    study = _study("occlusion_bend")
    stair = study.occlusion_and_bend(str(DEFAULT), 45, 0)
    boom = study.occlusion_and_bend(str(BOOM), 45, 0)
    assert stair["occluded_bent"] > 0.9 and stair["corr_visibility_bend"] < -0.8
    assert boom["occluded"] * boom["states"] >= 20 and boom["occluded_bent"] < 0.7
    assert boom["corr_visibility_bend"] > -0.6 and boom["occluded_straight_share"] > 0.02
    with pytest.raises(ValueError, match="--paths must be >= 2"):
        study.main([str(BOOM), "--paths", "1"])


def _trials(plans: dict, per_path: int = 2, fail_every: int = 3) -> Trials:
    ids = np.repeat(sorted(plans), per_path)
    cells = [np.asarray(plans[int(i)]["cells"], dtype=np.int64) for i in ids]
    fail = np.array([1 if t % fail_every == 0 else -1 for t in range(len(ids))])
    return Trials(job=np.arange(len(ids)), path_id=ids.astype(np.int64), seed=np.arange(len(ids)), fail=fail,
                  reason=np.array(["collision_wall" if f >= 0 else "" for f in fail]),
                  length=np.array([len(c) for c in cells]), cells=np.concatenate(cells),
                  features=np.abs(np.random.default_rng(0).normal(size=(sum(len(c) for c in cells), 6))))


def _route(i: int) -> list:
    return [[0, 0, 0], [0, 1, i], [1, 1, i]]


def test_fit_split_joins_extra_routes_to_training_and_validation_only():
    cfg = C.load(FitConfig, None, {"model": {"interaction": "pairs", "stop": True},
                                   "extra_train": [{"scene": "configs/staircase_boom.yaml", "out": "runs/trials/x",
                                                    "train_paths": 10, "eval_paths": 0}]})
    plans = {0: {"split": "eval", "cells": _route(99)}, 1: {"split": "eval", "cells": _route(98)}}
    plans |= {i: {"split": "train", "cells": _route(i % 8)} for i in range(2, 22)}
    main_t = _trials(plans)
    extra = _trials({i: {"split": "train", "cells": _route(50 + i % 6)} for i in range(10)})
    fs = fit_split(cfg, main_t, plans, [extra])
    n_main = int(fs.masks[0].sum() + fs.masks[1].sum())
    assert len(fs.train_groups) + len(fs.val_groups) == n_main + len(extra)
    assert fs.train.features.shape[0] == len(fs.train_groups) and fs.val.features.shape[0] == len(fs.val_groups)
    assert not set(fs.train_groups.tolist()) & set(fs.val_groups.tolist())  # a route on one side only
    extra_groups = [g for g in np.r_[fs.train_groups, fs.val_groups] if g >= EXTRA_ID_BASE]
    assert len(set(extra_groups)) == 6  # six routes, offset past every main and refine path id
    assert set(fs.eval_trials.path_id.tolist()) == {0, 1}  # held-out: the main scene's alone
    assert fs.counts["configs/staircase_boom.yaml"]["val"] > 0
    assert fs.train.features.shape[2] == len(cfg.feature_names)
    added = _trials({1_000_000: {"split": "train", "cells": _route(3)}}, per_path=4)
    fs2 = fit_split(cfg, main_t, plans, [extra], added=added)
    assert len(fs2.train_groups) == len(fs.train_groups) + 4
    # a refine trial on a fitted route is that route, not a route of its own
    n_fit = int(fs.masks[0].sum())
    assert set(fs2.train_groups[n_fit:n_fit + 4].tolist()) <= set(fs2.train_groups[:n_fit].tolist())
    with pytest.raises(ValueError, match="extra_train names 1 collections, got trials of 0"):
        fit_split(cfg, main_t, plans, [])


@pytest.mark.parametrize("extra, match", [
    ({"eval_paths": 5}, r"extra_train\[0\].eval_paths must be 0"),
    ({"train_paths": 1}, r"extra_train\[0\].train_paths must be >= 2"),
    ({"out": "runs/trials/default"}, r"extra_train\[0\].out .* another collection"),
    ({"scenes": "x"}, "unknown config key"),
])
def test_extra_train_settings_are_checked(extra, match):
    e = {"scene": "configs/staircase_boom.yaml", "out": "runs/trials/boom", "eval_paths": 0} | extra
    with pytest.raises(C.ConfigError, match=match):
        C.load(FitConfig, None, {"collect": {"out": "runs/trials/default"}, "extra_train": [e]})


def test_missing_extra_trials_name_the_folder_and_the_command(tmp_path):
    cfg = C.load(FitConfig, None, {"extra_train": [{"scene": "configs/staircase_boom.yaml", "eval_paths": 0,
                                                    "out": str(tmp_path / "nothing")}]})
    with pytest.raises(ValueError, match=r"extra_train\[0\]: the trials of configs/staircase_boom.yaml in .*nothing "
                                         r"are missing: make them with `python training/fit_risk.py"):
        extra_trials(cfg)


def test_fit_with_an_extra_scene_end_to_end(tmp_path):
    """The main job with an extra training scene: it is collected in its own folder and scene,
    joins training and validation, and the held-out paths stay the main scene's."""
    cfg = C.load(FitConfig, None, {
        "name": "t", "collect": {"out": str(tmp_path / "trials"), "train_paths": 5, "train_trials": 2,
                                 "eval_paths": 2, "eval_trials": 3, "max_states": 5, "shard_trials": 8, "workers": 2},
        "extra_train": [{"scene": "configs/staircase_boom.yaml", "out": str(tmp_path / "boom"), "train_paths": 4,
                         "train_trials": 2, "eval_paths": 0, "max_states": 5, "shard_trials": 8}],
        "model": {"interaction": "pairs", "stop": True, "tether_bend": True, "members": 2, "max_pairs": 1,
                  "dispersion_confidence": 0.9},
    })
    d = main(cfg, out=tmp_path / "run", progress=False)
    m = json.loads((d / "metrics.json").read_text())
    boom = m["trials_by_collection"]["configs/staircase_boom.yaml"]
    assert boom["train"] + boom["val"] == 8 and boom["val"] >= 2
    assert m["trials"]["train"] + m["trials"]["val"] == 10 + 8 and m["trials"]["eval"] <= 6
    assert set(m["held_out_paths"]) <= {"0", "1"}
    plan = json.loads((tmp_path / "boom" / "plan.json").read_text())
    assert {p["split"] for p in plan["paths"]} == {"train"} and plan["config"]["scene"] == "configs/staircase_boom.yaml"
    from risk.learned import load_model

    model = load_model(d / "model.pt")
    assert model.config["run"]["extra_train"][0]["scene"] == "configs/staircase_boom.yaml"
    assert model.dispersion >= 0


def test_dispersion_bound_is_the_upper_end_of_phis_interval():
    """``dispersion_confidence``: phi as the largest value the data do not reject, never below
    the MLE, and the wider the confidence the larger; None keeps the MLE."""
    from risk.decomposed_fit import DecomposedFitConfig, dispersion_interval, dispersion_mle

    rng = np.random.default_rng(1)
    r = rng.uniform(0.1, 0.6, 60)
    n = np.full(60, 5)
    k = rng.binomial(n, np.clip(r + rng.normal(0, 0.1, 60), 0, 1))
    mle = dispersion_mle(k, n, r)
    lo90, hi90 = dispersion_interval(k, n, r, 0.9)
    _, hi99 = dispersion_interval(k, n, r, 0.99)
    assert lo90 <= mle <= hi90 < hi99
    with pytest.raises(ValueError, match="model.dispersion_confidence must be in"):
        DecomposedFitConfig(dispersion_confidence=1.0).validate()
    with pytest.raises(C.ConfigError, match="model.dispersion_confidence must be in"):
        C.load(FitConfig, None, {"model": {"dispersion_confidence": 0.0}})


def test_one_standard_error_rule_picks_the_most_regularised_run_within_noise():
    sc = _study("setting_choice")
    rng = np.random.default_rng(0)
    base = rng.uniform(5, 10, 40)
    per_route = {"light": dict(enumerate(base)),
                 "medium": dict(enumerate(base + np.where(np.arange(40) % 2, -0.98, 1.02))),  # a noisy tie
                 "heavy": dict(enumerate(base + 3.0))}                        # clearly worse
    best, chosen, fig = sc.choose(per_route, trials=200)
    assert best == "light" and fig["light"]["minus_best"] == 0
    assert chosen == "medium" and fig["medium"]["minus_best"] <= fig["medium"]["se"]
    assert fig["heavy"]["minus_best"] == pytest.approx(3.0 * 40 / 200) and fig["heavy"]["minus_best"] > fig["heavy"]["se"]
    assert sc.choose(per_route, 200, "min")[1] == "light"
    with pytest.raises(ValueError, match="different validation routes"):
        sc.choose({"a": {0: 1.0}, "b": {1: 1.0}}, 10)


def test_outcome_nll_is_the_generic_likelihood_of_each_trial():
    """A failure at state j costs the hazards before it and -log(1 - exp(-H_j)); a success
    all of its hazards; summed per group."""
    import torch

    sc = _study("setting_choice")

    class Flat:  # hazard 0.1 per element, two elements: H = 0.2 per state
        def hazards(self, rows):
            return np.full((len(rows), 2), 0.1)

    batch = type("B", (), {})()
    batch.features = torch.zeros((2, 3, 1))
    batch.full_mask = torch.tensor([[True, True, True], [True, True, False]])
    batch.fail_index = torch.tensor([-1, 1])
    got = sc.route_outcome_nll(Flat(), batch, np.array([7, 7]))
    assert got == {7: pytest.approx(0.6 + 0.2 - np.log(1 - np.exp(-0.2)))}
