"""Input checking and the shared set-up of every planner (private).

A :class:`Problem` holds the grid, the moves, the elements sorted by category and the
padded flat layout the compiled searches use: the grid is embedded in a 3D array with one
occupied layer on every side (a 2D grid gets a unit z axis), so a neighbour's flat index
is ``index + offset[move]`` with no bounds test.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from risk import OccupancyGrid, as_grid, check_element, neighbour_moves, path_risk, risk_table

from .plan import Plan

__all__ = ["Problem", "check_value", "DEFAULT_CONNECTIVITY"]

DEFAULT_CONNECTIVITY = {2: 8, 3: 26}


def check_value(value, element, history) -> float:
    """Return ``value`` as a float in [0, 1) or raise ValueError naming element and state."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (v >= 0.0 and v < 1.0):  # also catches NaN
        h = np.asarray(history)
        raise ValueError(
            f"risk element {element.name!r} returned {value!r} at state {tuple(int(x) for x in h[-1])} "
            f"(state index {len(h) - 1} of the history); risk values must lie in [0, 1)"
        )
    return v


def _is_fast_locale(e) -> bool:
    return e.category == "locale" and callable(getattr(e, "cell_risk", None))


def _is_fast_action(e) -> bool:
    return e.category == "action" and callable(getattr(e, "move_pair_risk", None))


def has_traverse_protocol(e) -> bool:
    """True when a traverse element offers ``initial/advance/value/key`` (incremental form)."""
    return e.category == "traverse" and all(
        callable(getattr(e, a, None)) for a in ("initial", "advance", "value", "key")
    )


class Problem:
    """Checked inputs shared by all planners.

    Parameters
    ----------
    grid : risk.OccupancyGrid or bool array (True = occupied, unit resolution)
    elements : sequence of risk elements (may be empty only for ``ShortestPathPlanner``)
    connectivity : int, optional
        4 or 8 (2D), 6, 18 or 26 (3D); default 8 / 26.
    """

    def __init__(self, grid, elements: Sequence, connectivity: int | None = None, allow_empty: bool = False):
        self.grid: OccupancyGrid = as_grid(grid)
        nd = self.grid.ndim
        self.connectivity = DEFAULT_CONNECTIVITY.get(nd) if connectivity is None else connectivity
        self.moves = neighbour_moves(nd, self.connectivity)  # ValueError on a bad connectivity
        self.C = len(self.moves)
        self.elements = list(elements)
        if not self.elements and not allow_empty:
            raise ValueError("at least one risk element is needed")
        for e in self.elements:
            check_element(e)
            ctx = getattr(e, "ctx", None)
            g = getattr(ctx, "grid", None)
            if isinstance(g, OccupancyGrid) and g is not self.grid:
                if g.shape != self.grid.shape or not np.array_equal(g.occupied, self.grid.occupied):
                    raise ValueError(
                        f"risk element {e.name!r} was built on a different grid (shape {g.shape}) "
                        f"than the planner's (shape {self.grid.shape})"
                    )
        self.names = tuple(e.name for e in self.elements)
        self.locale = [e for e in self.elements if e.category == "locale"]
        self.action = [e for e in self.elements if e.category == "action"]
        self.traverse = [e for e in self.elements if e.category == "traverse"]
        self._layout()

    # -- layout ------------------------------------------------------------------------
    def _layout(self) -> None:
        occ = self.grid.occupied
        occ3 = occ if occ.ndim == 3 else occ[:, :, None]
        pad = np.ones(tuple(s + 2 for s in occ3.shape), dtype=bool)
        pad[1:-1, 1:-1, 1:-1] = occ3
        self.pad_shape = pad.shape
        self.free_pad = np.ascontiguousarray(~pad).ravel()
        m3 = self.moves if self.moves.shape[1] == 3 else np.column_stack([self.moves, np.zeros(self.C, np.int64)])
        s0, s1 = pad.shape[1] * pad.shape[2], pad.shape[2]
        self.offsets = (m3[:, 0] * s0 + m3[:, 1] * s1 + m3[:, 2]).astype(np.int64)
        self.n_pad = pad.size

    def flat(self, cell) -> int:
        c = list(cell) + [0] * (3 - len(cell))
        return int(np.ravel_multi_index(tuple(v + 1 for v in c), self.pad_shape))

    def unflat(self, idx) -> np.ndarray:
        """(n, ndim) cells of padded flat indices."""
        c = np.stack(np.unravel_index(np.asarray(idx, dtype=np.int64), self.pad_shape), axis=-1) - 1
        return c[..., : self.grid.ndim].astype(np.int64)

    def to_pad(self, arr: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """Per-cell array (grid shape) -> padded flat float array."""
        a = arr if arr.ndim == 3 else arr[:, :, None]
        out = np.full(self.pad_shape, fill, dtype=np.float64)
        out[1:-1, 1:-1, 1:-1] = a
        return out.ravel()

    # -- inputs ------------------------------------------------------------------------
    def endpoints(self, start, goal) -> tuple[tuple[int, ...], tuple[int, ...]]:
        return self.grid.check_cell(start, "start"), self.grid.check_cell(goal, "goal")

    @property
    def fast_locale(self) -> list:
        return [e for e in self.locale if _is_fast_locale(e)]

    @property
    def fast_action(self) -> list:
        return [e for e in self.action if _is_fast_action(e)]

    @property
    def all_fast(self) -> bool:
        """True when every element is a built-in locale/action element (numba fast path)."""
        return not self.traverse and len(self.fast_locale) == len(self.locale) and len(self.fast_action) == len(self.action)

    def locale_cost(self, elements: Sequence) -> np.ndarray:
        """Padded flat ``sum_k -log(1 - r_k)`` of the locale elements' ``cell_risk()``."""
        total = np.zeros(self.grid.shape)
        free = self.grid.viable
        for e in elements:
            r = np.asarray(e.cell_risk(), dtype=float)
            if r.shape != self.grid.shape:
                raise ValueError(f"risk element {e.name!r}: cell_risk() has shape {r.shape}, grid {self.grid.shape}")
            bad = free & ~((r >= 0.0) & (r < 1.0))
            if bad.any():
                cell = tuple(int(v) for v in np.argwhere(bad)[0])
                raise ValueError(
                    f"risk element {e.name!r} returned {r[cell]!r} at state {cell}; risk values must lie in [0, 1)"
                )
            total += np.where(free, -np.log1p(-np.where(free, r, 0.0)), 0.0)
        return self.to_pad(total)

    def action_cost(self, elements: Sequence) -> np.ndarray:
        """(C+1, C) ``sum_k -log(1 - r_k)`` of the action elements' ``move_pair_risk``."""
        total = np.zeros((self.C + 1, self.C))
        for e in elements:
            r = np.asarray(e.move_pair_risk(self.moves), dtype=float)
            if r.shape != total.shape:
                raise ValueError(f"risk element {e.name!r}: move_pair_risk() has shape {r.shape}, want {total.shape}")
            bad = ~((r >= 0.0) & (r < 1.0))
            if bad.any():
                p, j = (int(v) for v in np.argwhere(bad)[0])
                prev = "none" if p == self.C else tuple(self.moves[p].tolist())
                raise ValueError(
                    f"risk element {e.name!r} returned {r[p, j]!r} for previous move {prev} and move "
                    f"{tuple(self.moves[j].tolist())}; risk values must lie in [0, 1)"
                )
            total += -np.log1p(-r)
        return total

    def start_cost(self, start) -> float:
        """``sum_k -log(1 - r_k(s_0))``: the same for every path, added once."""
        h = np.asarray([start], dtype=np.int64)
        total = 0.0
        for e in self.elements:
            total += -math.log1p(-check_value(e(h), e, h))
        return total

    # -- output ------------------------------------------------------------------------
    def finish(self, path, *, t0: float, cost: float, expansions: int, labels: int, optimal: bool,
               planner: str, note: str = "", elements: Sequence | None = None) -> Plan:
        """Evaluate ``path`` with ``risk.risk_table`` (the reference evaluator) into a Plan."""
        p = np.asarray(path, dtype=np.int64).reshape(-1, self.grid.ndim)
        els = self.elements if elements is None else list(elements)
        if els:
            table = risk_table(p, els)
            names = tuple(e.name for e in els)
            risk = path_risk(table)
        else:
            table = np.zeros((len(p), 0))
            names = ()
            risk = 0.0
        return Plan(path=p, risk=float(risk), table=table, element_names=names, expansions=int(expansions),
                    seconds=time.perf_counter() - t0, cost=float(cost), optimal=bool(optimal),
                    labels=int(labels), planner=planner, note=note)
