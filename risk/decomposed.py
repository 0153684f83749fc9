"""A learned risk that decomposes: one-feature curves, named pair elements, an ensemble.

The model is a generalised additive model of each state's hazard in the spirit of GA2M /
InterpretML's Explainable Boosting Machine, written in the paper's terms. Every element is
a risk element of Eq. 3 with r_e = 1 - exp(-h_e) in [0, 1):

* a **curve** ``h_k(f_k)`` per feature (the paper's six, and ``stop``): a table of hazards at
  knots of the feature, linearly interpolated and constant beyond the outer knots;
* a **pair element** ``h_jk(f_j, f_k)`` per chosen pair (named ``"j:k"``, e.g.
  ``"distance:stop"``): a table on a coarser grid of both features, bilinearly
  interpolated, for what a product of curves cannot say (a state close to a wall is risky
  where the UAV stops and hovers, not where it passes).

A state's survival is exp(-sum_e h_e) = prod_e (1 - r_e), a path's risk Eq. 3.

**Purification.** A pair element must not carry what a curve can. For a hazard that must
stay >= 0 (so that every element is a probability, and a planner's costs non-negative),
what a curve of ``f_j`` can take from a pair is, at each knot of ``f_j``, the pair's minimum
over ``f_k``: :func:`purify` moves that into the curve of ``f_j``, then the minimum over
``f_j`` into the curve of ``f_k``, and repeats until nothing moves. The total hazard is the
same at every point of both features (the moved part is the piecewise-linear
interpolation of the minima, which never exceeds the pair, see :func:`purify`); afterwards
every row and every column of a pair's table touches zero on the states the data hold, so
no function of one feature can be taken out of it without making it negative somewhere.
This is the non-negative counterpart of the functional-ANOVA purification of Lengerich et
al. (2020), whose mean-centred parts would be signed hazards (not risk elements). The pair
``j:k`` is stored with ``j`` before ``k`` in :attr:`feature_names`.

**Ensemble.** The tables have a leading member axis (bootstrap fits over training paths,
:mod:`risk.decomposed_fit`). The model's prediction is the *mean model*: the mean of the
members' hazards at every knot (a model of the same form, purified again); every element
value and path risk also has an interval over the members (:meth:`DecomposedRisk.interval`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .elements import (JOINT_COLUMNS, JointFeatureElement, StopElement, TraverseFeatureElement, joint_width,
                       paper_elements)
from .features import EXTRA_FEATURES, FEATURE_NAMES, FREE_WIDTH, STOP, TETHER_BEND, FeatureContext, feature_rows

__all__ = ["PAIR_SEP", "pair_name", "split_pair", "make_knots", "interp_weights", "purify", "DecomposedRisk",
           "check_pairs", "KIND"]

KIND = "pairs"
"""The ``kind`` of this model in a model file (:mod:`risk.model_file`)."""
PAIR_SEP = ":"


def pair_name(a: str, b: str) -> str:
    """Element name of the pair of features ``a`` and ``b``: ``"a:b"``."""
    return f"{a}{PAIR_SEP}{b}"


def split_pair(name: str) -> tuple[str, str]:
    """``"a:b"`` -> ``("a", "b")``; ValueError naming a name that is not a pair."""
    parts = name.split(PAIR_SEP) if isinstance(name, str) else []
    if len(parts) != 2 or not all(parts):
        raise ValueError(f"{name!r} is not a pair element name ('feature:feature')")
    return parts[0], parts[1]


def check_pairs(pairs, feature_names: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """Pairs as ``(j, k)`` name tuples in the order of ``feature_names``; ValueError naming a
    pair of an unknown feature, of one feature twice, or given twice."""
    names = tuple(feature_names)
    out: list[tuple[str, str]] = []
    for p in pairs:
        a, b = split_pair(p) if isinstance(p, str) else tuple(p) if isinstance(p, (list, tuple)) else (None, None)
        if not (isinstance(a, str) and isinstance(b, str)):
            raise ValueError(f"pair {p!r} must be 'feature:feature' or two feature names")
        for n in (a, b):
            if n not in names:
                raise ValueError(f"pair {pair_name(a, b)!r} names unknown element {n!r}; elements: {names}")
        if a == b:
            raise ValueError(f"pair {pair_name(a, b)!r} repeats the element {a!r}")
        ab = (a, b) if names.index(a) < names.index(b) else (b, a)
        if ab in out:
            raise ValueError(f"pair {pair_name(*ab)!r} is given twice")
        out.append(ab)
    return tuple(out)


def make_knots(values: np.ndarray, max_knots: int) -> np.ndarray:
    """Knots of a feature from its training values: the distinct values when there are at
    most ``max_knots`` (a table exact at every value the lattice makes), else ``max_knots``
    quantiles (equal numbers of states between knots)."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)):
        raise ValueError("knots need finite training values")
    u = np.unique(np.round(v, 9))
    if len(u) <= max_knots:
        return u
    return np.unique(np.quantile(v, np.linspace(0.0, 1.0, max_knots)))


def interp_weights(x: np.ndarray, knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, w)`` of linear interpolation of values ``x`` on ``knots``: the value at x is
    ``(1 - w) * t[lo] + w * t[lo + 1]`` (``lo + 1`` clipped for one knot); x outside the knots
    is clamped (constant extrapolation)."""
    t = np.asarray(knots, dtype=float)
    xv = np.clip(np.asarray(x, dtype=float), t[0], t[-1])
    if len(t) == 1:
        return np.zeros(xv.shape, dtype=np.int64), np.zeros(xv.shape)
    lo = np.clip(np.searchsorted(t, xv, side="right") - 1, 0, len(t) - 2)
    w = (xv - t[lo]) / (t[lo + 1] - t[lo])
    return lo.astype(np.int64), np.clip(w, 0.0, 1.0)


def _lerp(table: np.ndarray, lo: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Interpolate (M, n) tables at (lo, w) -> (M, *lo.shape)."""
    hi = np.minimum(lo + 1, table.shape[-1] - 1)
    return table[:, lo] * (1.0 - w) + table[:, hi] * w


def _bilerp(table: np.ndarray, la, wa, lb, wb) -> np.ndarray:
    """Interpolate (M, na, nb) tables at the points (la, wa) x (lb, wb) -> (M, *la.shape)."""
    ha, hb = np.minimum(la + 1, table.shape[1] - 1), np.minimum(lb + 1, table.shape[2] - 1)
    return (table[:, la, lb] * (1 - wa) * (1 - wb) + table[:, ha, lb] * wa * (1 - wb)
            + table[:, la, hb] * (1 - wa) * wb + table[:, ha, hb] * wa * wb)


def purify(curve_a: np.ndarray, curve_b: np.ndarray, pair: np.ndarray, knots_a, knots_b, pk_a, pk_b,
           support: np.ndarray | None = None, sweeps: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move what curves can carry out of a pair table (see the module docstring).

    ``curve_a`` (M, na) and ``curve_b`` (M, nb) are hazards at the curve knots ``knots_a`` and
    ``knots_b``; ``pair`` (M, pa, pb) hazards at the pair knots ``pk_a`` x ``pk_b``, which must
    lie among the curve knots' range. ``support`` (pa, pb) bool marks the pair-grid cells the
    training states touch (default: all): the minima are taken over those only, so a corner
    no state reaches cannot stop a move. Returns the new ``(curve_a, curve_b, pair)``.

    Exactness: a row minimum m(a_i) at each pair knot a_i is at most the pair there for every
    b; the interpolations in a and in b are linear, so the interpolated m(a) is at most the
    interpolated pair at every (a, b). m is then added to the curve as its interpolation
    evaluated at the curve's knots, which must contain the pair knots (then the curve's own
    interpolation reproduces m exactly). The pair keeps ``pair - m >= 0`` (clipped at 0 off the
    support, where the minimum was not taken).
    """
    ca, cb, p = (np.array(v, dtype=float) for v in (curve_a, curve_b, pair))
    ka, kb, pa, pb = (np.asarray(v, dtype=float) for v in (knots_a, knots_b, pk_a, pk_b))
    if not (np.all(np.isin(np.round(pa, 9), np.round(ka, 9))) and np.all(np.isin(np.round(pb, 9), np.round(kb, 9)))):
        raise ValueError("purify: the pair knots must be among the curve knots")
    sup = np.ones(p.shape[1:], dtype=bool) if support is None else np.asarray(support, dtype=bool)
    if not sup.any():
        return ca, cb, p
    la, wa = interp_weights(ka, pa)
    lb, wb = interp_weights(kb, pb)
    big = np.inf
    for _ in range(sweeps):
        rows = np.where(sup[None], p, big).min(axis=2)  # (M, pa): min over b, per a-knot
        rows[~np.isfinite(rows)] = 0.0
        p = np.maximum(p - rows[:, :, None], 0.0)
        ca = ca + _lerp(rows, la, wa)
        cols = np.where(sup[None], p, big).min(axis=1)  # (M, pb)
        cols[~np.isfinite(cols)] = 0.0
        p = np.maximum(p - cols[:, None, :], 0.0)
        cb = cb + _lerp(cols, lb, wb)
        if rows.max(initial=0.0) < 1e-12 and cols.max(initial=0.0) < 1e-12:
            break
    return ca, cb, p


class KnotCurve:
    """One learned curve of the mean model as a callable ``x -> r``: the hazard is linear
    between ``knots`` and constant outside them, ``r = 1 - exp(-hazard)`` (clipped below 1).

    :meth:`lower_bound` gives the least ``r`` over ``[lo, inf)``, which a planner uses as an
    A* bound where it knows only a lower bound of the feature (a tether is at least as long
    as the straight line from the anchor).
    """

    def __init__(self, knots: np.ndarray, hazards: np.ndarray):
        self.knots = np.asarray(knots, dtype=float)
        self.hazards = np.asarray(hazards, dtype=float).reshape(-1)
        if self.knots.shape != self.hazards.shape or self.knots.ndim != 1 or len(self.knots) == 0:
            raise ValueError(f"a curve needs one hazard per knot, got {self.knots.shape} knots and "
                             f"{self.hazards.shape} hazards")
        # least hazard at or after each knot
        self._suffix_min = np.minimum.accumulate(self.hazards[::-1])[::-1]

    def _hazard(self, x: np.ndarray) -> np.ndarray:
        lo, w = interp_weights(x.reshape(-1), self.knots)
        return _lerp(self.hazards[None], lo, w)[0].reshape(x.shape)

    @staticmethod
    def _risk(h: np.ndarray):
        out = (-np.expm1(-h)).clip(0.0, 1.0 - 1e-9)
        return float(out) if out.ndim == 0 else out

    def __call__(self, x):
        return self._risk(self._hazard(np.asarray(x, dtype=float)))

    def lower_bound(self, lo):
        """Least r over ``x >= lo``, elementwise (the hazard is piecewise linear: its least
        value over ``[lo, inf)`` is at ``lo`` or at a knot after it)."""
        arr = np.asarray(lo, dtype=float)
        h = self._hazard(arr)
        i = np.searchsorted(self.knots, arr, side="right")  # knots strictly above lo: i..
        after = np.where(i < len(self.knots), self._suffix_min[np.minimum(i, len(self.knots) - 1)], np.inf)
        return self._risk(np.minimum(h, after))


class PairFunction:
    """One learned pair element of the mean model as a callable ``rows -> r``: the hazard is
    bilinear on the (knots_a x knots_b) ``table``, clamped outside it, read from columns
    ``cols`` of the feature rows. (It has no A* bound: purified, each of its rows and
    columns touches 0, so over an unknown tether its least value is 0 or nearly so.)
    """

    def __init__(self, knots_a, knots_b, table, cols: tuple[int, int]):
        self.knots_a, self.knots_b = np.asarray(knots_a, float), np.asarray(knots_b, float)
        self.table = np.asarray(table, float)
        if self.table.shape != (len(self.knots_a), len(self.knots_b)):
            raise ValueError(f"a pair table needs shape {(len(self.knots_a), len(self.knots_b))}, "
                             f"got {self.table.shape}")
        self.cols = (int(cols[0]), int(cols[1]))

    def _hazard(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        la, wa = interp_weights(a.reshape(-1), self.knots_a)
        lb, wb = interp_weights(b.reshape(-1), self.knots_b)
        return _bilerp(self.table[None], la, wa, lb, wb)[0].reshape(a.shape)

    def __call__(self, rows) -> np.ndarray:
        x = np.asarray(rows, dtype=float)
        return (-np.expm1(-self._hazard(x[:, self.cols[0]], x[:, self.cols[1]]))).clip(0.0, 1.0 - 1e-9)


@dataclass
class _Pair:
    a: int
    b: int
    knots_a: np.ndarray
    knots_b: np.ndarray
    table: np.ndarray  # (M, na, nb) hazards
    support: np.ndarray  # (na, nb) bool


class DecomposedRisk:
    """Curves and pair elements with an ensemble axis; see the module docstring.

    Parameters
    ----------
    feature_names : sequence of str
        The curve features, in order (the paper's six and extras such as ``stop``).
    knots : sequence of arrays
        Strictly increasing knots of each curve (feature units: m, rad, counts, flags).
    curves : sequence of arrays
        Hazards (M, n_k) >= 0 at the knots, one per feature, for M members.
    pairs : sequence of (str, str)
        The pair elements' features (each ``j`` before ``k`` in ``feature_names``).
    pair_knots : sequence of (array, array)
        Knots of each pair on its two axes, among the curve knots of the features.
    pair_tables : sequence of arrays
        Hazards (M, na, nb) >= 0.
    pair_support : sequence of bool arrays, optional
        (na, nb) cells of each pair grid that training states touch (default all).
    config : dict, optional
        What the model was fitted with (saved with it).
    dispersion : float, default 0
        Path-level over-dispersion phi in [0, 1) (:func:`risk.decomposed_fit.fit_dispersion`):
        how far paths of equal predicted risk scatter in their true failure rate, from what
        the features do not see. A path interval then spans a beta distribution of mean r
        and variance phi * r * (1 - r) around each member's r.
    """

    kind = KIND

    def __init__(self, feature_names, knots, curves, pairs=(), pair_knots=(), pair_tables=(), pair_support=None,
                 config=None, dispersion: float = 0.0):
        if not (isinstance(dispersion, (int, float)) and 0.0 <= float(dispersion) < 1.0):
            raise ValueError(f"dispersion must be a number in [0, 1), got {dispersion!r}")
        self.dispersion = float(dispersion)
        self.feature_names = tuple(feature_names)
        if not self.feature_names or len(set(self.feature_names)) != len(self.feature_names):
            raise ValueError(f"feature_names must be distinct and non-empty, got {self.feature_names}")
        unknown = [n for n in self.feature_names if n not in FEATURE_NAMES and n not in EXTRA_FEATURES]
        if unknown:
            raise ValueError(f"unknown features {unknown}; known: {FEATURE_NAMES + EXTRA_FEATURES}")
        if len(knots) != len(self.feature_names) or len(curves) != len(self.feature_names):
            raise ValueError("knots and curves need one entry per feature")
        self.knots = tuple(_check_knots(k, n) for k, n in zip(knots, self.feature_names))
        self.curves = tuple(np.asarray(c, dtype=float) for c in curves)
        m = self.curves[0].shape[0] if self.curves[0].ndim == 2 else 0
        if m < 1:
            raise ValueError("curves must be (members, knots) arrays with at least one member")
        for n, k, c in zip(self.feature_names, self.knots, self.curves):
            if c.shape != (m, len(k)):
                raise ValueError(f"curve {n!r} has shape {c.shape}, expected {(m, len(k))}")
            _check_hazard(c, f"curve {n!r}")
        names = check_pairs(pairs, self.feature_names)
        if len(pair_knots) != len(names) or len(pair_tables) != len(names):
            raise ValueError("pair_knots and pair_tables need one entry per pair")
        support = [None] * len(names) if pair_support is None else list(pair_support)
        if len(support) != len(names):
            raise ValueError("pair_support needs one entry per pair")
        self._pairs: list[_Pair] = []
        for (a, b), (ka, kb), tab, sup in zip(names, pair_knots, pair_tables, support):
            ka, kb = _check_knots(ka, a), _check_knots(kb, b)
            tab = np.asarray(tab, dtype=float)
            if tab.shape != (m, len(ka), len(kb)):
                raise ValueError(f"pair {pair_name(a, b)!r} has shape {tab.shape}, expected {(m, len(ka), len(kb))}")
            _check_hazard(tab, f"pair {pair_name(a, b)!r}")
            sup = np.ones(tab.shape[1:], dtype=bool) if sup is None else np.asarray(sup, dtype=bool)
            if sup.shape != tab.shape[1:]:
                raise ValueError(f"pair {pair_name(a, b)!r}: support has shape {sup.shape}, expected {tab.shape[1:]}")
            self._pairs.append(_Pair(self.feature_names.index(a), self.feature_names.index(b), ka, kb, tab, sup))
        self.config = dict(config or {})

    # -- description ------------------------------------------------------------------------
    @property
    def members(self) -> int:
        """Ensemble size M."""
        return int(self.curves[0].shape[0])

    @property
    def pairs(self) -> tuple[tuple[str, str], ...]:
        return tuple((self.feature_names[p.a], self.feature_names[p.b]) for p in self._pairs)

    @property
    def pair_names(self) -> tuple[str, ...]:
        return tuple(pair_name(a, b) for a, b in self.pairs)

    @property
    def element_names(self) -> tuple[str, ...]:
        """Output columns: the curves (``feature_names``), then the pairs (``"j:k"``)."""
        return self.feature_names + self.pair_names

    def element_features(self, name: str) -> tuple[str, ...]:
        """The features element ``name`` reads (one for a curve, two for a pair)."""
        if name in self.feature_names:
            return (name,)
        if name in self.pair_names:
            return split_pair(name)
        raise ValueError(f"model has no element {name!r}; elements: {self.element_names}")

    def pair_table(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(knots_a, knots_b, hazards (M, na, nb), support)`` of pair element ``name``."""
        if name not in self.pair_names:
            raise ValueError(f"model has no pair element {name!r}; pairs: {self.pair_names}")
        p = self._pairs[self.pair_names.index(name)]
        return p.knots_a, p.knots_b, p.table, p.support

    def __repr__(self) -> str:
        return (f"DecomposedRisk(features={list(self.feature_names)}, pairs={list(self.pair_names)}, "
                f"members={self.members})")

    # -- ensemble ---------------------------------------------------------------------------
    def member(self, i: int) -> DecomposedRisk:
        """Member ``i`` alone (a model with M = 1)."""
        if not 0 <= int(i) < self.members:
            raise ValueError(f"member {i} outside 0..{self.members - 1}")
        sl = slice(int(i), int(i) + 1)
        return self._with([c[sl] for c in self.curves], [p.table[sl] for p in self._pairs])

    def pessimistic(self, kappa: float) -> DecomposedRisk:
        """The upper model (M = 1) for pessimistic planning: at every knot of every curve and
        pair, the members' mean hazard plus ``kappa`` times their standard deviation
        (ddof 1), purified again. Each element's penalty is additive in log survival, so an
        exact planner stays exact for it; summed over elements it is at least kappa times
        the spread of the state's total hazard (the standard deviation of a sum is at most
        the sum of the standard deviations). ``kappa`` 0 is :meth:`mean`; a one-member
        model has no spread and is its own upper model."""
        k = check_kappa(kappa)
        if k == 0.0 or self.members == 1:
            return self.mean()

        def up(h: np.ndarray) -> np.ndarray:
            return h.mean(axis=0, keepdims=True) + k * h.std(axis=0, ddof=1, keepdims=True)

        return self._with([up(c) for c in self.curves], [up(p.table) for p in self._pairs]).purified()

    def mean(self) -> DecomposedRisk:
        """The mean model (M = 1): the members' mean hazard at every knot, purified again
        (computed once; the tables are not to be changed in place)."""
        if self.members == 1:
            return self
        if getattr(self, "_mean", None) is None:
            self._mean = self._mean_model()
        return self._mean

    def _mean_model(self) -> DecomposedRisk:
        return self._with([c.mean(0, keepdims=True) for c in self.curves],
                          [p.table.mean(0, keepdims=True) for p in self._pairs]).purified()

    def _with(self, curves, tables) -> DecomposedRisk:
        return DecomposedRisk(self.feature_names, self.knots, curves, self.pairs,
                              [(p.knots_a, p.knots_b) for p in self._pairs], tables,
                              [p.support for p in self._pairs], self.config, self.dispersion)

    def purified(self) -> DecomposedRisk:
        """This model with every pair purified into its two curves (:func:`purify`), in the
        order of the pairs; the total hazard of every state is unchanged."""
        curves = [c.copy() for c in self.curves]
        tables = []
        for p in self._pairs:
            ca, cb, t = purify(curves[p.a], curves[p.b], p.table, self.knots[p.a], self.knots[p.b], p.knots_a,
                               p.knots_b, p.support)
            curves[p.a], curves[p.b] = ca, cb
            tables.append(t)
        return self._with(curves, tables)

    # -- prediction -------------------------------------------------------------------------
    def member_hazards(self, rows: np.ndarray) -> np.ndarray:
        """Hazards h_e = -log(1 - r_e) of every member, shape (M, n, E), for (n, K) rows in the
        columns :attr:`feature_names`."""
        x = np.asarray(rows, dtype=float)
        if x.ndim != 2 or x.shape[1] != len(self.feature_names):
            raise ValueError(f"feature rows must have shape (n, {len(self.feature_names)}) "
                             f"(columns {list(self.feature_names)}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("feature rows hold NaN or inf")
        out = []
        for k, (t, c) in enumerate(zip(self.knots, self.curves)):
            lo, w = interp_weights(x[:, k], t)
            out.append(_lerp(c, lo, w))
        for p in self._pairs:
            la, wa = interp_weights(x[:, p.a], p.knots_a)
            lb, wb = interp_weights(x[:, p.b], p.knots_b)
            out.append(_bilerp(p.table, la, wa, lb, wb))
        return np.stack(out, axis=-1)

    def hazards(self, rows: np.ndarray) -> np.ndarray:
        """Hazards of the mean model, shape (n, E)."""
        return self.mean().member_hazards(rows)[0]

    def risk(self, rows: np.ndarray) -> np.ndarray:
        """(n, E) table of r_e = 1 - exp(-h_e) of the mean model (columns :attr:`element_names`)."""
        return -np.expm1(-self.hazards(rows))

    def path_risks(self, rows: np.ndarray) -> np.ndarray:
        """Eq. 3 risk of the path of (n, K) rows under each member, shape (M,)."""
        return -np.expm1(-self.member_hazards(rows).sum(axis=(1, 2)))

    def interval(self, rows: np.ndarray, level: float = 0.9, dispersion: bool = True) -> tuple[float, float, float]:
        """``(risk, low, high)`` of the path of ``rows``: the mean model's Eq. 3 risk and the
        central ``level`` interval of its true failure rate. Without dispersion (or with
        ``dispersion=False``) that is the spread of the members' risks (linear quantiles); with
        it, the quantiles of the members' beta distributions mixed (see :attr:`dispersion`)."""
        if not 0 < level < 1:
            raise ValueError(f"level must be in (0, 1), got {level}")
        r = self.path_risks(rows)
        q = (1 - level) / 2
        mid = float(-np.expm1(-self.hazards(rows).sum()))
        if not dispersion or self.dispersion <= 0:
            return mid, float(np.quantile(r, q)), float(np.quantile(r, 1 - q))
        from scipy.stats import beta

        c = 1.0 / self.dispersion - 1.0
        rr = np.clip(r, 1e-6, 1 - 1e-6)
        grid = np.linspace(0.0, 1.0, 4001)
        cdf = beta.cdf(grid[None, :], rr[:, None] * c, (1 - rr[:, None]) * c).mean(0)
        return mid, float(np.interp(q, cdf, grid)), float(np.interp(1 - q, cdf, grid))

    def curve(self, name: str):
        """Vectorised numpy callable feature -> r of curve ``name`` (mean model)."""
        if name not in self.feature_names:
            raise ValueError(f"model has no curve {name!r}; curves: {self.feature_names}")
        mean = self.mean()
        k = self.feature_names.index(name)
        return KnotCurve(mean.knots[k], mean.curves[k][0])

    def pair_columns(self, name: str) -> tuple[int, int]:
        """Columns of pair ``name`` in a joint element's rows (:data:`FEATURE_NAMES`, then
        ``stop`` at column 6 and ``tether_bend`` at column 7)."""
        cols = split_pair(name)
        missing = [n for n in cols if n not in JOINT_COLUMNS]
        if missing:
            raise ValueError(f"pair {name!r} reads {missing}, which no joint element's row holds "
                             f"(columns: {list(JOINT_COLUMNS)})")
        return tuple(JOINT_COLUMNS[n] for n in cols)

    def pair_fn(self, name: str, width: int):
        """``rows -> r`` of pair element ``name`` (mean model) for (n, width) rows in the
        columns of :data:`FEATURE_NAMES` (+ ``stop`` at column 6, ``tether_bend`` at 7):
        what a :class:`risk.JointFeatureElement` calls."""
        mean = self.mean()
        p = mean._pairs[mean.pair_names.index(name)]
        cols = self.pair_columns(name)
        if max(cols) >= width:
            raise ValueError(f"pair {name!r} needs column {max(cols)} of the feature rows, which have {width}")

        return PairFunction(p.knots_a, p.knots_b, p.table[0], cols)

    def rows(self, ctx: FeatureContext | None, path, features=None) -> np.ndarray:
        """(n+1, K) input rows of ``path`` in the columns :attr:`feature_names`."""
        return feature_rows(ctx, path, self.feature_names, features)

    def path_risk(self, batch) -> np.ndarray:
        """Eq. 3 risk of each trial's commanded path of a :class:`risk.learned.TrialBatch`
        (mean model), shape (N,)."""
        f = batch.features.numpy().astype(float)
        full = batch.full_mask.numpy()
        n, length, k = f.shape
        h = self.hazards(f.reshape(-1, k)).sum(-1).reshape(n, length)
        return -np.expm1(-(h * full).sum(1))

    def elements(self, ctx: FeatureContext, goal=None, kappa: float = 0.0) -> list:
        """Risk elements of the mean model (``kappa`` > 0: of :meth:`pessimistic`), accepted
        by every planner, in the order of :attr:`element_names`: the paper's elements with
        the learned curves, the stop element (needs ``goal``), the tether-bend element (a
        :class:`risk.TraverseFeatureElement`), and a :class:`risk.JointFeatureElement` per
        pair, named ``"j:k"``, reading only its two columns (rows of 8 columns, the stop
        flag and the bend last, when the model has a bend curve)."""
        if check_kappa(kappa) > 0.0 and self.members > 1:
            return self.pessimistic(kappa).elements(ctx, goal)
        names = self.feature_names
        if FREE_WIDTH in names:
            raise ValueError(f"model has a {FREE_WIDTH!r} curve, which has no planner element")
        if STOP in names and goal is None:
            raise ValueError(f"model has a {STOP!r} curve (the state where the UAV stops): "
                             "elements(ctx, goal=...) needs the task's goal cell")
        mean = self.mean()
        els: list = []
        for n in names:
            if n == STOP:
                els.append(StopElement(ctx, goal, mean.curve(n)))
            elif n == TETHER_BEND:
                els.append(TraverseFeatureElement(n, ctx, mean.curve(n)))
            else:
                els.extend(paper_elements(ctx, curves={n: mean.curve(n)}, names=(n,)))
        bend = TETHER_BEND in names
        width = joint_width(STOP in names, bend)
        for n in mean.pair_names:
            els.append(JointFeatureElement(ctx, mean.pair_fn(n, width), name=n, goal=goal if STOP in names else None,
                                           columns=mean.pair_columns(n), bend=bend))
        return els

    # -- persistence ------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the model file (:func:`risk.model_file.write_decomposed`)."""
        from .model_file import write_decomposed

        write_decomposed(self, path)

    @classmethod
    def load(cls, path, expect=None) -> DecomposedRisk:
        """Read a model file of this kind (:func:`risk.model_file.read_decomposed`)."""
        from .model_file import read_decomposed

        model = read_decomposed(path, cls)
        if expect:
            diff = {k: (model.config.get(k), v) for k, v in expect.items() if model.config.get(k) != v}
            if diff:
                lines = ", ".join(f"{k}: file has {a!r}, expected {b!r}" for k, (a, b) in diff.items())
                raise ValueError(f"model file {path} was trained with an incompatible config ({lines})")
        return model


def check_kappa(kappa) -> float:
    """``kappa`` as a float; ValueError unless it is finite and >= 0."""
    try:
        k = float(kappa)
    except (TypeError, ValueError):
        raise ValueError(f"kappa must be a number >= 0, got {kappa!r}") from None
    if not np.isfinite(k) or k < 0:
        raise ValueError(f"kappa must be finite and >= 0 (0 = the mean model), got {kappa!r}")
    return k


def _check_knots(k, name: str) -> np.ndarray:
    t = np.asarray(k, dtype=float)
    if t.ndim != 1 or len(t) < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"knots of {name!r} must be a non-empty, finite, strictly increasing list")
    return t


def _check_hazard(h: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(h)) or np.any(h < 0):
        raise ValueError(f"{what}: hazards must be finite and >= 0")
