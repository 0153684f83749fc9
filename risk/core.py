"""Path risk from per-state risk values (paper Eq. 1-3).

A *risk table* has one row per state s_0..s_n and one column per risk element k; entry
``table[i, k] = r_k(s_0..s_i)``, the probability that element k causes a failure at
state i given that s_0..s_{i-1} were finished.

All products of ``(1 - r)`` are computed as sums of ``log1p(-r)`` so that long paths of
tiny risks keep their precision.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["check_table", "state_risk", "path_risk", "additive_risk", "log_survival"]


def check_table(table, element_names: Sequence[str] | None = None) -> np.ndarray:
    """Return ``table`` as a float (n_states, K) array or raise ValueError.

    Every entry must be a number in [0, 1): r = 1 would mean certain failure and makes
    ``-log(1 - r)`` infinite. The error names the state and the element.
    """
    t = np.asarray(table, dtype=float)
    if t.ndim == 1:
        t = t[:, None]
    if t.ndim != 2 or t.shape[0] < 1 or t.shape[1] < 1:
        raise ValueError(f"risk table must have shape (n_states, K) with both >= 1, got {np.shape(table)}")
    bad = ~(np.isfinite(t) & (t >= 0.0) & (t < 1.0))
    if bad.any():
        i, k = (int(v) for v in np.argwhere(bad)[0])
        name = element_names[k] if element_names is not None and k < len(element_names) else f"column {k}"
        raise ValueError(
            f"risk value {t[i, k]!r} of element {name!r} at state {i} is not in [0, 1)"
        )
    return t


def log_survival(table) -> np.ndarray:
    """Per-state log survival, ``sum_k log(1 - r_k)``, shape (n_states,)."""
    return np.log1p(-check_table(table)).sum(axis=1)


def state_risk(table) -> np.ndarray:
    """State risk ``1 - prod_k (1 - r_k(s_0..s_i))`` of each state (inner product of Eq. 3).

    Parameters
    ----------
    table : array-like, shape (n_states, K)

    Returns
    -------
    (n_states,) float array
    """
    return -np.expm1(log_survival(table))


def path_risk(table) -> float:
    """Path risk, Eq. 3: ``1 - prod_i prod_k (1 - r_k(s_0..s_i))``.

    Examples
    --------
    >>> round(path_risk([[0.1, 0.0], [0.2, 0.0]]), 3)
    0.28
    """
    return float(-np.expm1(log_survival(table).sum()))


def additive_risk(table) -> float:
    """The conventional additive risk (Sec. IV.A): ``sum_i sum_k r_k``.

    This is what the paper argues against; it is not a probability and may exceed 1.
    """
    return float(check_table(table).sum())
