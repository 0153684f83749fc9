"""Per-state risk tables of a path and a printable report like the paper's Table I."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .core import check_table, path_risk, state_risk
from .elements import FeatureElement, JointFeatureElement, check_element, check_history
from .features import path_features, tether_bend_column

__all__ = ["risk_table", "RiskReport", "risk_report"]


def risk_table(path, elements: Sequence) -> np.ndarray:
    """(n+1, K) table of r_k(s_0..s_i) for every state i of ``path`` and element k.

    Built-in feature elements (and :class:`~risk.elements.JointFeatureElement`, which
    reads the whole feature row) sharing one :class:`~risk.features.FeatureContext` get
    their features from a single :func:`~risk.features.path_features` pass (the features
    of state i depend on s_0..s_i only, so this is what calling the element on each prefix
    gives); any other element is called on each prefix ``path[:i+1]``.

    Raises
    ------
    ValueError
        On a malformed path or element, or a value outside [0, 1) (names state + element).
    """
    p = check_history(path)
    if not elements:
        raise ValueError("at least one risk element is needed")
    for e in elements:
        check_element(e)
    table = np.empty((len(p), len(elements)))
    feats: dict[int, np.ndarray] = {}

    def features(ctx) -> np.ndarray:
        if id(ctx) not in feats:
            feats[id(ctx)] = path_features(ctx, p)
        return feats[id(ctx)]

    bends: dict[int, np.ndarray] = {}

    def bend(ctx) -> np.ndarray:
        if id(ctx) not in bends:
            bends[id(ctx)] = tether_bend_column(ctx, p)
        return bends[id(ctx)]

    for k, e in enumerate(elements):
        if isinstance(e, FeatureElement):  # one of the six, or (column None) the tether's bend
            table[:, k] = e.from_features(features(e.ctx)[:, e.column] if e.column is not None else bend(e.ctx))
        elif type(e) is JointFeatureElement:  # exactly: a subclass may change what a state's value is
            rows = features(e.ctx)
            if e.goal is not None or e.bend:  # the stop flag (and the bend), as the element's own row adds them
                stop = np.all(p == np.asarray(e.goal), axis=1).astype(float) if e.goal is not None else np.zeros(len(p))
                rows = np.column_stack([rows, stop, bend(e.ctx)] if e.bend else [rows, stop])
            table[:, k] = e.state_risk(rows)
        else:
            for i in range(len(p)):
                v = e(p[: i + 1])
                try:
                    table[i, k] = float(v)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"risk element {e.name!r} returned {v!r} at state {i}, not a number"
                    ) from None
    return check_table(table, [e.name for e in elements])


@dataclass(frozen=True)
class RiskReport:
    """A per-state risk report: ``table`` (n+1, K), ``state`` (n+1,), ``path_risk``."""

    table: np.ndarray
    element_names: tuple[str, ...]

    @classmethod
    def from_table(cls, table, element_names: Sequence[str]) -> RiskReport:
        t = check_table(table, list(element_names))
        if t.shape[1] != len(element_names):
            raise ValueError(f"{len(element_names)} names for a table of {t.shape[1]} columns")
        return cls(t, tuple(element_names))

    @property
    def state(self) -> np.ndarray:
        """State risk 1 - prod_k (1 - r_k) per state (the "State" column)."""
        return state_risk(self.table)

    @property
    def path_risk(self) -> float:
        return path_risk(self.table)

    @property
    def shares(self) -> dict[str, float]:
        """Share of the path's -log survival carried by each element: sum_i -log(1 - r_k(i))
        over the states, divided by the total (all 0 for a path of zero risk)."""
        h = -np.log1p(-np.clip(self.table, 0.0, 1.0 - 1e-12)).sum(0)
        s = h.sum()
        return {n: float(v / s) if s > 0 else 0.0 for n, v in zip(self.element_names, h)}

    def as_array(self) -> np.ndarray:
        """(n+1, K+1) array: the element columns followed by the State column."""
        return np.column_stack([self.table, self.state])

    def to_text(self, decimals: int = 2) -> str:
        heads = ["Index", *self.element_names, "State"]
        rows = [[str(i), *(f"{v:.{decimals}f}" for v in row)] for i, row in enumerate(self.as_array())]
        widths = [max(len(h), *(len(r[j]) for r in rows)) for j, h in enumerate(heads)]
        fmt = "  ".join(f"{{:>{w}}}" for w in widths)
        lines = [fmt.format(*heads), fmt.format(*("-" * w for w in widths))]
        lines += [fmt.format(*r) for r in rows]
        lines.append(f"path risk (Eq. 3) = {self.path_risk:.3f}")
        lines.append("share of -log survival: " + ", ".join(f"{k} {v:.2f}" for k, v in self.shares.items()))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_text()


def risk_report(path, elements: Sequence) -> RiskReport:
    """Evaluate ``elements`` along ``path`` and return the per-state report."""
    return RiskReport(risk_table(path, elements), tuple(e.name for e in elements))
