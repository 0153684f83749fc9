"""Input checking and the shared set-up of every planner (private).

The checks every public planner shares live here, once: :func:`check_cell` (start, goal),
:func:`check_time_limit` and the :class:`Deadline` it turns into. A :class:`Problem`
holds the grid, the moves, the elements sorted by category and the padded flat layout
the compiled searches use: the grid is embedded in a 3D array with one occupied layer on
every side (a 2D grid gets a unit z axis), so a neighbour's flat index is
``index + offset[move]`` with no bounds test.
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Sequence

import numpy as np

from risk import OccupancyGrid, as_grid, check_element, neighbour_moves, path_risk, risk_table

from .errors import PlanningTimeout
from .plan import Plan

__all__ = ["Problem", "Deadline", "check_cell", "check_time_limit", "check_value", "DEFAULT_CONNECTIVITY"]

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


def check_cell(grid: OccupancyGrid, cell, name: str) -> tuple[int, ...]:
    """Return ``cell`` as a tuple of Python ints, or raise ValueError naming ``name`` and the value.

    The one cell check of every planner entry point (``start``, ``goal``).

    Parameters
    ----------
    grid : risk.OccupancyGrid
    cell : tuple, list or 1-D array of ``grid.ndim`` coordinates
        Each a Python ``int`` or numpy integer; ``bool`` / ``numpy.bool_`` (an int subclass
        that would silently mean 0 or 1), floats (even integral ones, and NaN / inf), strings
        and other objects are refused, before any numpy conversion (which would raise
        TypeError on a str or overflow on a huge int).
    name : str
        The argument's name for the message, e.g. ``"start"``.

    Returns
    -------
    tuple of int

    Raises
    ------
    ValueError
        Not a sequence of ``grid.ndim`` integers, outside the grid, or an occupied cell.
    """
    if isinstance(cell, (str, bytes)) or not isinstance(cell, (Sequence, np.ndarray)) or np.ndim(cell) != 1:
        raise ValueError(f"{name} must be a sequence of {grid.ndim} integer cell indices, got {cell!r}")
    coords = list(cell)
    if len(coords) != grid.ndim:
        raise ValueError(f"{name} {cell!r} must have {grid.ndim} coordinates, got {len(coords)}")
    for i, v in enumerate(coords):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise ValueError(
                f"{name} {cell!r}: coordinate {i} is {v!r} of type {type(v).__name__}; cell indices must be "
                f"integers (int or numpy integer; not bool, float or str)"
            )
    c = tuple(int(v) for v in coords)
    if not all(0 <= v < n for v, n in zip(c, grid.shape)):
        raise ValueError(f"{name} {c} is outside the grid of shape {grid.shape}")
    if grid.occupied[c]:
        raise ValueError(f"{name} {c} is an occupied (unviable) cell")
    return c


def check_time_limit(time_limit) -> float | None:
    """Return ``time_limit`` as a float (``None`` = no limit), or raise ValueError naming it.

    Raises
    ------
    ValueError
        Not None and not a real number > 0 (bool, NaN, 0, negative, str ...). ``math.inf``
        is accepted and means no limit.
    """
    if time_limit is None:
        return None
    if isinstance(time_limit, (bool, np.bool_)) or not isinstance(time_limit, numbers.Real) or not time_limit > 0:
        raise ValueError(f"time_limit must be None or a number of seconds > 0, got {time_limit!r}")
    return float(time_limit)


class Deadline:
    """The wall-clock budget of one ``plan()`` call, started when it is made.

    Python search loops call :meth:`check` once per expansion; the compiled loops take
    :attr:`at` (a ``time.perf_counter()`` value, ``inf`` without a limit) and report back
    when they passed it, upon which the caller raises :meth:`error`.

    Parameters
    ----------
    time_limit : float or None
        Already checked by :func:`check_time_limit`.
    """

    def __init__(self, time_limit: float | None):
        self.time_limit = time_limit
        self.t0 = time.perf_counter()
        self.at = math.inf if time_limit is None else self.t0 + time_limit

    def error(self, planner: str, expansions: int = 0) -> PlanningTimeout:
        """The :class:`planners.PlanningTimeout` to raise for ``planner``."""
        return PlanningTimeout(planner, self.time_limit, time.perf_counter() - self.t0, expansions)

    def check(self, planner: str, expansions: int = 0) -> None:
        """Raise :class:`planners.PlanningTimeout` once the limit has passed."""
        if time.perf_counter() > self.at:
            raise self.error(planner, expansions)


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
        """``start`` and ``goal`` through :func:`check_cell` (ValueError naming the bad one)."""
        return check_cell(self.grid, start, "start"), check_cell(self.grid, goal, "goal")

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
