"""Learned risk curves: one small torch head per element, fitted to labelled trials.

Each head sees only its own element's feature (normalised) and outputs r_k in (0, 1). The
heads are trained by maximum likelihood of the paper's model (Eq. 1-3 with its
conditional-independence assumption). For a trial that finished states 0..j-1 and failed
at state j:

    L = prod_{i<j} prod_k (1 - r_k(i)) * (1 - prod_{k in C} (1 - r_k(j))) * prod_{k not in C} (1 - r_k(j))

where C is the set of elements the failure reason points to (all elements when the reason
does not identify one: then the last factor is empty and this is the paper's generic term).
A success contributes prod_i prod_k (1 - r_k(i)). Everything is computed in log space:
log(1 - r) = logsigmoid(-z) for the head's logit z.

A fitted model gives risk elements (:meth:`LearnedRisk.elements`) whose curves are the
heads, so planners take their fast paths with learned values.

With ``interaction=True`` the model has one more element, ``"interaction"``: a joint head
(K -> H -> H -> 1, tanh) over the whole normalised feature row of a state, for what a
product of one-feature elements cannot express (a tether contact that is safe in a gentle
straight move and not in a turn). It is in every failure's cause set C, and its element is
a :class:`risk.JointFeatureElement`.

Besides the paper's six, a model may have heads for the features of
:data:`risk.features.EXTRA_FEATURES` (``stop``: the path's last state, where the UAV stops
and hovers; ``free_width``), after the six when it has the joint head, which then sees them
too. :meth:`LearnedRisk.rows` gives a path's input rows in the model's columns.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .elements import JointFeatureElement, StopElement, paper_elements
from .features import FEATURE_NAMES, FREE_WIDTH, STOP, FeatureContext, feature_rows
from .model_file import (
    MAX_HIDDEN,
    MODEL_FORMAT,
    UNCHECKED_FORMATS,
    _check_tensors,
    _checksum,
    _own_storage,
    _plain,
    read_model_file,
    write_blob,
)

__all__ = ["TrialBatch", "LearnedRisk", "trial_log_likelihood", "FitResult", "fit_learned_risk", "load_model"]

INTERACTION = "interaction"


@dataclass
class TrialBatch:
    """Trials padded to one tensor.

    Attributes
    ----------
    features : (N, L, K) float tensor
        Per-state features (columns = ``feature_names``), zero-padded after each trial.
    mask : (N, L) bool tensor
        True for states the trial reached (0..n for a success, 0..j for a failure at j).
    fail_index : (N,) long tensor
        Index j of the failing state, -1 for a success.
    cause : (N, K) bool tensor
        Elements the failure reason points to (all True when unknown or on success).
    full_mask : (N, L) bool tensor
        True for every state of the commanded path (what a predictor sees beforehand).
    """

    features: torch.Tensor
    mask: torch.Tensor
    fail_index: torch.Tensor
    cause: torch.Tensor
    full_mask: torch.Tensor

    @classmethod
    def from_trials(
        cls,
        features: Sequence[np.ndarray],
        fail_index: Sequence[int | None],
        causes: Sequence[Sequence[int] | None] | None = None,
        n_features: int = len(FEATURE_NAMES),
    ) -> TrialBatch:
        """Build a batch from per-trial (n_i+1, K) feature arrays.

        ``fail_index[t]`` is None for a success; a failing trial's features are used up
        to and including the failing state. ``causes[t]`` lists element columns, or None.
        """
        n = len(features)
        if n == 0:
            raise ValueError("the dataset is empty: no trials to fit")
        if len(fail_index) != n or (causes is not None and len(causes) != n):
            raise ValueError("features, fail_index and causes must have one entry per trial")
        lengths = []
        for t, (f, j) in enumerate(zip(features, fail_index)):
            f = np.asarray(f)
            if f.ndim != 2 or f.shape[1] != n_features or len(f) < 1:
                raise ValueError(f"trial {t}: features must have shape (n+1, {n_features}), got {f.shape}")
            if not np.all(np.isfinite(f)):
                raise ValueError(f"trial {t}: features hold NaN or inf")
            if j is not None and not (0 <= j < len(f)):
                raise ValueError(f"trial {t}: failing state {j} outside 0..{len(f) - 1}")
            lengths.append(len(f) if j is None else j + 1)
        lmax = max(len(f) for f in features)
        feats = np.zeros((n, lmax, n_features), dtype=np.float32)
        mask = np.zeros((n, lmax), dtype=bool)
        full = np.zeros((n, lmax), dtype=bool)
        for t, (f, ln) in enumerate(zip(features, lengths)):
            feats[t, : len(f)] = np.asarray(f)
            mask[t, :ln] = True
            full[t, : len(f)] = True
        fi = np.array([-1 if j is None else j for j in fail_index], dtype=np.int64)
        cause = np.ones((n, n_features), dtype=bool)
        if causes is not None:
            for t, c in enumerate(causes):
                if c is not None and fi[t] >= 0:
                    cause[t] = False
                    cause[t, list(c)] = True
        return cls(
            torch.from_numpy(feats), torch.from_numpy(mask), torch.from_numpy(fi), torch.from_numpy(cause),
            torch.from_numpy(full),
        )

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def subset(self, idx) -> TrialBatch:
        idx = torch.as_tensor(np.asarray(idx), dtype=torch.long)
        return TrialBatch(
            self.features[idx], self.mask[idx], self.fail_index[idx], self.cause[idx], self.full_mask[idx]
        )

    @property
    def failed(self) -> torch.Tensor:
        return self.fail_index >= 0


def trial_log_likelihood(log_surv: torch.Tensor, batch: TrialBatch) -> torch.Tensor:
    """Per-trial log likelihood from per-state, per-element log(1 - r_k), shape (N, L, K)."""
    failed = batch.fail_index >= 0
    n, length, _ = log_surv.shape
    at_fail = torch.zeros((n, length), dtype=torch.bool)
    rows = torch.nonzero(failed).squeeze(-1)
    at_fail[rows, batch.fail_index[rows]] = True
    survived = (batch.mask & ~at_fail).unsqueeze(-1).to(log_surv.dtype)
    ll = (log_surv * survived).sum(dim=(1, 2))
    # failing state: caused by one of C, survived by the others
    lf = (log_surv * at_fail.unsqueeze(-1).to(log_surv.dtype)).sum(dim=1)  # (N, K)
    cause = batch.cause.to(log_surv.dtype)
    s_c = (lf * cause).sum(dim=1).clamp(max=-1e-12)
    fail_term = torch.log(-torch.expm1(s_c)) + (lf * (1 - cause)).sum(dim=1)
    return ll + torch.where(failed, fail_term, torch.zeros_like(ll))


class _Heads(nn.Module):
    """K independent MLP heads 1 -> H -> H -> 1 (tanh), evaluated together with batched
    matrix products: head k only ever sees column k, the parameters are not shared."""

    def __init__(self, k: int, hidden: int):
        super().__init__()

        def uniform(*shape, fan_in):
            bound = 1.0 / np.sqrt(fan_in)
            return nn.Parameter(torch.empty(*shape).uniform_(-bound, bound))

        self.w1, self.b1 = uniform(k, 1, hidden, fan_in=1), uniform(k, 1, hidden, fan_in=1)
        self.w2, self.b2 = uniform(k, hidden, hidden, fan_in=hidden), uniform(k, 1, hidden, fan_in=hidden)
        self.w3 = uniform(k, hidden, 1, fan_in=hidden)
        # Start near small risks (r ~ 0.02), as the paper's tables suggest.
        self.b3 = nn.Parameter(torch.full((k, 1, 1), -4.0))

    def forward(self, x: torch.Tensor, only: int | None = None) -> torch.Tensor:
        """Logits for (S, K) inputs -> (S, K); with ``only=k``, (S,) inputs of head k."""
        if only is not None:
            sl = slice(only, only + 1)
            xk = x.reshape(1, -1, 1)
        else:
            sl = slice(None)
            xk = x.T.unsqueeze(-1)  # (K, S, 1)
        h = torch.tanh(torch.baddbmm(self.b1[sl], xk, self.w1[sl]))
        h = torch.tanh(torch.baddbmm(self.b2[sl], h, self.w2[sl]))
        z = torch.baddbmm(self.b3[sl], h, self.w3[sl]).squeeze(-1)  # (K or 1, S)
        return z[0] if only is not None else z.T


class LearnedRisk(nn.Module):
    """One head per element; ``forward(features) -> logits`` of shape (..., E), E = K, or
    K + 1 with the interaction element (columns :attr:`element_names`).

    Parameters
    ----------
    feature_names : sequence of str
        Element features, columns of the feature arrays (default: the paper's six).
    hidden : int
        Width of each head's two hidden layers.
    mean, std : array-like, optional
        Feature normalisation (set by :func:`fit_learned_risk` from training data).
    config : dict, optional
        The resolved configuration the model was trained with (saved with it).
    interaction : bool, default False
        Add the joint head over all features (the ``"interaction"`` element, last column);
        it needs the six paper features first, in order, then any extra features.
    """

    def __init__(self, feature_names: Sequence[str] = FEATURE_NAMES, hidden: int = 16, mean=None, std=None, config=None,
                 interaction: bool = False):
        super().__init__()
        self.feature_names = tuple(feature_names)
        self.hidden = int(hidden)
        k = len(self.feature_names)
        self.heads = _Heads(k, self.hidden)
        self.interaction = bool(interaction)
        check_feature_names(self.feature_names, self.interaction)
        if self.interaction:
            self.joint = nn.Sequential(nn.Linear(k, self.hidden), nn.Tanh(), nn.Linear(self.hidden, self.hidden),
                                       nn.Tanh(), nn.Linear(self.hidden, 1))
            with torch.no_grad():
                self.joint[-1].bias.fill_(-6.0)  # starts near r = 0.0025: the one-feature heads lead
        self.register_buffer("mean", torch.as_tensor(np.zeros(k) if mean is None else mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(np.ones(k) if std is None else std, dtype=torch.float32))
        self.config = dict(config or {})

    @property
    def element_names(self) -> tuple[str, ...]:
        """Names of the output columns: the features, then ``"interaction"`` if present."""
        return self.feature_names + ((INTERACTION,) if self.interaction else ())

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """Logits z_k (r_k = sigmoid(z_k)) of shape (..., E) for features of shape (..., K)."""
        x = (features - self.mean) / self.std
        flat = x.reshape(-1, x.shape[-1])
        z = self.heads(flat)
        if self.interaction:
            z = torch.cat([z, self.joint(flat)], dim=-1)
        return z.reshape(*x.shape[:-1], z.shape[-1])

    def log_survival(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """log(1 - r_k), shape (..., E); with ``mask`` (..., ) only masked states are
        evaluated (the others are 0), which skips the padding of a batch."""
        if mask is None:
            return F.logsigmoid(-self(features))
        out = features.new_zeros((*features.shape[:-1], len(self.element_names)))
        out[mask] = F.logsigmoid(-self(features[mask]))
        return out

    def _with_interaction_cause(self, batch: TrialBatch) -> TrialBatch:
        if not self.interaction:
            return batch
        every = torch.ones((len(batch), 1), dtype=torch.bool)
        return replace(batch, cause=torch.cat([batch.cause, every], dim=1))

    def nll(self, batch: TrialBatch) -> torch.Tensor:
        """Mean negative log likelihood per trial (Eq. 1-3 model)."""
        ls = self.log_survival(batch.features, batch.mask)
        return -trial_log_likelihood(ls, self._with_interaction_cause(batch)).mean()

    def path_risk(self, batch: TrialBatch) -> torch.Tensor:
        """Eq. 3 risk of each trial's whole commanded path, shape (N,)."""
        ls = self.log_survival(batch.features, batch.full_mask).sum(dim=(1, 2))
        return -torch.expm1(ls)

    def additive_path_risk(self, batch: TrialBatch) -> torch.Tensor:
        """The conventional additive risk sum_i sum_k r_k of each whole path, clipped to [0, 1)."""
        r = batch.features.new_zeros((*batch.features.shape[:-1], len(self.element_names)))
        r[batch.full_mask] = torch.sigmoid(self(batch.features[batch.full_mask]))
        return r.sum(dim=(1, 2)).clamp(1e-6, 1 - 1e-6)

    def additive_nll(self, batch: TrialBatch) -> torch.Tensor:
        """Binary cross-entropy of the additive path risk against the path outcome."""
        return F.binary_cross_entropy(self.additive_path_risk(batch), batch.failed.to(torch.float32))

    def objective(self, batch: TrialBatch, kind: str) -> torch.Tensor:
        return self.nll(batch) if kind == "eq3" else self.additive_nll(batch)

    # -- numpy side ---------------------------------------------------------------------------
    def curve(self, name: str):
        """A vectorised numpy callable feature -> r_k for the one-feature element ``name``."""
        if name not in self.feature_names:
            raise ValueError(f"model has no head {name!r}; heads: {self.feature_names}")
        k = self.feature_names.index(name)
        mu, sd = float(self.mean[k]), float(self.std[k])

        def r(x):
            arr = np.asarray(x, dtype=np.float32)
            flat = torch.from_numpy(np.ascontiguousarray(arr.reshape(-1)))
            with torch.no_grad():
                z = self.heads((flat - mu) / sd, only=k)
            out = torch.sigmoid(z.double()).numpy().clip(0.0, 1.0 - 1e-9).reshape(arr.shape)
            return float(out) if out.ndim == 0 else out

        return r

    def joint_risk(self, rows: np.ndarray) -> np.ndarray:
        """r of the interaction element for (n, K) feature rows, shape (n,)."""
        if not self.interaction:
            raise ValueError("model has no interaction head (fitted with interaction=False)")
        x = torch.as_tensor(np.asarray(rows), dtype=torch.float32)
        with torch.no_grad():
            z = self.joint((x - self.mean) / self.std)[:, 0]
        return torch.sigmoid(z.double()).numpy().clip(0.0, 1.0 - 1e-9)

    def risk(self, features: np.ndarray) -> np.ndarray:
        """(n, E) r_k table (columns :attr:`element_names`) from an (n, K) feature array."""
        with torch.no_grad():
            return torch.sigmoid(self(torch.as_tensor(np.asarray(features), dtype=torch.float32)).double()).numpy()

    def rows(self, ctx: FeatureContext, path, features=None) -> np.ndarray:
        """(n+1, K) input rows of ``path`` in this model's columns (:attr:`feature_names`):
        :func:`risk.features.feature_rows`; ``features`` = the path's paper features if known."""
        return feature_rows(ctx, path, self.feature_names, features)

    def elements(self, ctx: FeatureContext, goal=None, kappa: float = 0.0) -> list:
        """Risk elements with the learned curves (and the interaction element), accepted by
        every planner, in the order of :attr:`element_names`.

        A model with a ``stop`` head needs the task's ``goal`` (its element and the joint
        head's stop column are 1 there: :class:`risk.StopElement`); without one, ``goal`` is
        ignored. A ``free_width`` head has no planner element yet (ValueError). This model
        has no ensemble: ``kappa`` (pessimism, :meth:`risk.DecomposedRisk.pessimistic`) must
        be 0."""
        from .decomposed import check_kappa

        if check_kappa(kappa) > 0:
            raise ValueError(f"kappa={kappa!r}: a {type(self).__name__} (black-box head) has no ensemble to be "
                             "pessimistic over; plan pessimistically with a decomposed model (model.interaction=pairs)")
        names = self.feature_names
        if FREE_WIDTH in names:
            raise ValueError(f"model has a {FREE_WIDTH!r} head, which has no planner element; plan with a model "
                             f"of the features {FEATURE_NAMES + (STOP,)}")
        if STOP in names and goal is None:
            raise ValueError(f"model has a {STOP!r} head (the state where the UAV stops): "
                             "elements(ctx, goal=...) needs the task's goal cell")
        if self.interaction and names != FEATURE_NAMES and names != FEATURE_NAMES + (STOP,):
            raise ValueError(f"the joint element reads the features {FEATURE_NAMES} (+ {STOP!r}), got {names}")
        els: list = []
        for n in names:
            if n == STOP:
                els.append(StopElement(ctx, goal, self.curve(n)))
            else:
                els.extend(paper_elements(ctx, curves={n: self.curve(n)}, names=(n,)))
        if self.interaction:
            els.append(JointFeatureElement(ctx, self.joint_risk, name=INTERACTION,
                                           goal=goal if STOP in names else None))
        return els

    # -- persistence --------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write weights, normalisation and config atomically (format :data:`MODEL_FORMAT`).

        The file holds only tensors (each in a storage of its own) and plain data, so
        :meth:`load` reads it with ``torch.load(weights_only=True)``, plus a sha256 checksum
        over the tensors and the model's identity (see :meth:`load`). :attr:`config` is stored as plain JSON-like data:
        tuples become lists, mapping keys strings, numpy scalars and arrays Python numbers and
        lists, dataclasses dicts, anything else its ``str`` (as ``training.config.to_dict``
        does); the model's own :attr:`config` is left as it is.

        The file is written to a temporary name unique to this process in the same folder
        (``.<name>.<pid>.<random>.tmp``) and renamed onto ``path``, so a reader never sees half a file; the temporary file is
        removed on any failure.

        Raises
        ------
        ValueError
            ``path`` is a directory, its folder does not exist, the file cannot be written
            (the message names the path), a tensor holds NaN or inf, or ``hidden`` exceeds
            :data:`risk.model_file.MAX_HIDDEN` (such a model would not load).
        """
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"cannot save the model to {path}: it is a directory")
        if not path.parent.is_dir():
            raise ValueError(f"cannot save the model to {path}: folder {path.parent} does not exist")
        if self.hidden > MAX_HIDDEN:
            raise ValueError(f"cannot save the model to {path}: hidden={self.hidden} is wider than a model file "
                             f"may be ({MAX_HIDDEN})")
        # A tensor that is a view into a bigger storage is copied: torch.save would write the
        # whole storage, bytes that neither the checksum nor the model would use.
        state = {k: _own_storage(v.detach().to("cpu").contiguous()) for k, v in self.state_dict().items()}
        _check_tensors(state, f"cannot save the model to {path}")
        blob: dict[str, Any] = {
            "format": MODEL_FORMAT,
            "feature_names": list(self.feature_names),
            "hidden": self.hidden,
            "interaction": self.interaction,
            "state_dict": state,  # a plain dict: an OrderedDict's _metadata is not needed here
            "config": _plain(self.config),
        }
        blob["checksum"] = _checksum(blob)
        write_blob(blob, path)

    @classmethod
    def load(cls, path: str | Path, expect: Mapping | None = None, *, allow_unchecked: bool = False) -> LearnedRisk:
        """Load a model file; ``expect`` maps config keys to required values.

        Nothing the file names is run, and nothing is allocated before it is checked
        (:mod:`risk.model_file`): its zip directory and ``data.pkl`` are read first without
        unpickling (only plain data, ``OrderedDict`` and plain tensors are known; any other
        global is refused by name), every record must be no bigger than the file and
        exactly the size its storage declares, and every field is checked: ``format`` one of
        :data:`risk.model_file.READ_FORMATS`, ``feature_names`` a non-empty list of distinct
        known feature names, ``hidden`` an int in 1..:data:`risk.model_file.MAX_HIDDEN` (not
        a bool), ``interaction`` a bool, ``config`` a dict of plain JSON-like data,
        ``state_dict`` a dict of floating-point tensors of the module's names and shapes,
        each filling a storage of its own. Then ``torch.load(weights_only=True)`` reads the
        tensors, which must be finite, with ``std > 0``.

        Format 4 files carry a sha256 checksum (over format, feature_names, hidden,
        interaction, config and every tensor's name, dtype, shape and bytes as loaded),
        which is recomputed and must match. What it does: it detects accidental damage, a
        truncated or partly overwritten file, a flipped byte, a field or weight edited
        without recomputing it. What it does not: it is not a signature. Anyone can alter a
        weight and recompute it, so it proves nothing about who made a file or whether its
        weights are good; load models only from sources you trust for that. Protection
        against code in a file comes from the weights-only reading above, not from the
        checksum.

        Formats 2 and 3 (written before) have no checksum, so a changed finite value in
        them cannot be detected: they are refused unless ``allow_unchecked=True``, and then
        load with every other check and a :class:`UserWarning`. Save such a model again to
        get a format 4 file. ``allow_unchecked`` changes nothing for format 4.

        Raises
        ------
        ValueError
            Missing, unreadable or corrupt file, a refused global, a record bigger than
            the file or than its tensor, another format, an unchecked format without
            ``allow_unchecked``, a field of the wrong type or value, a checksum mismatch, a
            NaN or inf tensor (named), weights that do not fit the module, or a config that
            differs from ``expect`` (the message names the keys). Every message names the
            file, on one line.
        """
        path = Path(path)

        def shapes(names: list[str], hidden: int, interaction: bool) -> dict[str, tuple[int, ...]]:
            # A module on the meta device (no memory) gives the names and shapes to expect.
            with torch.device("meta"):
                skeleton = cls(names, hidden=hidden, interaction=interaction)
            return {k: tuple(v.shape) for k, v in skeleton.state_dict().items()}

        blob, fields = read_model_file(path, shapes, allow_unchecked=allow_unchecked)
        state = blob["state_dict"]
        try:
            model = cls(fields["feature_names"], hidden=fields["hidden"], config=fields["config"],
                        interaction=fields["interaction"])
            model.load_state_dict(state)
        except (RuntimeError, KeyError, ValueError) as e:
            raise ValueError(f"model file {path} does not fit this LearnedRisk: {e}") from None
        if expect:
            diff = {k: (model.config.get(k), v) for k, v in expect.items() if model.config.get(k) != v}
            if diff:
                lines = ", ".join(f"{k}: file has {a!r}, expected {b!r}" for k, (a, b) in diff.items())
                raise ValueError(f"model file {path} was trained with an incompatible config ({lines})")
        if fields["format"] in UNCHECKED_FORMATS:
            warnings.warn(f"model file {path} is format {fields['format']}, which has no checksum: loaded "
                          "unchecked (allow_unchecked=True); save it again to get a checked file", stacklevel=2)
        model.eval()
        return model


def load_model(path: str | Path, expect: Mapping | None = None, *, allow_unchecked: bool = False):
    """A model file of either kind: :class:`risk.decomposed.DecomposedRisk` (format 5, the
    default model of ``training/fit_risk.py``) or :class:`LearnedRisk` (formats 2-4: the
    one-feature MLP heads, with or without the black-box joint head). Both offer ``risk(rows)``,
    ``rows(ctx, path)``, ``elements(ctx, goal)``, ``path_risk(batch)``, ``element_names``.
    ValueError naming the file if it is missing or not a model file."""
    from .decomposed import DecomposedRisk
    from .model_file import DECOMPOSED_FORMAT, file_format

    if file_format(path) == DECOMPOSED_FORMAT:
        return DecomposedRisk.load(path, expect)
    return LearnedRisk.load(path, expect, allow_unchecked=allow_unchecked)


def check_feature_names(names: Sequence[str], interaction: bool = False) -> None:
    """ValueError unless ``names`` are distinct non-empty strings and, with the joint head,
    begin with the six paper features in order. Names beyond :data:`FEATURE_NAMES` and
    :data:`EXTRA_FEATURES` are a study's own columns: such a model fits and predicts, but its
    file does not load (:mod:`risk.model_file` knows only those features)."""
    names = tuple(names)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"feature_names must be non-empty strings, got {list(names)}")
    if len(set(names)) != len(names):
        raise ValueError(f"features repeat: {names}")
    if interaction and names[: len(FEATURE_NAMES)] != FEATURE_NAMES:
        raise ValueError(f"the interaction head needs the six features {FEATURE_NAMES} in order first, got {names}")


# -- persistence helpers ----------------------------------------------------------------------
@dataclass
class FitResult:
    model: LearnedRisk
    train_nll: float
    val_nll: float
    epochs: int
    history: list[tuple[float, float]]


def fit_learned_risk(
    train: TrialBatch,
    val: TrialBatch,
    feature_names: Sequence[str] = FEATURE_NAMES,
    hidden: int = 16,
    lr: float = 0.02,
    max_epochs: int = 400,
    patience: int = 30,
    batch_size: int = 4096,
    seed: int = 0,
    config: dict | None = None,
    objective: str = "eq3",
    interaction: bool = False,
) -> FitResult:
    """Maximum-likelihood fit with Adam and early stopping on the validation loss.

    ``objective="eq3"`` fits the paper's model (the likelihood above); ``"additive"`` fits
    the same heads as the conventional additive risk (path risk = sum of r_k, clipped),
    by binary cross-entropy on path outcomes: the baseline the paper argues against.
    Deterministic for a given seed (CPU). The best validation state is returned.
    ``interaction`` adds the joint head (see the module docstring).
    """
    if objective not in ("eq3", "additive"):
        raise ValueError(f"objective must be 'eq3' or 'additive', got {objective!r}")
    if len(train) == 0 or len(val) == 0:
        raise ValueError("train and validation sets must both hold at least one trial")
    # One thread: small batched matrix products gain little from more, lose a lot when the
    # cores are shared, and a single thread keeps the reductions' order (determinism).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(seed)
        gen = torch.Generator().manual_seed(seed)
        flat = train.features[train.full_mask]
        mean = flat.mean(0)
        std = flat.std(0).clamp(min=1e-3)
        model = LearnedRisk(feature_names, hidden=hidden, mean=mean.numpy(), std=std.numpy(), config=config,
                            interaction=interaction)
        opt = torch.optim.Adam(model.parameters(), lr=lr)
        best, best_state, bad, hist = float("inf"), None, 0, []
        epoch = 0
        for epoch in range(1, max_epochs + 1):  # noqa: B007 - read after the loop
            model.train()
            perm = torch.randperm(len(train), generator=gen)
            total = 0.0
            for lo in range(0, len(train), batch_size):
                idx = perm[lo : lo + batch_size]
                b = train.subset(idx)
                opt.zero_grad()
                loss = model.objective(b, objective)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            model.eval()
            with torch.no_grad():
                va = float(model.objective(val, objective))
            hist.append((total / len(train), va))  # train: mean over the epoch's steps
            if va < best - 1e-6:
                best, bad = va, 0
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
            else:
                bad += 1
                if bad >= patience:
                    break
        model.load_state_dict(best_state)
        model.eval()
        with torch.no_grad():
            tr = float(model.objective(train, objective))
    finally:
        torch.set_num_threads(threads)
    return FitResult(model, tr, best, epoch, hist)
