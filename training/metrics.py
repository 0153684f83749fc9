"""Calibration and accuracy statistics for predicted path risk vs observed failures."""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

__all__ = ["wilson_interval", "brier", "ece", "per_path", "ci_gap"]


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
