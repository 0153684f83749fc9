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

import numpy as np

from numba import njit

from .grid import OccupancyGrid, _segment_free, _triangle_free

__all__ = ["TetherState", "TautTether", "tether_step", "fixed_bend", "vertex_angle"]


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
        self._anchor = np.ascontiguousarray(a)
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
        nd = self.grid.ndim
        cont = np.array(state.contacts, dtype=np.float64).reshape(len(state.contacts), nd)
        arr, fixed_len, status, _ = tether_step(
            self.grid._occ3, self._anchor, cont, float(state.fixed_length),
            np.asarray(state.position, np.float64), np.asarray(c, np.float64), self.step_size, self.max_contacts,
        )
        if status:
            raise ValueError(f"tether formed more than max_contacts={self.max_contacts} contacts")
        contacts = [tuple(float(v) for v in row) for row in arr]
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
        How far the cable wraps the edges, as opposed to how many edges it touches.

        Computed as :func:`fixed_bend` of the contacts plus :func:`vertex_angle` at the last
        contact towards the UAV, the split the exact planner uses per contact sequence and
        cell (so both see the same value). A vertex with a zero-length side bends 0."""
        m = len(state.contacts)
        if m == 0:
            return 0.0
        cont = np.array(state.contacts, dtype=np.float64).reshape(m, self.grid.ndim)
        prev = self._anchor if m == 1 else cont[m - 2]
        return float(fixed_bend(self._anchor, cont)
                     + vertex_angle(prev, cont[m - 1], np.asarray(state.position, np.float64)))

    def polyline(self, state: TetherState) -> np.ndarray:
        """(m + 2, ndim) array of cell coordinates: anchor, contacts, UAV."""
        return np.asarray([self.anchor, *state.contacts, state.position], dtype=float)


# -- the compiled step: the one implementation, called by TautTether.step and by the exact
# planner's compiled search (planners._exact_core), so both see the same contacts ---------------


@njit(cache=True)
def _norm(v) -> float:
    """sqrt(v . v) through BLAS, as numpy.linalg.norm computes it (bit-identical lengths)."""
    return np.sqrt(np.dot(v, v))


@njit(cache=True)
def vertex_angle(a, b, c) -> float:
    """Angle [rad, in [0, pi]] the polyline a -> b -> c turns at b: between b - a and c - b
    (0 when either side has zero length)."""
    u = b - a
    v = c - b
    nu = _norm(u)
    nv = _norm(v)
    if nu <= 1e-12 or nv <= 1e-12:
        return 0.0
    cos = np.dot(u, v) / (nu * nv)
    return float(np.arccos(min(1.0, max(-1.0, cos))))


@njit(cache=True)
def fixed_bend(anchor, contacts) -> float:
    """Bend [rad] of the tether at every contact but the last: sum of :func:`vertex_angle`
    at ``contacts[j]`` (j < m - 1) between its neighbours (the anchor before the first).
    What a contact sequence bends whatever the UAV's position; ``TautTether.bend`` adds the
    last contact's angle towards the UAV."""
    m = contacts.shape[0]
    total = 0.0
    for j in range(m - 1):
        a = anchor if j == 0 else contacts[j - 1]
        total += vertex_angle(a, contacts[j], contacts[j + 1])
    return total


@njit(cache=True)
def _viable(occ, c) -> bool:
    """Cell ``c`` (int array, 2 or 3 coordinates) inside the grid and free."""
    sx, sy, sz = occ.shape
    iz = c[2] if c.shape[0] == 3 else 0
    if c[0] < 0 or c[1] < 0 or iz < 0 or c[0] >= sx or c[1] >= sy or iz >= sz:
        return False
    return not occ[c[0], c[1], iz]


@njit(cache=True)
def _corner_offsets(nd: int) -> np.ndarray:
    """The 2^nd corner offsets (+-0.5 per axis) of a cell, last axis fastest."""
    out = np.empty((1 << nd, nd))
    for i in range(1 << nd):
        for k in range(nd):
            out[i, k] = 0.5 if (i >> (nd - 1 - k)) & 1 else -0.5
    return out


@njit(cache=True)
def _nudge(occ, corner):
    """Push an obstacle corner 0.02 cell out of the obstacle, away from the mean of its
    occupied (or outside) cells; rounded to 6 decimals (a discrete set of contacts)."""
    nd = corner.shape[0]
    offs = _corner_offsets(nd)
    acc = np.zeros(nd)
    count = 0
    cell = np.empty(nd, np.int64)
    for i in range(offs.shape[0]):
        for k in range(nd):
            cell[k] = int(corner[k] + offs[i, k])  # exact: corners are half-integers
        if not _viable(occ, cell):
            for k in range(nd):
                acc[k] += cell[k]
            count += 1
    out = corner.copy()
    if count:
        away = corner - acc / count
        norm = _norm(away)
        if norm > 0:
            out = corner + 0.02 * away / norm
    return np.rint(out * 1e6) / 1e6


@njit(cache=True)
def _find_contact(occ, f, p, q, step):
    """(found, contact): the obstacle corner where the tether from fixed point ``f`` catches
    while the UAV sweeps from ``p`` to ``q`` (see the module docstring)."""
    nd = f.shape[0]
    lo, hi = 0.0, 1.0  # LOS(f, p + t (q - p)) holds at lo (assumed) and fails at hi
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if _segment_free(occ, f, p + mid * (q - p), step):
            lo = mid
        else:
            hi = mid
    x_lo = p + lo * (q - p)
    d = (p + hi * (q - p)) - f
    n = max(2, int(np.ceil(_norm(d) / (0.25 * step))) + 1)
    dt = 1.0 / (n - 1)
    idx = np.empty(nd, np.int64)
    hit = False
    for i in range(n):  # samples of f -> x_hi in order: the first blocked one
        t = 1.0 if i == n - 1 else i * dt
        for k in range(nd):
            idx[k] = int(np.floor(f[k] + t * d[k] + 0.5))
        if not _viable(occ, idx):
            hit = True
            break
    if not hit:
        return False, np.zeros(nd)
    sx, sy, sz = occ.shape
    iz = idx[2] if nd == 3 else 0
    if idx[0] < 0 or idx[1] < 0 or iz < 0 or idx[0] >= sx or idx[1] >= sy or iz >= sz:
        return False, np.zeros(nd)  # left the grid: no obstacle to catch on
    offs = _corner_offsets(nd)
    seg = x_lo - f
    ss = 0.0
    for k in range(nd):
        ss += seg[k] * seg[k]
    ss = max(ss, 1e-12)
    best, arg = np.inf, 0
    for i in range(offs.shape[0]):
        dot = 0.0
        for k in range(nd):
            dot += (idx[k] + offs[i, k] - f[k]) * seg[k]
        tt = min(max(dot / ss, 0.0), 1.0)
        dist = 0.0
        for k in range(nd):
            e = f[k] + tt * seg[k] - (idx[k] + offs[i, k])
            dist += e * e
        dist = np.sqrt(dist)
        if dist < best:
            best, arg = dist, i
    corner = np.empty(nd)
    for k in range(nd):
        corner[k] = idx[k] + offs[arg, k]
    return True, _nudge(occ, corner)


@njit(cache=True)
def tether_step(occ, anchor, contacts, fixed_len, prev, new, step, max_contacts):
    """One move of the taut tether: (contacts (k, nd), fixed length [cells], status, swept).

    ``occ``: the grid's 3D occupancy (:attr:`risk.grid.OccupancyGrid._occ3`); ``anchor``,
    ``prev`` (the UAV's previous cell), ``new`` (its new cell): cell coordinates;
    ``contacts`` (m, nd) and ``fixed_len`` (anchor -> last contact, cells): the state before
    the move. Unwraps contacts whose triangle is free, then wraps while the last fixed
    point cannot see ``new`` (at most 8 wraps per move; a degenerate catch keeps the tether
    as is). status 1: more than ``max_contacts`` contacts. ``swept``: the wrap sweep ran (the
    unwrapped tether could not see ``new``); when False the result does not depend on
    ``prev``, so it holds for every previous position.
    """
    m, nd = contacts.shape
    buf = np.empty((m + 9, nd))
    buf[:m] = contacts
    k = m
    # Unwrap: release contacts the tether no longer touches.
    while k > 0:
        a = anchor if k == 1 else buf[k - 2]
        if not _triangle_free(occ, a, buf[k - 1], new, step):
            break
        k -= 1
        fixed_len -= _norm(a - buf[k])
    # Wrap: catch on obstacles between the last fixed point and the new position.
    guard = 0
    swept = False
    while True:
        fixed = (anchor if k == 0 else buf[k - 1]).copy()
        if _segment_free(occ, fixed, new, step):
            break
        swept = True
        sweep_from = prev if _segment_free(occ, fixed, prev, step) else fixed
        found, contact = _find_contact(occ, fixed, sweep_from, new, step)
        guard += 1
        if not found or guard > 8:
            break
        seen = False
        for j in range(k):
            same = True
            for c in range(nd):
                if buf[j, c] != contact[c]:
                    same = False
                    break
            if same:
                seen = True
                break
        if seen:
            break  # degenerate geometry (e.g. grazing a corner): keep the tether as is
        buf[k] = contact
        k += 1
        fixed_len += _norm(fixed - contact)
        if k > max_contacts:
            return buf[:k].copy(), fixed_len, 1, swept
    return buf[:k].copy(), fixed_len, 0, swept
