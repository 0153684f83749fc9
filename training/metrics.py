"""Calibration and accuracy statistics for predicted path risk vs observed failures."""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

__all__ = ["wilson_interval", "brier", "ece", "ece_of_counts", "ece_null", "within_tolerance_null", "per_path", "ci_gap",
           "state_hazards"]


def wilson_interval(failures, n, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a binomial proportion ``failures / n``.

    Works on scalars or arrays; raises ValueError for n < 1 or failures outside 0..n.
    """
    k = np.asarray(failures, dtype=float)
    n = np.asarray(n, dtype=float)
    if np.any(n < 1) or np.any(k < 0) or np.any(k > n):
        raise ValueError("wilson_interval needs n >= 1 and 0 <= failures <= n")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    z = norm.ppf(0.5 + confidence / 2)
    p = k / n
    den = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / den
    # The interval holds p; at k = 0 or n rounding can leave a bound a hair past it (5.6e-17).
    return np.clip(np.minimum(centre - half, p), 0, 1), np.clip(np.maximum(centre + half, p), 0, 1)


def brier(pred, outcome) -> float:
    """Mean squared error of predicted failure probability vs the 0/1 outcome per trial."""
    p, y = np.asarray(pred, float), np.asarray(outcome, float)
    if p.shape != y.shape or p.size == 0:
        raise ValueError("brier needs two non-empty arrays of the same shape")
    return float(np.mean((p - y) ** 2))


def ece(pred, outcome, bins: int = 10) -> float:
    """Expected calibration error over equal-width bins of predicted risk, trials pooled:
    sum_b (n_b / N) |mean predicted_b - observed failure rate_b|."""
    p, y = np.asarray(pred, float), np.asarray(outcome, float)
    if p.shape != y.shape or p.size == 0:
        raise ValueError("ece needs two non-empty arrays of the same shape")
    idx = np.minimum((p * bins).astype(int), bins - 1)
    total = 0.0
    for b in range(bins):
        m = idx == b
        if m.any():
            total += m.sum() / len(p) * abs(p[m].mean() - y[m].mean())
    return float(total)


def ece_of_counts(failures, trials, predicted, bins: int = 10) -> np.ndarray:
    """:func:`ece` of paths flown ``trials[j]`` times with ``failures[..., j]`` failures, all
    trials of path j predicted ``predicted[j]``: the same number as ece() on the trials,
    for a batch of failure counts at once (leading axes)."""
    r, n = np.asarray(predicted, float), np.asarray(trials, float)
    idx = np.minimum((r * bins).astype(int), bins - 1)
    onehot = (idx[:, None] == np.arange(bins)[None]).astype(float)  # (paths, bins)
    gap = np.abs(np.asarray(failures, float) @ onehot - (n * r) @ onehot)  # per bin |failures - expected|
    return gap.sum(axis=-1) / n.sum()


def _calibrated_failures(who: str, predicted, trials, dispersion, draws: int, seed: int, per_path: bool = False):
    """``(r, n, phi, k)``: the design checked (``who`` starts every error) and ``draws`` draws
    of its failure counts under a model calibrated up to its over-dispersion: path j's true
    rate Beta with mean r_j and variance phi_j r_j (1 - r_j) (phi 0: r_j itself), its ``n_j``
    trials binomial (numpy, seeded). ``dispersion``: one phi, or with ``per_path`` one per path."""
    r = np.asarray(predicted, float)
    n = np.asarray(trials, dtype=np.int64)
    if r.ndim != 1 or r.shape != n.shape or r.size == 0:
        raise ValueError(f"{who} needs equal-length, non-empty predicted and trials")
    if np.any(~np.isfinite(r)) or np.any((r < 0) | (r > 1)):
        raise ValueError(f"{who}: predicted must be probabilities in [0, 1]")
    if np.any(n < 1):
        raise ValueError(f"{who}: every path needs trials >= 1")
    ok = np.ndim(dispersion) == 0 or (per_path and np.ndim(dispersion) == 1 and np.size(dispersion) == r.size)
    phi = np.broadcast_to(np.asarray(dispersion, dtype=float), r.shape) if ok else None
    if phi is None or not (np.all(np.isfinite(phi)) and np.all((phi >= 0) & (phi < 1))):
        form = "one phi in [0, 1), or one per path" if per_path else "one phi in [0, 1)"
        raise ValueError(f"{who}: dispersion must be {form}, got {dispersion!r}")
    if type(draws) is not int or draws < 1:
        raise ValueError(f"{who}: draws must be an int >= 1, got {draws!r}")
    rng = np.random.default_rng(seed)
    q = np.broadcast_to(r, (draws, r.size))
    d = phi > 0
    if d.any():
        c = 1.0 / phi[d] - 1.0
        a, b = np.maximum(r[d] * c, 1e-12), np.maximum((1 - r[d]) * c, 1e-12)
        beta = rng.beta(np.broadcast_to(a, (draws, a.size)), np.broadcast_to(b, (draws, b.size)))
        if d.all():
            q = beta
        else:
            q = q.copy()
            q[:, d] = beta
    return r, n, phi, rng.binomial(n, q)


def ece_null(predicted, trials, dispersion: float, observed: float | None = None, bins: int = 10,
             draws: int = 4000, seed: int = 0) -> dict:
    """The ECE that an exactly calibrated model would show on this design, by simulation.

    The design is the held-out set as it is: path ``j`` has the model's risk ``predicted[j]``
    and was flown ``trials[j]`` times. Under the model, path j's true failure rate is
    Beta with mean predicted[j] and variance ``dispersion`` * r (1 - r) (the model's own
    path-level over-dispersion phi, fitted on validation paths; 0 = binomial) and its failures
    are binomial; each of ``draws`` draws (numpy, seeded) is scored with :func:`ece`'s bins.
    Returns the mean, median, 5% and 95% points of that ECE and, given the ``observed`` ECE,
    ``p_value``: the share of draws at least as large (small: miscalibration beyond what
    the model's own over-dispersion and the finite design explain).

    With few paths the floor is high: a path's own deviation from the mean rate does not
    average out within a bin of a few paths."""
    r, n, _, k = _calibrated_failures("ece_null", predicted, trials, dispersion, draws, seed)
    e = ece_of_counts(k, n, r, bins)
    out = {"dispersion": float(dispersion), "draws": draws, "mean": float(e.mean()), "median": float(np.median(e)),
           "p05": float(np.percentile(e, 5)), "p95": float(np.percentile(e, 95))}
    if observed is not None:
        out["observed"] = float(observed)
        out["p_value"] = float((e >= observed).mean())
    return out


def within_tolerance_null(predicted, trials, dispersion, tolerance: float, observed: int | None = None,
                          draws: int = 20000, seed: int = 0) -> dict:
    """How many of these paths a model calibrated up to its own over-dispersion would get
    "right": predicted risk inside the observed Wilson 95% CI or within ``tolerance`` of it
    (:func:`ci_gap`), the planned-path criterion of evaluate.py, refine.py and transfer.py.

    Path ``j`` has the model's risk ``predicted[j]`` and ``trials[j]`` trials; under the model
    its true rate is Beta with mean predicted[j] and variance ``dispersion`` r (1 - r) (0:
    exactly predicted, binomial noise only; one phi, or one per path when the paths were
    predicted by different models), its failures binomial. Returns, over ``draws``
    simulated designs (numpy, seeded): the mean, median, 5% and 95% points of the count, the
    chance that every path is right (``p_all``) and each path's chance (``per_path``); given
    the ``observed`` count, ``p_value``: the share of draws with at most that many."""
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"within_tolerance_null: tolerance must be finite and >= 0, got {tolerance!r}")
    r, n, phi, k = _calibrated_failures("within_tolerance_null", predicted, trials, dispersion, draws, seed,
                                      per_path=True)
    lo, hi = wilson_interval(k, np.broadcast_to(n, k.shape))
    gap = np.where(r > hi, r - hi, np.where(r < lo, lo - r, 0.0))  # |ci_gap|, vectorised
    right = gap <= tolerance
    count = right.sum(axis=1)
    out = {"paths": int(r.size), "dispersion": phi.tolist() if np.ptp(phi) > 0 else float(phi[0]),
           "tolerance": float(tolerance), "draws": draws,
           "mean": float(count.mean()), "median": float(np.median(count)), "p05": float(np.percentile(count, 5)),
           "p95": float(np.percentile(count, 95)), "p_all": float((count == r.size).mean()),
           "per_path": right.mean(axis=0).tolist()}
    if observed is not None:
        out["observed"] = int(observed)
        out["p_value"] = float((count <= observed).mean())
    return out


def per_path(path_id, pred, outcome) -> dict[int, dict]:
    """Per path: trials, failures, predicted risk (mean over trials), Wilson 95% CI."""
    out = {}
    pid, p, y = np.asarray(path_id), np.asarray(pred, float), np.asarray(outcome, float)
    for q in np.unique(pid):
        m = pid == q
        n, k = int(m.sum()), int(y[m].sum())
        lo, hi = wilson_interval(k, n)
        out[int(q)] = {"trials": n, "failures": k, "observed": k / n, "predicted": float(p[m].mean()),
                       "ci_low": float(lo), "ci_high": float(hi)}
    return out


def ci_gap(pred: float, ci: tuple[float, float]) -> float:
    """How far ``pred`` lies outside the interval ``ci = (low, high)``: 0 inside, positive
    above (over-prediction), negative below (under-prediction)."""
    lo, hi = float(ci[0]), float(ci[1])
    if not lo <= hi:
        raise ValueError(f"ci must be (low, high) with low <= high, got {ci}")
    return float(pred - hi) if pred > hi else float(pred - lo) if pred < lo else 0.0


def state_hazards(failed_states, n_states: int, trials: int) -> dict[str, list]:
    """Observed per-state hazard of one path flown ``trials`` times: at state ``i``, the
    trials that failed there over the trials that reached it (``at_risk``), with its Wilson
    95% CI (None where no trial reached the state). ``failed_states`` holds the index of
    the failing state of each failed trial (0 = the hover at s_0). This is what a
    per-state predicted risk ``r_i`` (``risk.state_risk``) is to be compared with: where a
    path's predicted risk is wrong, it says at which states.

    Raises ValueError for an index outside ``0..n_states-1`` or more failures than trials."""
    if type(n_states) is not int or n_states < 1 or type(trials) is not int or trials < 1:
        raise ValueError(f"state_hazards needs n_states >= 1 and trials >= 1, got {n_states!r}, {trials!r}")
    f = np.asarray(list(failed_states), dtype=np.int64).reshape(-1)
    if f.size > trials:
        raise ValueError(f"state_hazards: {f.size} failures in {trials} trials")
    if f.size and (f.min() < 0 or f.max() >= n_states):
        raise ValueError(f"state_hazards: a failing state index outside 0..{n_states - 1}: {f.min()}..{f.max()}")
    failures = np.bincount(f, minlength=n_states)
    at_risk = trials - np.concatenate([[0], np.cumsum(failures)[:-1]])
    rate, lo, hi = [], [], []
    for k, n in zip(failures.tolist(), at_risk.tolist()):
        if n == 0:
            rate.append(None), lo.append(None), hi.append(None)
            continue
        a, b = wilson_interval(k, n)
        rate.append(k / n), lo.append(float(a)), hi.append(float(b))
    return {"at_risk": at_risk.tolist(), "failures": failures.tolist(), "rate": rate, "ci_low": lo, "ci_high": hi}
