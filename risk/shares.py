"""Shares of a model's risk per element: which element carries how much of -log survival.

For a set of states (the rows of paths), element e's share is
``sum_states h_e / sum_states sum_e' h_e'`` with ``h_e = -log(1 - r_e)``: the part of the
paths' total -log survival (Eq. 3 in log space) that element e carries. The one-feature
share is the sum over the curves (the paper's elements and ``stop``); the rest is carried by
pair elements or, for the black-box model, its joint head.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["element_shares", "one_feature_share", "elements_of_feature", "element_features"]


def element_features(model, name: str) -> tuple[str, ...]:
    """The features element ``name`` of ``model`` reads: its own for a curve, two for a pair,
    all of them for a joint (black-box) head. ValueError naming an unknown element."""
    if name not in model.element_names:
        raise ValueError(f"model has no element {name!r}; elements: {list(model.element_names)}")
    if hasattr(model, "element_features"):
        return model.element_features(name)
    return (name,) if name in model.feature_names else tuple(model.feature_names)


def elements_of_feature(model, feature: str) -> list[str]:
    """Elements of ``model`` that read ``feature`` (its curve, and every pair or joint head
    with it). ValueError naming a feature the model has no curve of."""
    if feature not in model.feature_names:
        raise ValueError(f"model has no element of feature {feature!r}; features: {list(model.feature_names)}")
    return [e for e in model.element_names if feature in element_features(model, e)]


def element_shares(model, rows: Sequence[np.ndarray] | np.ndarray, weights: Sequence[float] | None = None
                   ) -> dict[str, float]:
    """Share of the total -log survival of the states ``rows`` per element of ``model``
    (a dict over :attr:`element_names`, summing to 1; all 0 when the model puts no risk
    anywhere). ``rows``: one (n, K) array of feature rows, or a list of them (one per path),
    in the model's columns."""
    arrs = [rows] if isinstance(rows, np.ndarray) else list(rows)
    if not arrs:
        raise ValueError("element_shares needs at least one path's rows")
    total = np.zeros(len(model.element_names))
    for r in arrs:
        tab = np.asarray(model.risk(np.asarray(r, dtype=float)), dtype=float)
        total += -np.log1p(-np.clip(tab, 0.0, 1.0 - 1e-12)).sum(0)
    s = total.sum()
    return {n: float(v / s) if s > 0 else 0.0 for n, v in zip(model.element_names, total)}


def one_feature_share(model, shares: dict[str, float]) -> float:
    """Sum of the shares of the model's one-feature elements (its curves)."""
    missing = [n for n in model.feature_names if n not in shares]
    if missing:
        raise ValueError(f"shares lack the elements {missing} of this model")
    return float(sum(shares[n] for n in model.feature_names))
