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
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .elements import FeatureElement, paper_elements
from .features import FEATURE_NAMES, FeatureContext

__all__ = ["TrialBatch", "LearnedRisk", "trial_log_likelihood", "FitResult", "fit_learned_risk"]

MODEL_FORMAT = 1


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
    """

    features: torch.Tensor
    mask: torch.Tensor
    fail_index: torch.Tensor
    cause: torch.Tensor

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
        lmax = max(lengths)
        feats = np.zeros((n, lmax, n_features), dtype=np.float32)
        mask = np.zeros((n, lmax), dtype=bool)
        for t, (f, ln) in enumerate(zip(features, lengths)):
            feats[t, :ln] = np.asarray(f)[:ln]
            mask[t, :ln] = True
        fi = np.array([-1 if j is None else j for j in fail_index], dtype=np.int64)
        cause = np.ones((n, n_features), dtype=bool)
        if causes is not None:
            for t, c in enumerate(causes):
                if c is not None and fi[t] >= 0:
                    cause[t] = False
                    cause[t, list(c)] = True
        return cls(torch.from_numpy(feats), torch.from_numpy(mask), torch.from_numpy(fi), torch.from_numpy(cause))

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def subset(self, idx) -> TrialBatch:
        idx = torch.as_tensor(np.asarray(idx), dtype=torch.long)
        return TrialBatch(self.features[idx], self.mask[idx], self.fail_index[idx], self.cause[idx])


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


class _Head(nn.Module):
    def __init__(self, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(1, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1))
        # Start near small risks (r ~ 0.02), as the paper's tables suggest.
        nn.init.constant_(self.net[-1].bias, -4.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.unsqueeze(-1)).squeeze(-1)


class LearnedRisk(nn.Module):
    """One head per element; ``forward(features) -> logits`` of shape (..., K).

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
    """

    def __init__(self, feature_names: Sequence[str] = FEATURE_NAMES, hidden: int = 16, mean=None, std=None, config=None):
        super().__init__()
        self.feature_names = tuple(feature_names)
        self.hidden = int(hidden)
        k = len(self.feature_names)
        self.heads = nn.ModuleList([_Head(self.hidden) for _ in range(k)])
        self.register_buffer("mean", torch.as_tensor(np.zeros(k) if mean is None else mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(np.ones(k) if std is None else std, dtype=torch.float32))
        self.config = dict(config or {})

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        x = (features - self.mean) / self.std
        return torch.stack([h(x[..., k]) for k, h in enumerate(self.heads)], dim=-1)

    def log_survival(self, features: torch.Tensor) -> torch.Tensor:
        """log(1 - r_k), shape like ``features``."""
        return F.logsigmoid(-self(features))

    def nll(self, batch: TrialBatch) -> torch.Tensor:
        """Mean negative log likelihood per trial."""
        return -trial_log_likelihood(self.log_survival(batch.features), batch).mean()

    # -- numpy side ---------------------------------------------------------------------------
    def curve(self, name: str):
        """A vectorised numpy callable feature -> r_k for element ``name``."""
        if name not in self.feature_names:
            raise ValueError(f"model has no head {name!r}; heads: {self.feature_names}")
        k = self.feature_names.index(name)
        head, mu, sd = self.heads[k], float(self.mean[k]), float(self.std[k])

        def r(x):
            arr = np.asarray(x, dtype=np.float32)
            flat = torch.from_numpy(np.ascontiguousarray(arr.reshape(-1)))
            with torch.no_grad():
                z = head((flat - mu) / sd)
            out = torch.sigmoid(z.double()).numpy().clip(0.0, 1.0 - 1e-9).reshape(arr.shape)
            return float(out) if out.ndim == 0 else out

        return r

    def risk(self, features: np.ndarray) -> np.ndarray:
        """(n, K) r_k table from an (n, K) feature array."""
        with torch.no_grad():
            return torch.sigmoid(self(torch.as_tensor(np.asarray(features), dtype=torch.float32)).double()).numpy()

    def elements(self, ctx: FeatureContext) -> list[FeatureElement]:
        """Risk elements with the learned curves, accepted by every planner."""
        return paper_elements(ctx, curves={n: self.curve(n) for n in self.feature_names}, names=self.feature_names)

    # -- persistence --------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write weights, normalisation and config atomically."""
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(
            {
                "format": MODEL_FORMAT,
                "feature_names": list(self.feature_names),
                "hidden": self.hidden,
                "state_dict": self.state_dict(),
                "config": self.config,
            },
            tmp,
        )
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path, expect: Mapping | None = None) -> LearnedRisk:
        """Load a model file; ``expect`` maps config keys to required values.

        Raises
        ------
        ValueError
            Missing or corrupt file, another format, or a config that differs from
            ``expect`` (the message names the keys).
        """
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"model file {path} does not exist")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=False)
            fmt = blob["format"]
            names = blob["feature_names"]
        except Exception as e:  # noqa: BLE001 - any unpickling problem means a bad file
            raise ValueError(f"model file {path} is corrupt or not a LearnedRisk file: {e}") from None
        if fmt != MODEL_FORMAT:
            raise ValueError(f"model file {path} has format {fmt}, this code reads {MODEL_FORMAT}")
        unknown = [n for n in names if n not in FEATURE_NAMES]
        if unknown:
            raise ValueError(f"model file {path} has heads for unknown features {unknown}")
        model = cls(names, hidden=blob["hidden"], config=blob.get("config"))
        model.load_state_dict(blob["state_dict"])
        if expect:
            diff = {k: (model.config.get(k), v) for k, v in expect.items() if model.config.get(k) != v}
            if diff:
                lines = ", ".join(f"{k}: file has {a!r}, expected {b!r}" for k, (a, b) in diff.items())
                raise ValueError(f"model file {path} was trained with an incompatible config ({lines})")
        model.eval()
        return model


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
) -> FitResult:
    """Maximum-likelihood fit with Adam and early stopping on the validation NLL.

    Deterministic for a given seed (CPU). The best validation state is returned.
    """
    if len(train) == 0 or len(val) == 0:
        raise ValueError("train and validation sets must both hold at least one trial")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    m = train.mask.unsqueeze(-1)
    flat = train.features[m.expand_as(train.features)].reshape(-1, train.features.shape[-1])
    mean = flat.mean(0)
    std = flat.std(0).clamp(min=1e-3)
    model = LearnedRisk(feature_names, hidden=hidden, mean=mean.numpy(), std=std.numpy(), config=config)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    best, best_state, bad, hist = float("inf"), None, 0, []
    epoch = 0
    for epoch in range(1, max_epochs + 1):  # noqa: B007 - read after the loop
        model.train()
        perm = torch.randperm(len(train), generator=gen)
        for lo in range(0, len(train), batch_size):
            b = train.subset(perm[lo : lo + batch_size])
            opt.zero_grad()
            loss = model.nll(b)
            loss.backward()
            opt.step()
        model.eval()
        with torch.no_grad():
            tr, va = float(model.nll(train)), float(model.nll(val))
        hist.append((tr, va))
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
        tr = float(model.nll(train))
    return FitResult(model, tr, best, epoch, hist)
