"""Learn r_k from simulated trials: ``python training/fit_risk.py`` (the project's main job).

Collects (or reuses) labelled TetheredStair trials, fits :class:`risk.learned.LearnedRisk`
by the paper's likelihood, and evaluates calibration on held-out paths against the
hand-set default curves and an additive-risk model fitted on the same data. Writes to
``runs/<name>/`` (or ``--out DIR``): ``model.pt``, ``metrics.json``, ``config.yaml``,
``reliability.png``, ``curves.png``, ``viewpoints.png``, ``viewpoints.txt``, and the per-epoch
losses of both fitted models (``history.json``, ``loss.png``). ``metrics.json`` is written
last: a folder without it is unfinished (an earlier run's is removed before anything else is
written). The output folder is held (:mod:`training.lock`) for the whole run, and the trial
folder while trials are collected: a second run on either fails at once, naming the first.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import yaml

import risk
from risk.features import STOP, TETHER_BEND
from risk.learned import TrialBatch, fit_learned_risk
from training import atomic, lock
from training import config as C
from training.collect_trials import (
    CollectConfig,
    check_scene,
    collect_into,
    executor,
    hold_folder,
    resolve,
    scene_context,
)
from training.executor import ExecutorError, add_arguments
from training.log import LOGGER, add_quiet, quiet_requested, setup
from training.metrics import brier, ece, ece_null, per_path
from training.shards import PLAN_FILE, ShardPlan, Trials, load_trials

__all__ = ["ModelConfig", "FitConfig", "main", "DEFAULT_CAUSES", "load_plans", "repeated_paths", "split_trials",
           "trial_batch", "input_rows", "METRICS"]

METRICS = "metrics.json"
"""The file the job writes last: a run folder without it is unfinished."""
INTERACTIONS = ("pairs", "mlp", "none")
"""The values of ``model.interaction`` (see :class:`ModelConfig`)."""
MAX_HIDDEN, MAX_LR, MAX_EPOCHS, MAX_BATCH = 1024, 1.0, 100_000, 10_000_000
"""Upper bounds of the model settings (the configs use 16, 0.02, 300 and 4096): a width whose
heads would not fit in memory, a step size that can only diverge, a run of days."""

# Which elements a failure reason points to (the cause-specific likelihood term). A reason
# not listed here (e.g. "stuck") is treated as "any element" (the paper's generic term).
# A contact or a near-collision abort is the vehicle pushed into a surface: clearance and
# line of sight (the localisation noise). Loss of control (a tilt past the limit, or, when
# that detector is on, a sustained oscillation) is the flight itself: the move, the turn, the
# cable's length. A tether-contact failure (any failure while a link is snagged or the cable
# is bent over an edge: envs/failure.py) is put on the contact element alone: with the
# length in this set too, the length head took the contacts' share (the contact head fitted
# r = 0 at every count) and over-predicted clean long paths through the open middle.
DEFAULT_CAUSES: dict[str, list[str]] = {
    "collision_wall": ["distance", "visibility"],
    "collision_railing": ["distance", "visibility"],
    "near_collision": ["distance", "visibility"],
    "loss_of_control": ["action_length", "turn", "tether_length"],
    "oscillation": ["action_length", "turn", "tether_length"],
    "tether_contact": ["tether_contacts"],
}


@dataclass
class ModelConfig:
    """Model and optimiser settings."""

    hidden: int = 16
    """Width of each head's hidden layers."""
    lr: float = 0.02
    """Adam learning rate."""
    max_epochs: int = 300
    """Upper bound on epochs."""
    patience: int = 25
    """Early stopping: epochs without validation improvement."""
    batch_size: int = 4096
    """Trials per gradient step."""
    val_fraction: float = 0.2
    """Share of training paths held out for early stopping (split by path, not trial)."""
    interaction: bool | str = "none"
    """How the model carries what a product of one-feature curves cannot:

    * ``"pairs"`` (``configs/fit_risk.yaml``, the main job): :class:`risk.decomposed.DecomposedRisk`,
      one-feature curves plus named pair elements chosen by validation likelihood, purified,
      with a bootstrap ensemble (``members``) for intervals;
    * ``"mlp"``: :class:`risk.learned.LearnedRisk` with the black-box joint head over all
      features (the ``"interaction"`` element), for comparison only (``true`` means this);
    * ``"none"`` (this default; ``false`` means it): the one-feature MLP curves alone."""
    members: int = 8
    """``pairs``: ensemble members (bootstrap refits over training paths), >= 1."""
    pairs: list[str] | None = None
    """``pairs``: the pair elements to use (``["distance:stop", ...]``); None chooses them by
    ranking and validation likelihood (risk.decomposed_fit)."""
    max_pairs: int = 8
    """``pairs``: most pair elements the selection keeps."""
    min_gain: float = 0.002
    """``pairs``: validation NLL gain [nats per trial] a pair must bring to be kept."""
    min_z: float = 1.645
    """``pairs``: and the z-score that gain must reach over validation paths, 1.645 a one-sided
    5% test (risk.decomposed_fit.path_gain); 0 keeps any gain of ``min_gain``."""
    pair_knots: int = 16
    """``pairs``: knots per pair axis (the distinct lattice values when there are as few)."""
    smooth: float = 0.001
    """``pairs``: roughness penalty on the tables' knot hazards."""
    dispersion_confidence: float | None = None
    """``pairs``: the path over-dispersion phi that widens the intervals is the upper end of
    its profile-likelihood interval at this confidence (:func:`risk.decomposed_fit.fit_dispersion`);
    None (this default) takes its maximum-likelihood value. With few trials per validation
    route phi is poorly determined (main job: MLE 0.006, 90% interval [0, 0.068]), and the
    MLE's intervals are too narrow where the features miss something; ``configs/fit_risk.yaml``
    sets 0.9."""
    stop: bool = False
    """Add the stop element (``risk.features.STOP``: 1 at a path's last state, where the UAV
    brakes to rest and hovers until settled; the paper's features cannot tell that state
    from a pass through the same cell). With ``interaction`` the joint head sees the flag
    too. Unless ``causes`` names it, it joins every reason's cause set: the hover can end in
    any failure. Off (this default): the paper's six; ``configs/fit_risk.yaml`` turns it on
    (docs/learned-risk.md says why)."""
    tether_bend: bool = False
    """``pairs``: add the tether-bend element (``risk.features.TETHER_BEND``, the taut
    tether's total bend at its contacts [rad]), a traverse curve the pair ranking may pair
    with the others. Unless ``causes`` names it, it joins every cause set that names
    ``tether_length`` or ``tether_contacts``. The rows then need the training scene
    (computed from each trial's cells). Off (this default); docs/learned-risk.md has what
    it does."""

    @property
    def kind(self) -> str:
        """``interaction`` as one of ``"pairs"``, ``"mlp"``, ``"none"``."""
        if isinstance(self.interaction, bool):
            return "mlp" if self.interaction else "none"
        return self.interaction

    def decomposed(self, seed: int):
        """The :class:`risk.decomposed_fit.DecomposedFitConfig` of these settings."""
        from risk.decomposed_fit import DecomposedFitConfig

        return DecomposedFitConfig(members=self.members, pairs=self.pairs, max_pairs=self.max_pairs,
                                   min_gain=self.min_gain, min_z=self.min_z, pair_knots=self.pair_knots, smooth=self.smooth,
                                   dispersion_confidence=self.dispersion_confidence, seed=seed)

    def validate(self) -> None:
        if self.kind not in INTERACTIONS:
            raise C.ConfigError(f"model.interaction must be one of {list(INTERACTIONS)} (or true/false), "
                                f"got {C.short_repr(self.interaction)}")
        if self.members < 1:
            raise C.ConfigError(f"model.members (ensemble size) must be >= 1, got {self.members}")
        C.check_at_most(self.members, 256, "model.members")
        if not (self.min_z >= 0 and self.min_z < float("inf")):
            raise C.ConfigError(f"model.min_z must be a finite number >= 0, got {C.short_repr(self.min_z)}")
        if self.max_pairs < 0 or self.pair_knots < 2 or self.min_gain < 0 or self.smooth < 0:
            raise C.ConfigError("model.max_pairs must be >= 0, model.pair_knots >= 2, model.min_gain and "
                                f"model.smooth >= 0; got {self.max_pairs}, {self.pair_knots}, {self.min_gain}, "
                                f"{self.smooth}")
        C.check_at_most(self.pair_knots, 64, "model.pair_knots")
        if self.dispersion_confidence is not None and not 0 < self.dispersion_confidence < 1:
            raise C.ConfigError("model.dispersion_confidence must be in (0, 1) or null (the maximum-likelihood phi), "
                                f"got {C.short_repr(self.dispersion_confidence)}")
        if not 0 < self.val_fraction < 1:
            raise C.ConfigError(f"model.val_fraction must be in (0, 1), got {self.val_fraction}")
        for k in ("hidden", "max_epochs", "patience", "batch_size"):
            if getattr(self, k) < 1:
                raise C.ConfigError(f"model.{k} must be >= 1, got {getattr(self, k)}")
        for k, hi in (("hidden", MAX_HIDDEN), ("max_epochs", MAX_EPOCHS), ("patience", MAX_EPOCHS),
                      ("batch_size", MAX_BATCH)):
            C.check_at_most(getattr(self, k), hi, f"model.{k}")
        if self.lr <= 0:
            raise C.ConfigError(f"model.lr must be positive, got {self.lr}")
        if self.lr > MAX_LR:
            raise C.ConfigError(f"model.lr must be at most {MAX_LR} (Adam's step size), got {C.short_repr(self.lr)}")
        if self.tether_bend is not True and self.tether_bend is not False:
            raise C.ConfigError(f"model.tether_bend must be true or false, got {C.short_repr(self.tether_bend)}")
        if self.tether_bend and self.kind != "pairs":
            raise C.ConfigError(f"model.tether_bend needs model.interaction: pairs (the planners have no element "
                                f"of a {self.kind!r} head over the bend), got {self.kind!r}")


@dataclass
class FitConfig:
    """Everything of one fit_risk run (YAML files in configs/ override these defaults)."""

    name: str = "default"
    """Run name: outputs go to runs/<name>/ unless --out is given."""
    seed: int = 0
    """Seeds the train/validation split and the model (0 .. 2**32 - 1)."""
    collect: CollectConfig = field(default_factory=CollectConfig)
    """Trial collection (training.collect_trials.CollectConfig)."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """Model settings."""
    causes: dict[str, list[str]] = field(default_factory=lambda: {k: list(v) for k, v in DEFAULT_CAUSES.items()})
    """Failure reason -> elements it points to (others: any element)."""
    extra_train: list[CollectConfig] = field(default_factory=list)
    """Further collections whose paths only train (each ``train_paths`` x ``train_trials`` in
    its own ``scene``, ``eval_paths: 0``, its own ``out``): their routes join the fitting and
    validation sets (split by route as ``collect``'s are), never the held-out evaluation,
    which stays on ``collect``'s scene. For elements that one scene cannot tell apart
    (``configs/fit_risk.yaml``: the staircase with the carrier's camera boom at another
    extension, docs/learned-risk.md). Empty (this default): ``collect`` alone."""

    def validate(self) -> None:
        C.check_seed(self.seed)  # numpy's split and torch.manual_seed
        outs = [resolve(self.collect.out)]
        for i, ec in enumerate(self.extra_train):
            if ec.eval_paths != 0:
                raise C.ConfigError(f"extra_train[{i}].eval_paths must be 0 (its paths only train; held-out paths "
                                    f"are collect's), got {ec.eval_paths}")
            if ec.train_paths < 2:
                raise C.ConfigError(f"extra_train[{i}].train_paths must be >= 2 (split into fitting and validation "
                                    f"routes), got {ec.train_paths}")
            if resolve(ec.out) in outs:
                raise C.ConfigError(f"extra_train[{i}].out ({ec.out}) is the folder of another collection of this "
                                    "run: give each collection its own")
            outs.append(resolve(ec.out))
        if not isinstance(self.causes, dict):
            raise C.ConfigError("causes must map failure reasons to lists of element names")
        known = self.feature_names
        for reason, els in self.causes.items():
            bad = [e for e in els if e not in known]
            if bad or not els:
                raise C.ConfigError(f"causes.{reason}: unknown or empty elements {C.short_repr(bad)}; known: {known}"
                                    + (" (stop: set model.stop)" if "stop" in bad else ""))

        if self.model.pairs is not None:
            if self.model.kind != "pairs":
                raise C.ConfigError(f"model.pairs is set but model.interaction is {self.model.kind!r}, not 'pairs'")
            from risk.decomposed import check_pairs

            try:
                check_pairs(self.model.pairs, known)
            except ValueError as e:
                raise C.ConfigError(f"model.pairs: {e}") from None

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The model's features: the paper's six, then ``stop`` with ``model.stop`` and
        ``tether_bend`` with ``model.tether_bend``."""
        return (tuple(risk.FEATURE_NAMES) + ((STOP,) if self.model.stop else ())
                + ((TETHER_BEND,) if self.model.tether_bend else ()))

    def element_causes(self) -> dict[str, list[str]]:
        """``causes`` as the fit uses them: with ``model.stop`` and no set naming ``stop``,
        ``stop`` joins every set (see :attr:`ModelConfig.stop`)."""
        out = {r: list(els) for r, els in self.causes.items()}
        if self.model.stop and not any(STOP in els for els in out.values()):
            out = {r: [*els, STOP] for r, els in out.items()}
        if self.model.tether_bend and not any(TETHER_BEND in els for els in out.values()):
            tether = ("tether_length", "tether_contacts")
            out = {r: [*els, TETHER_BEND] if any(e in tether for e in els) else els for r, els in out.items()}
        return out

    def scene_context(self, collect: CollectConfig | None = None):
        """The :class:`risk.FeatureContext` of ``collect``'s scene (default: the main
        collection's) when the rows need it (a ``tether_bend`` column), else None (the trial
        records' features suffice)."""
        if TETHER_BEND not in self.feature_names:
            return None
        c = collect or self.collect
        return scene_context(c.scene, c.physics)


def input_rows(names: tuple[str, ...], ctx=None):
    """``(features, cells) -> rows``: a trial's (n, 6) paper features and (n, ndim) cells to
    the model's rows of columns ``names`` (:func:`risk.feature_rows`); ``ctx``, the training
    scene's FeatureContext, is needed for a column beyond the six and ``stop``
    (:meth:`FitConfig.scene_context`)."""
    if tuple(names) == tuple(risk.FEATURE_NAMES):
        return None
    return lambda f, cells: risk.feature_rows(ctx, cells, names, f)


def trial_batch(trials: Trials, causes: dict, names: tuple[str, ...] = tuple(risk.FEATURE_NAMES),
                transform=None) -> TrialBatch:
    """Trials as a padded :class:`TrialBatch` for the likelihood, with each failure's cause
    set (``causes``: reason -> element names among ``names``). ``transform(features, cells)``
    maps a trial's (n, 6) feature rows and (n, ndim) cells to the (n, len(names)) rows of
    another element set (e.g. with an extra traverse feature); None keeps the paper's six."""
    return batch_of([(trials, transform)], causes, names)


def batch_of(parts: list[tuple], causes: dict, names: tuple[str, ...] = tuple(risk.FEATURE_NAMES)) -> TrialBatch:
    """One :class:`TrialBatch` of several ``(trials, transform)`` parts in order (each part's
    rows made as :func:`trial_batch` makes them, e.g. in its own scene): trials of several
    collections in one fit. A ``transform`` that is a FeatureContext or None is turned into
    the rows of ``names`` in that scene (:func:`input_rows`)."""
    col = {n: i for i, n in enumerate(names)}
    feats, fails, cs = [], [], []
    for trials, transform in parts:
        if transform is not None and not callable(transform):
            transform = input_rows(names, transform)
        elif transform is None and tuple(names) != tuple(risk.FEATURE_NAMES):
            transform = input_rows(names, None)
        f = [trials.trial_features(t) for t in range(len(trials))]
        if transform is not None:
            f = [transform(x, trials.trial_cells(t)) for t, x in enumerate(f)]
        feats += f
        fails += [None if x < 0 else int(x) for x in trials.fail]
        cs += [[col[e] for e in causes[r]] if r in causes else None for r in trials.reason]
    return TrialBatch.from_trials(feats, fails, cs, n_features=len(names))


def load_plans(trial_dir: Path) -> dict[int, dict]:
    """The path plan of a trial folder (``plan.json``), by path id."""
    return {p["path_id"]: p for p in json.loads((Path(trial_dir) / "plan.json").read_text())["paths"]}


def model_trials(cfg: FitConfig, model, model_path: Path, who: str) -> tuple[Trials, dict[int, dict]]:
    """The model's own training trials (all shards of ``collect.out`` of its fit config
    ``cfg``) and their plan; ``who`` (the flag or key asking) starts every error.

    Raises ValueError naming the folder and the command that makes it when it is missing or
    incomplete, and (:class:`training.shards.ShardError`) naming a shard that is not of the
    model's collection (another collection hash) or not of the folder's plan."""
    folder = resolve(cfg.collect.out)
    make = "make them with `python training/fit_risk.py" + (
        "`" if cfg.name == "default" else f" --config <the config of run {cfg.name!r}>`") + " (it resumes a partial one)"
    plan = ShardPlan.load(folder)
    if plan is None:
        raise ValueError(f"{who}: the training trials of {model_path} (collect.out = {folder}) are missing, "
                         f"no {PLAN_FILE} there: {make}")
    have = len(list(folder.glob("shard_*.npz")))
    if have < len(plan):
        raise ValueError(f"{who}: the training trials in {folder} are incomplete ({have} of {len(plan)} "
                         f"shards): {make}")
    h = model.config.get("scene_config_hash")
    trials, _ = load_trials(folder, expect={"collect_hash": h} if h is not None else None)
    return trials, load_plans(folder)


def repeated_paths(plans: dict[int, dict]) -> set[int]:
    """Ids of the plan's eval paths whose cells are those of one of its training paths. The
    plan draws its families independently, and a drawn route can come out as a route drawn
    for training (the ``planner`` and ``shortest`` families often do): such a path is not one
    the model never trained on, only other trials of it."""
    train = {tuple(map(tuple, p["cells"])) for p in plans.values() if p["split"] == "train"}
    return {int(i) for i, p in plans.items() if p["split"] == "eval" and tuple(map(tuple, p["cells"])) in train}


def route_ids(trials: Trials) -> np.ndarray:
    """(N,) the route of each trial: the smallest path id among the trials whose commanded
    cells are the same sequence. Path ids are draws, not routes: the plan's families draw
    independently and often draw one route twice (the ``planner`` and ``shortest`` families
    most), so a route, not a path id, is the unit that is seen or unseen."""
    first: dict[bytes, int] = {}
    out = np.empty(len(trials), dtype=np.int64)
    o = trials.offsets
    for t in np.argsort(trials.path_id, kind="stable"):
        key = np.ascontiguousarray(trials.cells[o[t]:o[t + 1]], dtype=np.int64).tobytes()
        out[t] = first.setdefault(key, int(trials.path_id[t]))
    return out


def _val_routes(routes: np.ndarray, path_ids: np.ndarray, rng: np.random.Generator, val_fraction: float) -> set[int]:
    """Validation routes among training trials of ``routes`` / ``path_ids``: routes in a
    ``rng`` order, taken until they hold ``val_fraction`` of the training paths (at least
    one route, and at least one left to fit)."""
    uniq = np.unique(routes)
    if len(uniq) < 2:
        raise ValueError("need at least two distinct training routes (collect.train_paths) to split "
                         "train/validation")
    paths_of = {int(r): len(np.unique(path_ids[routes == r])) for r in uniq}
    want = max(1, int(round(val_fraction * len(np.unique(path_ids)))))
    val, have = set(), 0
    for r in rng.permutation(uniq):
        if have >= want or len(val) == len(uniq) - 1:
            break
        val.add(int(r))
        have += paths_of[int(r)]
    return val


def split_trials(trials: Trials, plans: dict[int, dict], seed: int, val_fraction: float):
    """Boolean trial masks (train, validation, held-out eval): the plan's eval paths are
    held out, except those that repeat a training path (:func:`repeated_paths`: scored
    neither way, since held out means paths the model never trained on); the training paths
    are split by route (:func:`route_ids`; never by trial, nor by path id, which would put
    trials of one route on both sides) into fitting and early-stopping routes, the routes
    drawn in a ``seed`` order until they hold ``val_fraction`` of the training paths."""
    split = np.array([plans[int(p)]["split"] for p in trials.path_id])
    is_tr = split == "train"
    if len(np.unique(trials.path_id[is_tr])) < 2:
        raise ValueError("need at least two training paths (collect.train_paths) to split train/validation")
    routes = route_ids(trials)
    val = _val_routes(routes[is_tr], trials.path_id[is_tr], np.random.default_rng(seed), val_fraction)
    is_val = is_tr & np.isin(routes, sorted(val))
    if not (split == "eval").any():
        raise ValueError("no held-out paths: set collect.eval_paths >= 1")
    is_eval = (split == "eval") & ~np.isin(trials.path_id, sorted(repeated_paths(plans)))
    if not is_eval.any():
        raise ValueError("every held-out path repeats a training path, so none is held out: "
                         "set collect.eval_paths higher or collect.seed to another draw")
    return is_tr & ~is_val, is_val, is_eval


EXTRA_ID_BASE = 10_000_000
"""Path ids of the ``k``-th extra training collection (``extra_train``, from 1) are offset by
``k * EXTRA_ID_BASE`` in a fit, so that they meet neither the main collection's nor
refine.py's (from :data:`training.refine.PATH_ID_BASE`, 1,000,000)."""


@dataclass
class FitSplit:
    """The trials a fit reads, as batches: ``train`` / ``val`` with their route of each
    trial (``train_groups`` / ``val_groups``: the bootstrap and z-test unit), and ``eval``,
    the held-out trials of the main collection (``eval_trials``, their path ids in
    ``eval_trials.path_id``). ``train_trials`` are the fitting trials of every collection
    (path ids offset, :data:`EXTRA_ID_BASE`), for histograms."""

    train: TrialBatch
    train_groups: np.ndarray
    val: TrialBatch
    val_groups: np.ndarray
    eval: TrialBatch
    eval_trials: Trials
    masks: tuple
    counts: dict


def _cells_key(trials: Trials, t: int) -> bytes:
    return np.ascontiguousarray(trials.trial_cells(t), dtype=np.int64).tobytes()


def _offset(trials: Trials, k: int) -> Trials:
    return replace(trials, path_id=trials.path_id + k * EXTRA_ID_BASE)


def fit_split(cfg: FitConfig, trials: Trials, plans: dict[int, dict], extras: list[Trials] | None = None,
              added: Trials | None = None) -> FitSplit:
    """The batches of a fit of ``cfg``: ``trials`` / ``plans`` of ``collect`` split by
    :func:`split_trials`; each of ``extras`` (the trials of ``cfg.extra_train``, in order:
    :func:`extra_trials`) split into fitting and validation routes the same way (its own
    draw from ``seed``), its rows made in its own scene; ``added`` (refine.py's trials, in
    ``collect``'s scene, path ids of their own) joins the fitting trials only."""
    extras = list(extras or [])
    if len(extras) != len(cfg.extra_train):
        raise ValueError(f"extra_train names {len(cfg.extra_train)} collections, got trials of {len(extras)}")
    names, causes = cfg.feature_names, cfg.element_causes()
    masks = split_trials(trials, plans, cfg.seed, cfg.model.val_fraction)
    if extras:  # held out means never trained on, in any scene: an eval path on an extra route is not
        seen = {_cells_key(e, t) for e in extras for t in range(len(e))}
        rep = np.array([_cells_key(trials, t) in seen for t in range(len(trials))])
        if (masks[2] & ~rep).sum() == 0:
            raise ValueError("every held-out path repeats a route of extra_train: none is held out")
        dropped = len(np.unique(trials.path_id[masks[2] & rep]))
        masks = (masks[0], masks[1], masks[2] & ~rep)
    else:
        dropped = 0
    routes = route_ids(trials)
    ctx0 = cfg.scene_context()  # built once: a scene context loads the scene
    tr_parts, va_parts = [(trials.select(masks[0]), ctx0)], [(trials.select(masks[1]), ctx0)]
    tr_groups, va_groups = [routes[masks[0]]], [routes[masks[1]]]
    counts = {"main": {"train": int(masks[0].sum()), "val": int(masks[1].sum())},
              "eval_paths_on_extra_routes": dropped}
    if added is not None and len(added):  # one route id over both: a refine route may be a training route
        both = route_ids(Trials.concat([trials.select(masks[0]), added]))
        tr_parts.append((added, ctx0))
        tr_groups = [both]
    for k, (ec, et) in enumerate(zip(cfg.extra_train, extras), start=1):
        et = _offset(et, k)
        r = route_ids(et)
        val = _val_routes(r, et.path_id, np.random.default_rng([cfg.seed, k]), cfg.model.val_fraction)
        is_val = np.isin(r, sorted(val))
        ctx = cfg.scene_context(ec)
        tr_parts.append((et.select(~is_val), ctx))
        va_parts.append((et.select(is_val), ctx))
        tr_groups.append(r[~is_val])
        va_groups.append(r[is_val])
        counts[ec.scene] = {"train": int((~is_val).sum()), "val": int(is_val.sum())}
    ev = trials.select(masks[2])
    return FitSplit(batch_of(tr_parts, causes, names), np.concatenate(tr_groups), batch_of(va_parts, causes, names),
                    np.concatenate(va_groups), batch_of([(ev, ctx0)], causes, names),
                    ev, masks, counts)


def extra_trials(cfg: FitConfig, who: str = "extra_train") -> list[Trials]:
    """The finished trials of each of ``cfg.extra_train`` (ValueError naming the folder when
    one is missing or incomplete, and the command that makes it)."""
    out = []
    for i, ec in enumerate(cfg.extra_train):
        folder = resolve(ec.out)
        plan = ShardPlan.load(folder)
        have = len(list(folder.glob("shard_*.npz"))) if plan is not None else 0
        if plan is None or have < len(plan):
            raise ValueError(f"{who}[{i}]: the trials of {ec.scene} in {folder} are "
                             + ("missing" if plan is None else f"incomplete ({have} of {len(plan)} shards)")
                             + ": make them with `python training/fit_risk.py` on this config (it resumes)")
        out.append(load_trials(folder)[0])
    return out


def _default_curve_risk(batch: TrialBatch) -> np.ndarray:
    f = batch.features.numpy().astype(float)
    r = np.stack([risk.DEFAULT_CURVES[n](f[..., k]) for k, n in enumerate(risk.FEATURE_NAMES)], -1)
    ls = (np.log1p(-r) * batch.full_mask.numpy()[..., None]).sum(axis=(1, 2))
    return -np.expm1(ls)


def main(cfg: FitConfig, out: str | Path | None = None, progress: bool = True) -> Path:
    """Run the whole job; returns the output folder.

    Nothing is written before both folders are held: the output folder (``--out``, lock
    :data:`training.lock.JOB_LOCK`) for the whole run, the trial folder (``collect.out``, its
    ``.collect.lock``) while trials are collected. They may be one folder, or nested.

    Raises
    ------
    ValueError
        ConfigError (a bad scene), FolderLockedError (another run holds a folder; nothing
        written), OutDirError (a folder or file that cannot be written: one line naming it),
        ShardError (a trial folder of another collection).
    """
    t0 = time.perf_counter()
    cc = cfg.collect
    check_scene(cc.scene, cc.physics)  # also a config built without C.load
    # The trial pool first: a Ray cluster that cannot be reached fails before anything is written.
    pool = executor(cc.scene, cc.workers, cc.physics, cc.backend, cc.address)
    out_path = Path(out) if out is not None else resolve(f"runs/{cfg.name}")
    with pool, lock.hold(out_path) as out_dir, atomic.write_errors(out_dir):
        with hold_folder(cc) as trial_dir:
            (out_dir / METRICS).unlink(missing_ok=True)  # an earlier run's finish mark: unfinished until ours
            atomic.write_text(out_dir / "config.yaml", yaml.safe_dump(C.to_dict(cfg), sort_keys=False))
            collect_into(trial_dir, cc, pool, resume=True, progress=progress)
        pool.close()  # the fit needs no simulator workers (a second close is a no-op)
        for i, ec in enumerate(cfg.extra_train):  # each in its own scene, on collect's workers
            ec = replace(ec, workers=cc.workers, backend=cc.backend, address=cc.address)
            check_scene(ec.scene, ec.physics)
            with executor(ec.scene, ec.workers, ec.physics, ec.backend, ec.address) as ex, \
                    hold_folder(ec, f"extra_train[{i}].out") as d:
                collect_into(d, ec, ex, resume=True, progress=progress)
        return _fit(cfg, out_dir, trial_dir, t0, time.perf_counter() - t0)


def _fit(cfg: FitConfig, out_dir: Path, trial_dir: Path, t0: float, t_collect: float) -> Path:
    """Fit, evaluate and write the outputs of a held ``out_dir``; ``METRICS`` last."""
    trials, metas = load_trials(trial_dir)
    plans = load_plans(trial_dir)

    fs = fit_split(cfg, trials, plans, extra_trials(cfg))
    is_train, is_val, is_eval = fs.masks
    train_b, val_b, eval_b = fs.train, fs.val, fs.eval
    names = cfg.feature_names
    ctx = cfg.scene_context()
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    t1 = time.perf_counter()
    model_cfg = {
        "scene_config_hash": metas[0].get("collect_hash"),
        "code_version": metas[0].get("code_version"),
        "feature_names": list(names),
        "run": C.to_dict(cfg),
    }
    kind = cfg.model.kind
    mlp = dict(feature_names=names, hidden=cfg.model.hidden, lr=cfg.model.lr, max_epochs=cfg.model.max_epochs,
               patience=cfg.model.patience, batch_size=cfg.model.batch_size, seed=cfg.seed)
    histories: dict[str, list] = {}
    extra: dict = {}
    if kind == "pairs":
        from risk.decomposed_fit import fit_decomposed, path_set

        dfit = fit_decomposed(path_set(train_b, fs.train_groups), path_set(val_b, fs.val_groups), names, cfg.model.decomposed(cfg.seed), config=model_cfg, progress=LOGGER.info)
        model, train_nll, val_nll, epochs = dfit.model, None, dfit.val_nll, None
        extra = {"pairs": list(model.pair_names), "members": model.members, "dispersion": model.dispersion, "pair_ranking": dfit.ranking,
                 "pair_selection": dfit.selection, "curves_val_nll": dfit.curves_val_nll,
                 "member_val_nll": dfit.member_val_nll, "fit_seconds": dfit.seconds}
    else:
        fit = fit_learned_risk(train_b, val_b, config=model_cfg, interaction=kind == "mlp", **mlp)
        model, train_nll, val_nll, epochs = fit.model, fit.train_nll, fit.val_nll, fit.epochs
        histories["learned"] = fit.history
    t_fit = time.perf_counter() - t1
    t2 = time.perf_counter()
    # The comparisons, fitted on the same trials: the black-box joint head (when the model is
    # not it) and the conventional additive risk.
    black_box = None
    if kind != "mlp":
        black_box = fit_learned_risk(train_b, val_b, interaction=True, **mlp)
        histories["black_box"] = black_box.history
    additive = fit_learned_risk(train_b, val_b, objective="additive", **mlp)
    histories["additive"] = additive.history
    t_compare = time.perf_counter() - t2
    model.save(out_dir / "model.pt")

    y = eval_b.failed.numpy().astype(float)
    with torch.no_grad():
        pred = {
            "learned": np.asarray(model.path_risk(eval_b)),
            "default_curves": _default_curve_risk(eval_b),
            "additive": additive.model.additive_path_risk(eval_b).numpy(),
        }
        if black_box is not None:
            pred["black_box"] = black_box.model.path_risk(eval_b).numpy()
    eval_pid = trials.path_id[is_eval]
    paths = per_path(eval_pid, pred["learned"], y)
    eval_rows = {}
    for pid, d in paths.items():
        d["family"] = plans[pid]["family"]
        d["default_curves"] = float(pred["default_curves"][eval_pid == pid].mean())
        t = int(np.flatnonzero(trials.path_id == pid)[0])
        eval_rows[pid] = model.rows(ctx, trials.trial_cells(t), trials.trial_features(t))
        if getattr(model, "members", 1) > 1:
            _, d["interval_low"], d["interval_high"] = model.interval(eval_rows[pid])
            _, d["members_low"], d["members_high"] = model.interval(eval_rows[pid], dispersion=False)
    # shares of held-out -log survival, every eval trial's commanded path (weighted by trials)
    weights = {pid: int((eval_pid == pid).sum()) for pid in paths}
    shares = _shares(model, eval_rows, weights)
    metrics = {
        "model": kind,
        "ece": ece(pred["learned"], y),
        "brier": brier(pred["learned"], y),
        "brier_default_curves": brier(pred["default_curves"], y),
        "brier_additive": brier(pred["additive"], y),
        "ece_default_curves": ece(pred["default_curves"], y),
        "ece_additive": ece(pred["additive"], y),
        "shares": shares,
        "one_feature_share": risk.one_feature_share(model, shares),
        "train_nll": train_nll,
        "val_nll": val_nll,
        "epochs": epochs,
        **extra,
        "trials": {"train": int(len(fs.train_groups)), "val": int(len(fs.val_groups)), "eval": int(is_eval.sum())},
        "trials_by_collection": fs.counts,
        "routes": {"train": len(np.unique(fs.train_groups)), "val": len(np.unique(fs.val_groups))},
        "paths": {"train": len(np.unique(trials.path_id[is_train])), "val": len(np.unique(trials.path_id[is_val])),
                  "eval": len(paths), "eval_repeating_training": len(repeated_paths(plans))},
        "failure_reasons": {r: int((trials.reason == r).sum()) for r in sorted(set(trials.reason)) if r},
        "seconds": {"collect": t_collect, "fit": t_fit, "compare": t_compare, "total": time.perf_counter() - t0},
        "held_out_paths": paths,
    }
    if "interval_low" in next(iter(paths.values())):
        metrics["interval"] = interval_coverage(paths)
    metrics |= ece_floor(paths, metrics["ece"], getattr(model, "dispersion", None), cfg.seed)
    if black_box is not None:
        bb_shares = _shares(black_box.model, eval_rows, weights)
        metrics["black_box"] = {"ece": ece(pred["black_box"], y), "brier": brier(pred["black_box"], y),
                                "val_nll": black_box.val_nll, "shares": bb_shares,
                                "one_feature_share": risk.one_feature_share(black_box.model, bb_shares)}
    from training import figures

    histories = {name: [{"epoch": e + 1, "train_nll": float(tr), "val_nll": float(va)} for e, (tr, va) in enumerate(h)]
                 for name, h in histories.items()}
    atomic.write_text(out_dir / "history.json", json.dumps(histories, indent=1))
    figures.loss_curves(out_dir / "loss.png", histories)
    figures.reliability(out_dir / "reliability.png", paths)
    figures.curves(out_dir / "curves.png", model, train_b)
    figures.viewpoints(out_dir, model, trials, plans, ctx)
    metrics["seconds"]["total"] = time.perf_counter() - t0
    atomic.write_text(out_dir / METRICS, json.dumps(metrics, indent=2))  # last: marks the run finished
    return out_dir


def _shares(model, rows: dict, weights: dict) -> dict[str, float]:
    """:func:`risk.element_shares` over held-out paths, each counted once per trial."""
    return risk.element_shares(model, list(rows.values()), [weights[p] for p in rows])


def ece_floor(paths: dict, observed: float, dispersion: float | None, seed: int) -> dict:
    """What ECE an exactly calibrated model would show on these held-out paths
    (:func:`training.metrics.ece_null`): ``ece_null_binomial`` with binomial noise only, and
    ``ece_null`` with the model's own path over-dispersion too (decomposed models)."""
    r = [d["predicted"] for d in paths.values()]
    n = [d["trials"] for d in paths.values()]
    out = {"ece_null_binomial": ece_null(r, n, 0.0, observed=observed, seed=seed)}
    if dispersion is not None:
        out["ece_null"] = ece_null(r, n, float(dispersion), observed=observed, seed=seed)
    return out


def interval_coverage(paths: dict) -> dict:
    """How often the 90% interval of a held-out path meets what was observed: ``ci`` the share
    of paths whose observed rate's 95% Wilson interval overlaps it (the target), ``plain`` the
    share whose observed rate lies inside it, the median width and the paths missed; for the
    model's interval (members and path dispersion) and, prefixed ``members_``, for the
    members' spread alone."""
    out = {}
    for key, lo, hi in (("", "interval_low", "interval_high"), ("members_", "members_low", "members_high")):
        ci = [d[hi] >= d["ci_low"] and d[lo] <= d["ci_high"] for d in paths.values()]
        out[key + "ci"] = float(np.mean(ci))
        out[key + "plain"] = float(np.mean([d[lo] <= d["observed"] <= d[hi] for d in paths.values()]))
        out[key + "median_width"] = float(np.median([d[hi] - d[lo] for d in paths.values()]))
        out[key + "missed"] = [int(p) for p, ok in zip(paths, ci) if not ok]
    return out


def parse(argv: list[str] | None = None) -> tuple[FitConfig, Path | None]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="YAML overriding the defaults (default: configs/fit_risk.yaml)")
    ap.add_argument("--out", default=None, help="output folder (default runs/<name>)")
    ap.add_argument("--workers", type=int, default=None, help="parallel simulator workers (default: cores)")
    add_arguments(ap)
    add_quiet(ap)
    ap.add_argument("overrides", nargs="*", help="key=value overrides, e.g. collect.eval_trials=50")
    a = ap.parse_args(argv)
    over = C.parse_overrides(a.overrides)
    for k in ("workers", "backend", "address"):
        v = getattr(a, k)
        if v is None:
            continue
        if not isinstance(over.setdefault("collect", {}), dict):
            raise C.ConfigError(f"--{k} {v} and override 'collect={over['collect']}' clash: set collect.{k} instead")
        over["collect"][k] = v
    path = a.config or resolve("configs/fit_risk.yaml")
    return C.load_section(FitConfig, path, "fit", over), (Path(a.out) if a.out else None)


if __name__ == "__main__":
    quiet = quiet_requested()
    setup(quiet)
    try:
        cfg, out = parse()
        d = main(cfg, out, progress=not quiet)
    except (ValueError, ExecutorError) as e:  # ConfigError, ShardError, bad inputs, an unreachable cluster
        sys.exit(f"error: {e}")
    m = json.loads((d / METRICS).read_text())
    print(json.dumps({k: m[k] for k in ("ece", "brier", "brier_default_curves", "brier_additive", "one_feature_share", "trials", "seconds")}))
    LOGGER.info("wrote %s", d)
