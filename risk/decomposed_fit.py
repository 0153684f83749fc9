"""Fitting :class:`risk.decomposed.DecomposedRisk`: curves first, pairs on what they leave,
then a bootstrap ensemble over training paths.

The likelihood is the paper's (Eq. 1-3, cause-specific at the failing state; see
:mod:`risk.learned`), written in hazards: a trial that passed states 0..j-1 and failed at j
contributes ``-sum_{i<j} H_i + log(1 - exp(-h_C(j))) - (H_j - h_C(j))``, with H_i the state's
total hazard and h_C the hazard of the elements its failure reason points to (a pair is in
C when either of its features is). Trials of one path share its features, so the data are
compressed to one row per (path, outcome, cause set) with a count: a fit costs the same
whatever the number of trials per path.

Steps (EBM's order, :func:`fit_decomposed`):

1. **Curves**: every feature's table, alone, to early stopping on the validation paths.
2. **Ranking** (a FAST-like screen): every candidate pair, each on its own with the curves
   (refitted with it, from the curves' fit) and a coarse table (``rank_knots``), is fitted to
   early stopping; its score is the validation NLL it gains over the curves. All candidates
   are fitted at once, as a batch of independent problems.
3. **Selection**: in the order of the ranking, a pair is added (curves and kept pairs refitted
   together, warm-started) and kept only when the validation NLL improves by at least
   ``min_gain`` nats per trial and that gain is ``min_z`` standard errors from zero, paths
   being the independent units (:func:`path_gain`); at most ``max_pairs``.
4. **Ensemble** and **dispersion**: ``members`` refits of the chosen model on bootstrap resamples of the training
   *paths* (each member its own multinomial path counts; member 0 is the plain fit when
   ``members`` is 1), each stopped on the same validation paths; then every member is purified
   (:func:`risk.decomposed.purify`); then the path-level over-dispersion on the validation
   paths (:func:`fit_dispersion`; its MLE, or the upper end of its interval), which widens
   path intervals by what the features miss.

Every table is log-hazards at knots (h = exp(theta)); a roughness penalty on the hazards
(second differences along each curve, first differences along each pair axis, per knot
step) keeps tables smooth where data are thin. It is on h, not theta: the likelihood's
gradient in theta scales with h, and a penalty on theta would hold a small pair at zero
however strongly the data ask for it. The maps from knot hazards to rows are sparse products
(:class:`_Sparse`; 7x faster a step than dense ones on the main job's data). Deterministic for
a seed (CPU, one thread).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from itertools import combinations

import numpy as np
import scipy.sparse as sp
import torch

from .decomposed import DecomposedRisk, check_pairs, interp_weights, make_knots, pair_name, purify

__all__ = ["PathSet", "DecomposedFitConfig", "DecomposedFit", "fit_decomposed", "path_set", "fit_dispersion",
           "dispersion_mle", "dispersion_interval"]


@dataclass
class DecomposedFitConfig:
    """Settings of :func:`fit_decomposed` (``model.*`` of ``training/fit_risk.py``)."""

    max_knots: int = 16
    """Knots per curve: the distinct training values when there are at most this many, else
    quantiles."""
    pair_knots: int = 16
    """Knots per pair axis (a subset of the curve's knots, so purification is exact)."""
    rank_knots: int = 5
    """Knots per pair axis in the ranking screen (coarse, as EBM's FAST screens pairs with a
    cheap model before fitting the chosen ones in full)."""
    pairs: list | None = None
    """Pairs to use (``["turn:distance", ...]``), skipping ranking and selection; None (this
    default) chooses them from the data."""
    max_pairs: int = 8
    """Most pairs the selection keeps."""
    min_gain: float = 0.002
    """Validation NLL gain [nats per trial] a pair must bring to be kept."""
    min_z: float = 1.645
    """And the z-score the gain must reach over validation paths (:func:`path_gain`): the
    gain summed per validation path (the unit its trials share), its mean over its standard
    error. 1.645 (this default) is a one-sided 5% test: a pair is kept only when a gain as
    large would come from the draw of validation paths alone less than 1 time in 20 (pairs
    kept on gains of z 0.7-1.4 were the ones that put risk on the wrong levels of the
    attribution check, docs/learned-risk.md). 0 keeps any gain of ``min_gain``."""
    members: int = 8
    """Ensemble size: bootstrap refits over training paths."""
    smooth: float = 0.001
    """Roughness penalty weight on the knot hazards (per trial's NLL)."""
    lr: float = 0.05
    """Adam step size on the log-hazards."""
    max_steps: int = 1500
    """Upper bound on full-batch steps per fit."""
    rank_steps: int = 400
    """Upper bound on steps of the ranking screen."""
    patience: int = 100
    """Early stopping: steps without validation improvement."""
    check_every: int = 5
    """Steps between validation checks (each costs about one step)."""
    min_steps: int = 150
    """Steps before early stopping may end a fit (a pair starts near zero and needs them to
    grow)."""
    dispersion: bool = True
    """Fit the path-level over-dispersion on the validation paths (:func:`fit_dispersion`),
    so that path intervals cover what the features miss, not only the members' spread."""
    dispersion_confidence: float | None = None
    """phi as the upper end of its profile-likelihood interval at this confidence
    (:func:`dispersion_interval`), for intervals that stay wide enough when phi is poorly
    determined; None (this default): its maximum-likelihood value."""
    seed: int = 0

    def validate(self) -> None:
        for k, lo in (("max_knots", 2), ("pair_knots", 2), ("rank_knots", 2), ("members", 1), ("max_steps", 1), ("rank_steps", 1), ("patience", 1), ("min_steps", 0), ("check_every", 1)):
            v = getattr(self, k)
            if type(v) is not int or v < lo:
                raise ValueError(f"model.{k} must be an int >= {lo}, got {v!r}")
        if type(self.max_pairs) is not int or self.max_pairs < 0:
            raise ValueError(f"model.max_pairs must be an int >= 0, got {self.max_pairs!r}")
        for k in ("min_gain", "min_z", "smooth"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < float("inf")):
                raise ValueError(f"model.{k} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.lr, (int, float)) and 0 < self.lr <= 1):
            raise ValueError(f"model.lr must be in (0, 1], got {self.lr!r}")
        c = self.dispersion_confidence
        if c is not None and not (isinstance(c, (int, float)) and not isinstance(c, bool) and 0 < c < 1):
            raise ValueError(f"model.dispersion_confidence must be in (0, 1) or None, got {c!r}")


@dataclass
class PathSet:
    """Trials compressed by path: ``feats`` (P, L, K) per path with ``n_states`` (P,); one row
    per (path, outcome, cause set): ``row_path`` (R,), ``fail`` (R,) (-1 = success), ``cause``
    (R, K) bool, ``count`` (R,); ``path_group`` (P,) the path id (bootstrap unit)."""

    feats: np.ndarray
    n_states: np.ndarray
    row_path: np.ndarray
    fail: np.ndarray
    cause: np.ndarray
    count: np.ndarray
    path_group: np.ndarray

    @property
    def trials(self) -> float:
        return float(self.count.sum())


def path_set(batch, path_ids: Sequence[int]) -> PathSet:
    """Compress a :class:`risk.learned.TrialBatch` whose trial t flew path ``path_ids[t]``."""
    f = batch.features.numpy().astype(float)
    full = batch.full_mask.numpy()
    fail = batch.fail_index.numpy()
    cause = batch.cause.numpy()
    pid = np.asarray(path_ids)
    if len(pid) != len(f):
        raise ValueError(f"path_ids has {len(pid)} entries for {len(f)} trials")
    keys: dict[bytes, int] = {}
    paths, groups, nst = [], [], []
    rows: dict[tuple, int] = {}
    rp, rf, rc, cnt = [], [], [], []
    for t in range(len(f)):
        n = int(full[t].sum())
        key = np.int64(pid[t]).tobytes() + f[t, :n].tobytes()
        p = keys.get(key)
        if p is None:
            p = keys[key] = len(paths)
            paths.append(f[t])
            groups.append(int(pid[t]))
            nst.append(n)
        c = cause[t] if fail[t] >= 0 else np.ones(cause.shape[1], dtype=bool)
        rk = (p, int(fail[t]), c.tobytes())
        r = rows.get(rk)
        if r is None:
            rows[rk] = len(rp)
            rp.append(p), rf.append(int(fail[t])), rc.append(c), cnt.append(1.0)
        else:
            cnt[r] += 1.0
    return PathSet(np.stack(paths), np.array(nst), np.array(rp), np.array(rf), np.stack(rc), np.array(cnt),
                   np.array(groups))


@dataclass
class _Spec:
    names: tuple[str, ...]
    knots: list[np.ndarray]
    pairs: tuple[tuple[int, int], ...]
    pair_knots: list[tuple[np.ndarray, np.ndarray]]

    @property
    def offsets(self) -> np.ndarray:
        """Start of each element's block in the knot vector (curves, then pairs), and the end."""
        sizes = [len(t) for t in self.knots] + [len(ka) * len(kb) for ka, kb in self.pair_knots]
        return np.concatenate([[0], np.cumsum(sizes)]).astype(int)


class _Data:
    """A PathSet as linear maps of the knot hazards h (all elements' knots, one vector).

    Given the interpolation weights, every quantity of the likelihood is linear in h: with
    ``B`` the (state x knot) interpolation matrix, a row's hazard before its end state is
    ``A @ h`` (A = sum of B's rows of states 0..end-1), its end state's total ``J @ h`` and
    the part of the elements in its cause set ``Cm @ h``. So a step of the fit is three small
    matrix products, whatever the number of states."""

    def __init__(self, ps: PathSet, spec: _Spec):
        self.ps = ps
        n_p, length, _ = ps.feats.shape
        self.offsets = spec.offsets
        n = int(self.offsets[-1])
        # per element, the (P, L, n_e) interpolation weights, written into one (P, L, N) array
        w_all = np.zeros((n_p, length, n))
        for k, t in enumerate(spec.knots):
            lo, w = interp_weights(ps.feats[:, :, k], t)
            hi = np.minimum(lo + 1, len(t) - 1)
            o = self.offsets[k]
            _add(w_all, o + lo, 1 - w)
            _add(w_all, o + hi, w)
        for q, ((a, b), (ka, kb)) in enumerate(zip(spec.pairs, spec.pair_knots)):
            la, wa = interp_weights(ps.feats[:, :, a], ka)
            lb, wb = interp_weights(ps.feats[:, :, b], kb)
            ha, hb = np.minimum(la + 1, len(ka) - 1), np.minimum(lb + 1, len(kb) - 1)
            o = self.offsets[len(spec.knots) + q]
            nb = len(kb)
            for ia, fa in ((la, 1 - wa), (ha, wa)):
                for ib, fb in ((lb, 1 - wb), (hb, wb)):
                    _add(w_all, o + ia * nb + ib, fa * fb)
        valid = np.arange(length)[None, :] < ps.n_states[:, None]
        w_all *= valid[..., None]
        cum = np.concatenate([np.zeros((n_p, 1, n)), np.cumsum(w_all, axis=1)], axis=1)  # (P, L+1, N)
        end = np.where(ps.fail >= 0, ps.fail, ps.n_states[ps.row_path])
        a_mat = cum[ps.row_path, end]  # (R, N)
        j = np.clip(ps.fail, 0, None)
        j_mat = w_all[ps.row_path, j] * (ps.fail >= 0)[:, None]
        # cause mask per knot column: a curve by its feature, a pair when either feature is
        col_cause = np.zeros((len(ps.fail), n), dtype=bool)
        for k in range(len(spec.knots)):
            col_cause[:, self.offsets[k]:self.offsets[k + 1]] = ps.cause[:, [k]]
        for q, (a, b) in enumerate(spec.pairs):
            e = len(spec.knots) + q
            col_cause[:, self.offsets[e]:self.offsets[e + 1]] = (ps.cause[:, a] | ps.cause[:, b])[:, None]
        self.mats = tuple(sp.csr_matrix(m) for m in (a_mat, j_mat, j_mat * col_cause))
        """A, J, Cm as scipy CSR (R, N)."""
        self.sA, self.sJ, self.sCm = (_Sparse(m) for m in self.mats)
        self.failed = torch.from_numpy(ps.fail >= 0)
        self.count = torch.from_numpy(ps.count).double()


def _add(out: np.ndarray, col: np.ndarray, w: np.ndarray) -> None:
    """out[p, l, col[p, l]] += w[p, l]."""
    pi, li = np.indices(col.shape)
    np.add.at(out, (pi, li, col), w)


class _Sparse:
    """A fixed (R, N) matrix W kept as CSR twice, W and W^T, for ``apply(h) = h @ W.T``.

    The interpolation maps are 2-9% non-zero, and a dense product streams all of W (8 MB for
    the main job's rows) through memory at every step: the fit was bound by that traffic
    (``studies/fit_step_cost.py``). The transposed copy makes the backward product a sparse
    one too (torch's own sparse backward transposes W at every call). A CSR row's non-zeros
    are summed in the same order whatever the other rows or columns are, so a product's
    entries do not depend on how members or candidates are batched."""

    def __init__(self, w):
        w = sp.csr_matrix(w, dtype=float)
        self.w, self.wt = _torch_csr(w), _torch_csr(w.T.tocsr())

    def apply(self, h: torch.Tensor) -> torch.Tensor:
        """(M, N) -> (M, R)."""
        return _SparseProduct.apply(h, self.w, self.wt)


def _torch_csr(m) -> torch.Tensor:
    m.sort_indices()
    with warnings.catch_warnings():  # torch calls its CSR layout "beta"; products are all this uses
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta state")
        # scipy's canonical CSR (sorted, in range) is valid by construction: no invariant checks
        return torch.sparse_csr_tensor(torch.from_numpy(m.indptr.astype(np.int64)),
                                       torch.from_numpy(m.indices.astype(np.int64)),
                                       torch.from_numpy(m.data.astype(np.float64)), size=m.shape,
                                       check_invariants=False)


class _SparseProduct(torch.autograd.Function):
    """h @ W.T for a constant sparse W: forward W h^T, backward W^T g^T (both CSR)."""

    @staticmethod
    def forward(ctx, h, w, wt):
        ctx.wt = wt
        return (w @ h.T.contiguous()).T

    @staticmethod
    def backward(ctx, g):
        return (ctx.wt @ g.T.contiguous()).T, None, None


class _Tables(torch.nn.Module):
    """Log-hazard knot values of M members, all elements in one (M, N) parameter;
    ``mask`` (M, N) switches knots off (the ranking's one pair per member)."""

    def __init__(self, spec: _Spec, members: int, init=None, mask=None):
        super().__init__()
        self.offsets = spec.offsets
        self.n_curve = int(self.offsets[len(spec.knots)])
        n = int(self.offsets[-1])
        theta = np.full((members, n), float(np.log(1e-3)))
        theta[:, : self.n_curve] = np.log(0.01)
        if init is not None:
            theta[:] = np.broadcast_to(init, theta.shape)
        self.theta = torch.nn.Parameter(torch.from_numpy(theta.copy()))
        self.register_buffer("mask", torch.ones((members, n), dtype=torch.float64) if mask is None
                             else torch.as_tensor(mask, dtype=torch.float64))
        # roughness: second differences along each curve, first differences along each pair axis
        rows = []
        for k, t in enumerate(spec.knots):
            o = self.offsets[k]
            for i in range(1, len(t) - 1):
                rows.append({o + i - 1: 1.0, o + i: -2.0, o + i + 1: 1.0})
        for q, (ka, kb) in enumerate(spec.pair_knots):
            o, nb = self.offsets[len(spec.knots) + q], len(kb)
            for ia in range(len(ka)):
                for ib in range(nb):
                    if ia + 1 < len(ka):
                        rows.append({o + ia * nb + ib: -1.0, o + (ia + 1) * nb + ib: 1.0})
                    if ib + 1 < nb:
                        rows.append({o + ia * nb + ib: -1.0, o + ia * nb + ib + 1: 1.0})
        r_i = [r for r, row in enumerate(rows) for _ in row]
        c_i = [c for row in rows for c in row]
        vals = [v for row in rows for v in row.values()]
        self._diff = _Sparse(sp.csr_matrix((vals, (r_i, c_i)), shape=(len(rows), n))) if rows else None

    def knot_hazards(self) -> torch.Tensor:
        return torch.exp(self.theta.clamp(-20, 5)) * self.mask

    def row_nll(self, d: _Data, h: torch.Tensor | None = None) -> torch.Tensor:
        """(M, R) negative log likelihood of each row (one trial of it)."""
        h = self.knot_hazards() if h is None else h
        before = d.sA.apply(h)
        h_j = d.sJ.apply(h)
        h_c = d.sCm.apply(h).clamp(min=1e-12)
        fail_term = torch.log(-torch.expm1(-h_c)) - (h_j - h_c)
        return before - torch.where(d.failed[None], fail_term, torch.zeros_like(fail_term))

    def roughness(self) -> torch.Tensor:
        if self._diff is None:
            return torch.zeros(self.theta.shape[0], dtype=torch.float64)
        return self._diff.apply(self.knot_hazards()).pow(2).sum(1)

    def tables(self, spec: _Spec) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(curves [(M, n_k)], pairs [(M, na, nb)]) of knot hazards."""
        with torch.no_grad():
            h = self.knot_hazards().numpy()
        m = h.shape[0]
        curves = [h[:, self.offsets[k]:self.offsets[k + 1]] for k in range(len(spec.knots))]
        pairs = [h[:, self.offsets[len(spec.knots) + q]:self.offsets[len(spec.knots) + q + 1]].reshape(m, len(ka), len(kb))
                 for q, (ka, kb) in enumerate(spec.pair_knots)]
        return curves, pairs


def _train(tables: _Tables, train: _Data, val: _Data | None, weights: torch.Tensor, cfg: DecomposedFitConfig,
           freeze_curves: bool = False, steps: int | None = None) -> tuple[np.ndarray, int]:
    """Full-batch Adam on the weighted training rows (``weights`` (M, R)).

    With ``val``: to early stopping per member (not before ``min_steps``), each member left
    at its best validation state; returns (best validation NLL per member, the step of the
    best, the latest over members). Without: exactly ``steps`` steps; returns (nan, steps).
    ``freeze_curves`` keeps the curve knots where they are (the ranking)."""
    m = weights.shape[0]
    opt = torch.optim.Adam([tables.theta], lr=cfg.lr)
    wsum = weights.sum(1)
    grad_mask = torch.ones_like(tables.theta)
    if freeze_curves:
        grad_mask[:, : tables.n_curve] = 0.0
    best = np.full(m, np.inf)
    best_step = np.zeros(m, dtype=int)
    best_theta = tables.theta.detach().clone()
    bad = np.zeros(m, dtype=int)
    n_steps = cfg.max_steps if steps is None else steps
    for step in range(1, n_steps + 1):
        opt.zero_grad()
        nll = (tables.row_nll(train) * weights).sum(1) / wsum
        loss = (nll + cfg.smooth * tables.roughness()).sum()
        loss.backward()
        tables.theta.grad.mul_(grad_mask)
        opt.step()
        if val is None or (step % cfg.check_every and step != n_steps):
            continue
        with torch.no_grad():
            va = ((tables.row_nll(val) * val.count).sum(1) / val.ps.trials).numpy()
        better = va < best - 1e-7
        if better.any():
            idx = torch.from_numpy(np.nonzero(better)[0])
            best_theta[idx] = tables.theta.detach()[idx]
            best[better] = va[better]
            best_step[better] = step
        bad = np.where(better, 0, bad + cfg.check_every)
        if step >= cfg.min_steps and (bad >= cfg.patience).all():
            break
    if val is None:
        return np.full(m, np.nan), n_steps
    with torch.no_grad():
        tables.theta.copy_(best_theta)
    return best, int(best_step.max())


@dataclass
class DecomposedFit:
    """What :func:`fit_decomposed` returns: the model and the record of its choices."""

    model: DecomposedRisk
    curves_val_nll: float
    """Validation NLL of the curves alone (step 1)."""
    val_nll: float
    """Validation NLL of the chosen model fitted on all training paths (step 3)."""
    ranking: list[dict] = field(default_factory=list)
    """Every candidate pair with its validation gain over the curves (step 2), best first."""
    selection: list[dict] = field(default_factory=list)
    """Each pair tried in step 3: its gain over the model before it, and whether it was kept."""
    member_val_nll: list[float] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


def _spec(names, train: PathSet, pairs, cfg: DecomposedFitConfig) -> _Spec:
    flat = train.feats[np.arange(train.feats.shape[1])[None, :] < train.n_states[:, None]]
    knots = [make_knots(flat[:, k], cfg.max_knots) for k in range(len(names))]
    pk = []
    for a, b in pairs:
        sub = []
        for k in (a, b):
            t = knots[k]
            sub.append(t if len(t) <= cfg.pair_knots else
                       np.unique(t[np.round(np.linspace(0, len(t) - 1, cfg.pair_knots)).astype(int)]))
        pk.append(tuple(sub))
    return _Spec(tuple(names), knots, tuple(pairs), pk)


def _support(train: PathSet, spec: _Spec) -> list[np.ndarray]:
    """Pair-grid cells touched by a training state (either interpolation corner with weight)."""
    flat = train.feats[np.arange(train.feats.shape[1])[None, :] < train.n_states[:, None]]
    out = []
    for (a, b), (ka, kb) in zip(spec.pairs, spec.pair_knots):
        s = np.zeros((len(ka), len(kb)), dtype=bool)
        la, wa = interp_weights(flat[:, a], ka)
        lb, wb = interp_weights(flat[:, b], kb)
        for da, ua in ((0, wa < 1), (1, wa > 0)):
            for db, ub in ((0, wb < 1), (1, wb > 0)):
                ok = ua & ub
                s[np.minimum(la[ok] + da, len(ka) - 1), np.minimum(lb[ok] + db, len(kb) - 1)] = True
        out.append(s)
    return out


def _rank(spec: _Spec, start: np.ndarray, train: _Data, val: _Data, cfg: DecomposedFitConfig) -> np.ndarray:
    """Validation NLL of the curves plus each pair of ``spec`` alone, every candidate fitted
    to early stopping from ``start`` (the curves-only fit, the pairs near zero): the ranking
    screen. The curves are refitted with each pair, since a pair (a hazard >= 0) can only add
    risk: on frozen curves it could not take back what the curves spread over states where a
    pair of features says there is none. The candidates, their pair blocks padded to one
    width, are fitted together as a batch of independent problems (:class:`_RankBatch`)."""
    n_c = sum(len(t) for t in spec.knots)
    sizes = [len(ka) * len(kb) for ka, kb in spec.pair_knots]
    width, q = n_c + max(sizes), len(sizes)
    off = np.concatenate([[n_c], n_c + np.cumsum(sizes)]).astype(int)

    def stack(d: _Data) -> list[_Sparse]:
        """Each of A, J, Cm as one block-diagonal map, a (R, width) block per candidate:
        the curves' columns, then the candidate's pair block, then zeros to the width."""
        out = []
        for m in d.mats:
            m = m.tocsc()
            blocks = [sp.hstack([m[:, :n_c], m[:, off[i]:off[i + 1]],
                                 sp.csc_matrix((m.shape[0], width - n_c - sizes[i]))], format="csr") for i in range(q)]
            out.append(_Sparse(sp.block_diag(blocks, format="csr")))
        return out

    tm, vm = stack(train), stack(val)
    valid = torch.zeros((q, width), dtype=torch.float64)
    theta0 = np.full((q, width), np.log(1e-3))
    theta0[:, :n_c] = start[:n_c]
    diffs = []
    for i, (ka, kb) in enumerate(spec.pair_knots):
        valid[i, : n_c + sizes[i]] = 1.0
        theta0[i, n_c:n_c + sizes[i]] = start[off[i]:off[i + 1]]
        rows, cols, vals = [], [], []
        o = 0
        for t in spec.knots:  # curves: second differences
            for j in range(1, len(t) - 1):
                r = len(rows) // 3
                rows += [r] * 3
                cols += [o + j - 1, o + j, o + j + 1]
                vals += [1.0, -2.0, 1.0]
            o += len(t)
        nb = len(kb)
        for ia in range(len(ka)):
            for ib in range(nb):
                for ja, jb in ((ia + 1, ib), (ia, ib + 1)):
                    if ja < len(ka) and jb < nb:
                        r = rows[-1] + 1 if rows else 0
                        rows += [r, r]
                        cols += [n_c + ia * nb + ib, n_c + ja * nb + jb]
                        vals += [-1.0, 1.0]
        diffs.append(sp.csr_matrix((vals, (rows, cols)), shape=(2 * width, width)))
    diff = _Sparse(sp.block_diag(diffs, format="csr"))
    problem = _RankBatch(theta0, valid, diff, tm, vm, train, val, cfg)
    best, bad = np.full(q, np.inf), np.zeros(q, dtype=int)
    for step in range(1, cfg.rank_steps + 1):
        va = problem.step(check=step % cfg.check_every == 0)
        if va is None:
            continue
        better = va < best - 1e-7
        best[better] = va[better]
        bad = np.where(better, 0, bad + cfg.check_every)
        if step >= cfg.min_steps and (bad >= cfg.patience).all():
            break
    return best


class _RankBatch:
    """The ranking's candidates as one problem: their parameters (Q, W) and Adam state, and
    their maps as block-diagonal sparse maps (a block per candidate; ``tm``, ``vm`` A, J, Cm
    of the training and validation rows, ``diff`` the roughness), so that a step costs the
    candidates' non-zeros."""

    def __init__(self, theta0, valid, diff: _Sparse, tm, vm, train: _Data, val: _Data, cfg: DecomposedFitConfig):
        self.q = len(theta0)
        self.theta = torch.nn.Parameter(torch.from_numpy(theta0.copy()))
        self.opt = torch.optim.Adam([self.theta], lr=cfg.lr)
        self.valid, self.diff, self.tm, self.vm = valid, diff, tm, vm
        self.train, self.val, self.smooth = train, val, cfg.smooth

    def _h(self) -> torch.Tensor:  # (1, Q W)
        return (torch.exp(self.theta.clamp(-20, 5)) * self.valid).reshape(1, -1)

    def _nll(self, mats, d: _Data) -> torch.Tensor:  # (Q, R)
        h = self._h()
        before, h_j, h_c = (m.apply(h).reshape(self.q, -1) for m in mats)
        h_c = h_c.clamp(min=1e-12)
        fail_term = torch.log(-torch.expm1(-h_c)) - (h_j - h_c)
        return before - torch.where(d.failed[None], fail_term, torch.zeros_like(fail_term))

    def step(self, check: bool) -> np.ndarray | None:
        """One Adam step; with ``check``, then the validation NLL per candidate."""
        self.opt.zero_grad()
        rough = self.diff.apply(self._h()).reshape(self.q, -1).pow(2).sum(1)
        tr = self.train
        loss = ((self._nll(self.tm, tr) * tr.count[None]).sum(1) / tr.ps.trials + self.smooth * rough).sum()
        loss.backward()
        self.opt.step()
        if not check:
            return None
        with torch.no_grad():
            return ((self._nll(self.vm, self.val) * self.val.count[None]).sum(1) / self.val.ps.trials).numpy()


def _path_nll(tables: _Tables, d: _Data) -> np.ndarray:
    """(G,) member 0's validation NLL summed over each path group's trials (groups sorted)."""
    with torch.no_grad():
        row = (tables.row_nll(d)[0] * d.count).numpy()
    groups, gi = np.unique(d.ps.path_group[d.ps.row_path], return_inverse=True)
    return np.bincount(gi, weights=row, minlength=len(groups))


def path_gain(before: np.ndarray, after: np.ndarray, trials: float) -> tuple[float, float]:
    """(gain per trial, z): the validation NLL gained from ``before`` to ``after`` (each (G,),
    summed per path), and the gain over its standard error when paths are the independent
    units (the per-path differences' sample spread times sqrt(G)). z is +inf for a gain of
    no spread and 0 for none at all."""
    d = np.asarray(before, float) - np.asarray(after, float)
    gain = float(d.sum() / trials)
    se = float(np.sqrt(len(d)) * d.std(ddof=1) / trials) if len(d) > 1 else 0.0
    if se == 0.0:
        return gain, (0.0 if gain == 0 else float(np.copysign(np.inf, gain)))
    return gain, gain / se


def fit_dispersion(model: DecomposedRisk, paths: PathSet, confidence: float | None = None) -> float:
    """Path-level over-dispersion phi of ``model`` on ``paths``: each path group's failures k
    of n trials around the model's Eq. 3 risk r of the path (a group is one unit: a route
    flown under several path ids counts once, with all its trials). phi = 0 is the binomial
    (the features say all there is); phi > 0 measures what they miss, which the bootstrap
    members cannot show. Fitted on the validation paths.

    ``confidence`` None: the maximum-likelihood phi (:func:`dispersion_mle`); else the upper
    end of its profile-likelihood interval at that confidence (:func:`dispersion_interval`),
    the largest phi the data do not reject."""
    groups = np.unique(paths.path_group)
    k, n, r = np.zeros(len(groups)), np.zeros(len(groups)), np.zeros(len(groups))
    for i, g in enumerate(groups):
        rows = paths.path_group[paths.row_path] == g
        n[i] = paths.count[rows].sum()
        k[i] = paths.count[rows & (paths.fail >= 0)].sum()
        p = int(np.flatnonzero(paths.path_group == g)[0])
        r[i] = -np.expm1(-model.hazards(paths.feats[p, : paths.n_states[p]]).sum())
    if confidence is None:
        return dispersion_mle(k, n, r)
    return dispersion_interval(k, n, r, confidence)[1]


_PHI_MAX = 0.9
"""Upper end of the dispersion search: phi near 1 makes every path all-or-nothing."""


def _dispersion_data(k, n, r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k, n, r = (np.asarray(v, dtype=float) for v in (k, n, r))
    if k.ndim != 1 or not k.shape == n.shape == r.shape or k.size == 0:
        raise ValueError(f"dispersion needs equal-length, non-empty 1-d failures, trials and risks; got shapes "
                         f"{k.shape}, {n.shape}, {r.shape}")
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(n)) and np.all(np.isfinite(r))):
        raise ValueError("dispersion: failures, trials and risks must be finite")
    if np.any(n < 1) or np.any(k < 0) or np.any(k > n) or np.any(k != np.round(k)) or np.any(n != np.round(n)):
        raise ValueError("dispersion: each path needs integer trials n >= 1 and failures 0 <= k <= n")
    if np.any((r < 0) | (r > 1)):
        raise ValueError("dispersion: risks must be probabilities in [0, 1]")
    return k, n, np.clip(r, 1e-6, 1 - 1e-6)


def _dispersion_nll(phi: float, k: np.ndarray, n: np.ndarray, r: np.ndarray) -> float:
    from scipy.stats import betabinom

    c = 1.0 / phi - 1.0
    return -float(betabinom.logpmf(k, n, r * c, (1 - r) * c).sum())


def dispersion_mle(k, n, r) -> float:
    """Maximum-likelihood over-dispersion phi of paths with failures ``k`` of ``n`` trials
    around predicted risks ``r`` (one entry per path): each path's true failure rate is
    Beta(r (1/phi - 1), (1 - r)(1/phi - 1)), of variance phi r (1 - r), its failures
    binomial given it (beta-binomial). 0 when the binomial (phi -> 0) fits at least as well.
    scipy's bounded scalar minimiser over [1e-6, 0.9]. Raises ValueError on counts that are
    no counts or risks outside [0, 1]."""
    from scipy.optimize import minimize_scalar

    k, n, r = _dispersion_data(k, n, r)
    res = minimize_scalar(_dispersion_nll, bounds=(1e-6, _PHI_MAX), method="bounded", args=(k, n, r),
                          options={"xatol": 1e-5})
    return float(res.x) if _dispersion_nll(res.x, k, n, r) < _dispersion_nll(1e-6, k, n, r) else 0.0


def dispersion_interval(k, n, r, confidence: float = 0.95) -> tuple[float, float]:
    """Profile-likelihood interval of :func:`dispersion_mle`'s phi: the phi in [0, 0.9] whose
    negative log-likelihood is within chi2(1, confidence) / 2 of the minimum (scipy's brentq
    on each side). A bound at 0 or 0.9 means the data do not exclude that end."""
    from scipy.optimize import brentq
    from scipy.stats import chi2

    if not 0 < confidence < 1:
        raise ValueError(f"dispersion_interval: confidence must be in (0, 1), got {confidence!r}")
    k, n, r = _dispersion_data(k, n, r)
    lo_end = 1e-6
    best = max(dispersion_mle(k, n, r), lo_end)
    cut = _dispersion_nll(best, k, n, r) + chi2.ppf(confidence, 1) / 2
    f = lambda phi: _dispersion_nll(phi, k, n, r) - cut  # noqa: E731
    lo = 0.0 if f(lo_end) <= 0 else brentq(f, lo_end, best, xtol=1e-7)
    hi = _PHI_MAX if f(_PHI_MAX) <= 0 else brentq(f, best, _PHI_MAX, xtol=1e-7)
    return float(lo), float(hi)


def _blocks(spec: _Spec, theta: np.ndarray) -> dict:
    """Member 0's log-hazard blocks of a spec by element key (feature index, or (a, b))."""
    keys = list(range(len(spec.knots))) + list(spec.pairs)
    off = spec.offsets
    return {k: theta[off[i]:off[i + 1]].copy() for i, k in enumerate(keys)}


def _init(spec: _Spec, known: dict) -> np.ndarray:
    """A start vector for ``spec``: the ``known`` blocks, the defaults elsewhere."""
    parts = []
    for k, t in enumerate(spec.knots):
        parts.append(known.get(k, np.full(len(t), np.log(0.01))))
    for pr, (ka, kb) in zip(spec.pairs, spec.pair_knots):
        parts.append(known.get(pr, np.full(len(ka) * len(kb), np.log(1e-3))))
    return np.concatenate(parts)


def fit_decomposed(train: PathSet, val: PathSet, feature_names: Sequence[str], cfg: DecomposedFitConfig | None = None,
                   config: dict | None = None, progress=None) -> DecomposedFit:
    """Fit curves, choose pairs, fit the ensemble (see the module docstring).

    ``train`` and ``val`` are compressed trials (:func:`path_set`) of disjoint paths with
    rows in the columns ``feature_names``; ``progress`` (optional) is called with one line
    per step. Raises ValueError for a bad config or rows of the wrong width."""
    cfg = cfg or DecomposedFitConfig()
    cfg.validate()
    names = tuple(feature_names)
    if train.feats.shape[2] != len(names) or val.feats.shape[2] != len(names):
        raise ValueError(f"feature rows must have {len(names)} columns ({list(names)})")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    seconds: dict[str, float] = {}

    def lap(name: str) -> None:
        seconds[name] = time.perf_counter() - t0 - sum(seconds.values())

    try:
        torch.manual_seed(cfg.seed)
        say = progress or (lambda msg: None)
        ones = torch.from_numpy(train.count)[None].double()
        # 1. curves
        spec0 = _spec(names, train, (), cfg)
        t_curves = _Tables(spec0, 1)
        base, _ = _train(t_curves, _Data(train, spec0), _Data(val, spec0), ones, cfg)
        known = _blocks(spec0, t_curves.theta.detach().numpy()[0])
        cur_paths = _path_nll(t_curves, _Data(val, spec0))
        lap("curves")
        say(f"curves: validation NLL {base[0]:.4f}")
        ranking, selection = [], []
        if cfg.pairs is not None:
            chosen = [tuple(names.index(n) for n in p) for p in check_pairs(cfg.pairs, names)]
        else:
            # 2. ranking: every pair alone on the frozen curves, all at once
            cands = list(combinations(range(len(names)), 2))
            spec_c = _spec(names, train, cands, replace(cfg, pair_knots=cfg.rank_knots))
            gains = _rank(spec_c, _init(spec_c, known), _Data(train, spec_c), _Data(val, spec_c), cfg)
            order = np.argsort(gains, kind="stable")
            ranking = [{"pair": pair_name(names[cands[i][0]], names[cands[i][1]]),
                        "gain": float(base[0] - gains[i])} for i in order]
            lap("ranking")
            say("pair ranking: " + ", ".join(f"{r['pair']} {r['gain']:+.4f}" for r in ranking[:6]))
            # 3. selection, warm-started from the model so far and the pair's ranking fit
            chosen = []
            for i, r in zip(order, ranking):  # ranking[j] is candidate order[j]
                if len(chosen) >= cfg.max_pairs or r["gain"] < cfg.min_gain:
                    break
                q = cands[i]
                trial = [*chosen, q]
                spec_t = _spec(names, train, trial, cfg)
                tab = _Tables(spec_t, 1, init=_init(spec_t, known))
                vad_t = _Data(val, spec_t)
                _train(tab, _Data(train, spec_t), vad_t, ones, cfg)
                t_paths = _path_nll(tab, vad_t)
                gain, z = path_gain(cur_paths, t_paths, val.trials)
                keep = gain >= cfg.min_gain and z >= cfg.min_z
                selection.append({"pair": r["pair"], "gain": gain, "z": z, "kept": bool(keep)})
                say(f"pair {r['pair']}: gain {gain:+.4f} (z {z:.1f}) -> {'kept' if keep else 'dropped'}")
                if keep:
                    chosen, cur_paths = trial, t_paths
                    known = _blocks(spec_t, tab.theta.detach().numpy()[0])
            lap("selection")
        spec = _spec(names, train, chosen, cfg)
        trd, vad = _Data(train, spec), _Data(val, spec)
        # The chosen model on all training paths, from the constant start, to early stopping:
        # its best step is the recipe every member follows (same start, same number of steps,
        # its own bootstrap counts), so the members differ by their data only.
        full = _Tables(spec, 1)
        v_full, n_steps = _train(full, trd, vad, ones, cfg)
        # 4. ensemble: multinomial path counts per member
        if cfg.members == 1:
            tables = full
        else:
            rng = np.random.default_rng(cfg.seed)
            groups = np.unique(train.path_group)
            gi = np.searchsorted(groups, train.path_group[train.row_path])
            draws = rng.multinomial(len(groups), np.full(len(groups), 1.0 / len(groups)), size=cfg.members)
            w = draws[:, gi] * train.count[None]
            tables = _Tables(spec, cfg.members)
            _train(tables, trd, None, torch.from_numpy(np.asarray(w, dtype=float)), cfg, steps=max(n_steps, 1))
        with torch.no_grad():
            member_val = ((tables.row_nll(vad) * vad.count).sum(1) / val.trials).numpy()
        lap("ensemble")
        curves, ptabs = tables.tables(spec)
        support = _support(train, spec)
        for q, ((a, b), (ka, kb)) in enumerate(zip(spec.pairs, spec.pair_knots)):
            curves[a], curves[b], ptabs[q] = purify(curves[a], curves[b], ptabs[q], spec.knots[a], spec.knots[b],
                                                    ka, kb, support[q])
        model = DecomposedRisk(names, spec.knots, curves, [(names[a], names[b]) for a, b in spec.pairs],
                               spec.pair_knots, ptabs, support, config)
        if cfg.dispersion:
            model.dispersion, model._mean = fit_dispersion(model, val, cfg.dispersion_confidence), None  # the mean model carries it too
        seconds["total"] = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    return DecomposedFit(model, float(base[0]), float(v_full[0]), ranking, selection,
                         [float(v) for v in member_val], seconds)
