"""Risk curves: monotone maps from a physical feature to a risk value r_k in [0, 1).

The default curves are hand-set ("determined empirically", paper Sec. V.B); their
parameters live in ``configs/risk_curves.yaml`` and in :data:`DEFAULT_CURVES` (the
embedded default, which the YAML file overrides). A later stage learns r_k from data.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from .yamlio import read, short_repr

__all__ = ["LogisticCurve", "DEFAULT_CURVES", "load_curves"]


@dataclass(frozen=True)
class LogisticCurve:
    """``r(x) = r_min + (r_max - r_min) * sigmoid((x - midpoint) / width)``.

    Monotone: increasing in x when ``width > 0``, decreasing when ``width < 0``.
    Values lie in [r_min, r_max) with ``0 <= r_min < r_max < 1``.

    Parameters
    ----------
    r_min : float
        Risk far on the safe side of the feature.
    r_max : float
        Risk far on the dangerous side (supremum, never reached).
    midpoint : float
        Feature value [feature unit] where the risk is halfway.
    width : float
        Feature scale [feature unit] of the transition; its sign sets the direction.
    """

    r_min: float
    r_max: float
    midpoint: float
    width: float

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f"curve parameter {f.name!r} must be a finite number, got {short_repr(v)}")
        if not (0.0 <= self.r_min < self.r_max < 1.0):
            raise ValueError(
                f"curve needs 0 <= r_min < r_max < 1, got r_min={self.r_min}, r_max={self.r_max}"
            )
        if self.width == 0:
            raise ValueError("curve parameter 'width' must be non-zero (its sign sets the direction)")

    def __call__(self, x):
        """Risk at feature value(s) ``x`` (scalar or array)."""
        z = (np.asarray(x, dtype=float) - self.midpoint) / self.width
        out = self.r_min + (self.r_max - self.r_min) * (0.5 * (1.0 + np.tanh(0.5 * z)))
        return float(out) if np.ndim(out) == 0 else out


# Hand-set defaults, chosen so that a path through a 1 m-resolution staircase gives
# per-element risks of the order of the paper's Table I (0.01-0.06).
DEFAULT_CURVES: dict[str, LogisticCurve] = {
    "distance": LogisticCurve(r_min=0.005, r_max=0.30, midpoint=0.6, width=-0.15),
    "visibility": LogisticCurve(r_min=0.005, r_max=0.25, midpoint=0.35, width=-0.08),
    "action_length": LogisticCurve(r_min=0.0, r_max=0.12, midpoint=1.2, width=0.35),
    "turn": LogisticCurve(r_min=0.0, r_max=0.15, midpoint=1.2, width=0.25),
    "tether_length": LogisticCurve(r_min=0.005, r_max=0.10, midpoint=15.0, width=4.0),
    "tether_contacts": LogisticCurve(r_min=0.0, r_max=0.40, midpoint=1.0, width=0.25),
}


def load_curves(path: str | Path | None = None) -> dict[str, LogisticCurve]:
    """Default curves, overridden by the YAML file at ``path`` (mapping name -> params).

    Raises
    ------
    ValueError
        On an unknown element name or a bad parameter (the message names the key), or a file
        that is missing or not valid YAML (:func:`risk.yamlio.read`: one line with the line and
        column; anchors, aliases and duplicate keys are refused).
    """
    curves = dict(DEFAULT_CURVES)
    if path is None:
        return curves
    p = Path(path)
    data = read(p, "risk curve file") or {}  # strict YAML: no aliases, no duplicate keys
    if not isinstance(data, dict):
        raise ValueError(f"{p}: expected a mapping of element name -> curve parameters")
    for name, params in data.items():
        if name not in curves:
            raise ValueError(f"{p}: unknown risk element {short_repr(name)}; known: {sorted(curves)}")
        if not isinstance(params, dict):
            raise ValueError(f"{p}: {name}: expected a mapping of curve parameters")
        base = asdict(curves[name])
        unknown = set(params) - set(base)
        if unknown:
            raise ValueError(f"{p}: {name}: unknown curve parameter(s) {short_repr(sorted(unknown, key=str))}")
        base.update(params)
        try:
            curves[name] = LogisticCurve(**base)
        except ValueError as e:
            raise ValueError(f"{p}: {name}: {e}") from None
    return curves
