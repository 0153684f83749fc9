"""Taut-tether model for the traverse-dependent elements (tether length, contacts).

The tether runs from a fixed anchor (the ground robot) to the UAV and is assumed taut:
a polyline ``anchor -> c_1 -> ... -> c_m -> p`` whose bends ``c_j`` are contact points
where it wraps around obstacles. The model is updated one state at a time by
line-of-sight tests on the occupancy grid:

* wrap: when the straight segment from the last fixed point (last contact, or the
  anchor) to the new position is blocked, the tether catches on an obstacle. The sweep
  from the previous position to the new one is bisected for the last position ``x`` that
  still sees the fixed point; the first occupied cell on the line ``fixed -> x`` (just
  past ``x``) is the obstacle caught, and of its corners the one nearest that line is the
  contact (pushed 0.02 cell out of the obstacle so that lines of sight from it are
  free). Contacts are obstacle corners, a discrete set, so different histories that wrap
  the same corner produce the same contact sequence (what the exact planner merges on).
  Wrapping repeats while the last contact cannot see the new position (a flat face in
  2D wraps at both corners). In 3D the contact is snapped from the edge to its nearer
  corner, an approximation of at most half a cell.
* unwrap: the last contact ``c`` (after fixed point ``a``) is released when the tether
  can straighten to ``a -> p`` without crossing an obstacle: the filled triangle
  (a, c, p) is free. A bare "segment a -> p is clear" test would wrongly release a
  tether wound around a pillar once the UAV passes the pillar's far side.

Coordinates are continuous cell coordinates (see :mod:`risk.grid`); lengths returned in
metres use the grid resolution. The state object is small and immutable, so a planner
extends it by one step without re-walking the history.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

from .grid import OccupancyGrid

__all__ = ["TetherState", "TautTether"]


@dataclass(frozen=True)
class TetherState:
    """Contacts (cell centres, in order from the anchor) and the current position (cell)."""

    contacts: tuple[tuple[float, ...], ...]
    position: tuple[int, ...]
    fixed_length: float  # anchor -> ... -> last contact, in cells

    @property
    def n_contacts(self) -> int:
        return len(self.contacts)


class TautTether:
    """Incremental taut tether on an occupancy grid.

    Parameters
    ----------
    grid : OccupancyGrid
    anchor : sequence of float
        Anchor point in cell coordinates (the ground robot's tether spool).
    max_contacts : int
        Safety cap on the number of wraps; a history needing more raises ValueError.
    step : float
        Line-of-sight sampling step [cells].

    Examples
    --------
    >>> import numpy as np
    >>> from risk.grid import OccupancyGrid
    >>> t = TautTether(OccupancyGrid(np.zeros((5, 5), bool)), anchor=(0, 0))
    >>> s = t.step(t.start((0, 0)), (3, 4))
    >>> t.length_m(s), s.n_contacts
    (5.0, 0)
    """

    def __init__(self, grid: OccupancyGrid, anchor, max_contacts: int = 64, step: float = 0.25):
        self.grid = grid
        a = np.asarray(anchor, dtype=float)
        if a.shape != (grid.ndim,) or not np.all(np.isfinite(a)):
            raise ValueError(f"tether anchor must be {grid.ndim} finite cell coordinates, got {anchor!r}")
        self.anchor = tuple(float(v) for v in a)
        self.max_contacts = int(max_contacts)
        self.step_size = float(step)
        self._cache: dict[tuple, TetherState] = {}

    # -- geometry helpers -------------------------------------------------------------------
    def _free(self, a, b) -> bool:
        return self.grid.segment_free(a, b, self.step_size)

    def _point(self, contacts, j: int):
        """j-th fixed point: 0 = anchor, j >= 1 = contacts[j-1]."""
        return self.anchor if j == 0 else contacts[j - 1]

    @staticmethod
    def _dist(a, b) -> float:
        return float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float)))

    def _find_contact(self, fixed, prev, new) -> tuple[float, ...] | None:
        """Obstacle corner where the tether from ``fixed`` catches between ``prev`` and ``new``."""
        f, p, q = (np.asarray(v, float) for v in (fixed, prev, new))
        lo, hi = 0.0, 1.0  # LOS(fixed, p + t (q - p)) holds at lo (assumed) and fails at hi
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            if self._free(f, p + mid * (q - p)):
                lo = mid
            else:
                hi = mid
        x_lo, x_hi = p + lo * (q - p), p + hi * (q - p)
        d = x_hi - f
        n = max(2, int(np.ceil(np.linalg.norm(d) / (0.25 * self.step_size))) + 1)
        idx = np.floor(f + np.linspace(0.0, 1.0, n)[:, None] * d + 0.5).astype(np.int64)
        hit = np.flatnonzero(~self.grid.viable_mask(idx))  # samples in order: the first blocked one
        if len(hit) == 0 or not self.grid.in_bounds(idx[hit[0]]):
            return None
        blocked = idx[hit[0]]
        corners = blocked + np.asarray(list(product((-0.5, 0.5), repeat=self.grid.ndim)))
        seg = x_lo - f
        tt = np.clip(((corners - f) @ seg) / max(float(seg @ seg), 1e-12), 0.0, 1.0)
        dist = np.linalg.norm(f + tt[:, None] * seg - corners, axis=1)
        corner = corners[int(np.argmin(dist))]
        return self._nudge(corner)

    def _nudge(self, corner: np.ndarray) -> tuple[float, ...]:
        """Push an obstacle corner out of the obstacle, away from its occupied cells."""
        cells = (corner + np.asarray(list(product((-0.5, 0.5), repeat=self.grid.ndim)))).astype(np.int64)
        occ = cells[~self.grid.viable_mask(cells)]
        away = corner - np.mean(occ, axis=0) if len(occ) else np.zeros_like(corner)
        norm = np.linalg.norm(away)
        if norm > 0:
            corner = corner + 0.02 * away / norm
        return tuple(float(v) for v in np.round(corner, 6))

    # -- public API ---------------------------------------------------------------------------
    def start(self, cell) -> TetherState:
        """Tether state with the UAV at ``cell`` and no history (straight from the anchor).

        If the anchor cannot see ``cell`` the tether is routed by wrapping along the
        straight line, as if the UAV had flown there from the anchor.
        """
        c = tuple(int(v) for v in cell)
        if self._free(self.anchor, c):
            return TetherState((), c, 0.0)
        at_anchor = TetherState((), tuple(int(round(v)) for v in self.anchor), 0.0)
        return self.step(at_anchor, c)

    def step(self, state: TetherState, cell) -> TetherState:
        """Extend the tether by one move of the UAV to ``cell`` (memoised)."""
        c = tuple(int(v) for v in cell)
        key = (state.contacts, state.position, c)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        contacts = list(state.contacts)
        fixed_len = state.fixed_length
        # Unwrap: release contacts the tether no longer touches.
        while contacts and self.grid.triangle_free(
            self._point(contacts, len(contacts) - 1), contacts[-1], c, self.step_size
        ):
            last = contacts.pop()
            fixed_len -= self._dist(self._point(contacts, len(contacts)), last)
        # Wrap: catch on obstacles between the last fixed point and the new position.
        prev = state.position  # the sweep for every wrap starts where the UAV was
        guard = 0
        while not self._free(self._point(contacts, len(contacts)), c):
            fixed = self._point(contacts, len(contacts))
            sweep_from = prev if self._free(fixed, prev) else fixed
            contact = self._find_contact(fixed, sweep_from, c)
            guard += 1
            if contact is None or contact in contacts or guard > 8:
                break  # degenerate geometry (e.g. grazing a corner): keep the tether as is
            contacts.append(contact)
            fixed_len += self._dist(fixed, contact)
            if len(contacts) > self.max_contacts:
                raise ValueError(f"tether formed more than max_contacts={self.max_contacts} contacts")
        out = TetherState(tuple(contacts), c, fixed_len)
        if len(self._cache) > 2_000_000:
            self._cache.clear()
        self._cache[key] = out
        return out

    def run(self, path) -> list[TetherState]:
        """Tether states along a whole path (s_0..s_n)."""
        p = np.asarray(path)
        states = [self.start(p[0])]
        for cell in p[1:]:
            states.append(self.step(states[-1], cell))
        return states

    def length_cells(self, state: TetherState) -> float:
        return state.fixed_length + self._dist(self._point(state.contacts, len(state.contacts)), state.position)

    def length_m(self, state: TetherState) -> float:
        """Tether length [m] from the anchor through the contacts to the UAV."""
        return self.length_cells(state) * self.grid.resolution

    def bend(self, state: TetherState) -> float:
        """Total bend [rad] of the taut tether at its contacts: the sum over the contacts of
        the angle between the segment arriving at the contact and the segment leaving it
        (0 with no contact; a tether wrapped a quarter turn around one corner bends pi/2).
        How far the cable wraps the edges, as opposed to how many edges it touches."""
        seg = np.diff(self.polyline(state), axis=0)
        norm = np.linalg.norm(seg, axis=1)
        seg, norm = seg[norm > 1e-12], norm[norm > 1e-12]  # a UAV sitting on its last contact
        if len(seg) < 2:
            return 0.0
        cos = np.einsum("ij,ij->i", seg[1:], seg[:-1]) / (norm[1:] * norm[:-1])
        return float(np.arccos(np.clip(cos, -1.0, 1.0)).sum())

    def polyline(self, state: TetherState) -> np.ndarray:
        """(m + 2, ndim) array of cell coordinates: anchor, contacts, UAV."""
        return np.asarray([self.anchor, *state.contacts, state.position], dtype=float)
