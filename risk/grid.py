"""Workspace tessellation (paper Sec. III.A).

The workspace is a regular grid of cells, each viable (free) or unviable (occupied).
A state ``s_i`` is an integer cell index tuple; a feasible path is an ordered sequence
of viable states whose consecutive members lie within ``r_c`` of each other.

Frames and units
----------------
* Cell ``idx`` (integer array of length ``ndim``) covers the world box
  ``origin + idx * resolution .. origin + (idx + 1) * resolution`` [m]; its centre is
  ``origin + (idx + 0.5) * resolution``. World frame: x, y(, z up).
* "Cell coordinates" are continuous coordinates in units of cells whose integer values
  are cell centres, so the cell ``idx`` spans ``idx - 0.5 .. idx + 0.5`` on every axis.
  Line-of-sight tests and the taut tether work in cell coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import product

import numpy as np
from numba import njit

__all__ = [
    "OccupancyGrid",
    "neighbour_moves",
    "as_grid",
    "VALID_CONNECTIVITY",
]

VALID_CONNECTIVITY: dict[int, tuple[int, ...]] = {2: (4, 8), 3: (6, 18, 26)}


def neighbour_moves(ndim: int, connectivity: int) -> np.ndarray:
    """Lattice moves of a ``ndim``-D grid for the given connectivity.

    Parameters
    ----------
    ndim : int
        2 or 3.
    connectivity : int
        4 or 8 in 2D; 6, 18 or 26 in 3D. A move of ``m`` non-zero unit components
        belongs to connectivity ``c`` when ``m <= {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}[c]``.

    Returns
    -------
    moves : (C, ndim) int64 array
        In a fixed order (lexicographic over {-1, 0, 1}^ndim), so move indices are stable.

    Raises
    ------
    ValueError
        If ``ndim`` or ``connectivity`` is not one of the values above.
    """
    if ndim not in VALID_CONNECTIVITY:
        raise ValueError(f"grid must be 2D or 3D, got ndim={ndim}")
    if connectivity not in VALID_CONNECTIVITY[ndim]:
        raise ValueError(
            f"connectivity {connectivity!r} is not valid for a {ndim}D grid; "
            f"choose one of {VALID_CONNECTIVITY[ndim]}"
        )
    max_nonzero = {4: 1, 8: 2, 6: 1, 18: 2, 26: 3}[connectivity]
    moves = [
        m for m in product((-1, 0, 1), repeat=ndim) if 0 < sum(map(abs, m)) <= max_nonzero
    ]
    return np.asarray(moves, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2D or 3D occupancy grid: True = unviable (occupied), False = viable (free).

    Parameters
    ----------
    occupied : bool array, shape (nx, ny) or (nx, ny, nz)
        Cell occupancy, indexed ``[ix, iy(, iz)]``.
    resolution : float
        Edge length of a cubic cell [m].
    origin : sequence of float, optional
        World position [m] of the outer corner of cell (0, ..., 0). Defaults to zeros.
    """

    occupied: np.ndarray
    resolution: float = 1.0
    origin: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim not in (2, 3):
            raise ValueError(f"occupancy grid must be 2D or 3D, got shape {occ.shape}")
        if min(occ.shape) < 1:
            raise ValueError(f"occupancy grid has an empty axis: shape {occ.shape}")
        if occ.dtype != bool:
            if not np.isin(occ, (0, 1)).all():
                raise ValueError("occupancy grid must be boolean (or 0/1)")
            occ = occ.astype(bool)
        occ = occ.copy()
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        res = float(self.resolution)
        if not np.isfinite(res) or res <= 0:
            raise ValueError(f"resolution must be a positive number of metres, got {self.resolution!r}")
        object.__setattr__(self, "resolution", res)
        origin = tuple(float(v) for v in self.origin) if len(self.origin) else (0.0,) * occ.ndim
        if len(origin) != occ.ndim or not all(np.isfinite(origin)):
            raise ValueError(f"origin must be {occ.ndim} finite numbers, got {self.origin!r}")
        object.__setattr__(self, "origin", origin)

    # -- shape ---------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.occupied.shape)

    @property
    def ndim(self) -> int:
        return self.occupied.ndim

    @property
    def viable(self) -> np.ndarray:
        """Boolean array, True where a cell is viable (free)."""
        return ~self.occupied

    # -- cells ---------------------------------------------------------------------------
    def in_bounds(self, cell) -> bool:
        c = np.asarray(cell)
        return bool(c.shape == (self.ndim,) and np.all(c >= 0) and np.all(c < np.asarray(self.shape)))

    def is_viable(self, cell) -> bool:
        """True when ``cell`` lies inside the grid and is free."""
        return self.in_bounds(cell) and not bool(self.occupied[tuple(np.asarray(cell, dtype=np.int64))])

    def viable_mask(self, cells) -> np.ndarray:
        """:meth:`is_viable` of each row of an (n, ndim) int array, as an (n,) bool array."""
        c = np.asarray(cells, dtype=np.int64).reshape(-1, self.ndim)
        inside = np.all((c >= 0) & (c < np.asarray(self.shape)), axis=1)
        out = np.zeros(len(c), dtype=bool)
        out[inside] = ~self.occupied[tuple(c[inside].T)]
        return out

    def check_cell(self, cell, what: str = "state") -> tuple[int, ...]:
        """Return ``cell`` as an int tuple, or raise ValueError naming the problem."""
        c = np.asarray(cell)
        if c.shape != (self.ndim,):
            raise ValueError(f"{what} {cell!r} must have {self.ndim} coordinates")
        if not np.issubdtype(c.dtype, np.integer):
            if not np.all(np.isfinite(c)) or not np.all(c == np.round(c)):
                raise ValueError(f"{what} {cell!r} must be integer cell indices")
        c = c.astype(np.int64)
        if not self.in_bounds(c):
            raise ValueError(f"{what} {tuple(c.tolist())} is outside the grid of shape {self.shape}")
        if self.occupied[tuple(c)]:
            raise ValueError(f"{what} {tuple(c.tolist())} is an occupied (unviable) cell")
        return tuple(int(v) for v in c)

    def cell_to_world(self, cell) -> np.ndarray:
        """World position [m] of the centre of ``cell`` (array-like, last axis = ndim)."""
        return np.asarray(self.origin) + (np.asarray(cell, dtype=float) + 0.5) * self.resolution

    def world_to_cell(self, point) -> np.ndarray:
        """Continuous cell coordinates of a world point [m] (integers = cell centres)."""
        return (np.asarray(point, dtype=float) - np.asarray(self.origin)) / self.resolution - 0.5

    def world_to_index(self, point) -> tuple[int, ...]:
        """Integer index of the cell containing a world point [m] (may be out of bounds)."""
        return tuple(int(v) for v in np.floor((np.asarray(point, float) - np.asarray(self.origin)) / self.resolution))

    def neighbours(self, cell, connectivity: int) -> list[tuple[int, ...]]:
        """Viable neighbour cells of ``cell`` under ``connectivity``."""
        c = np.asarray(cell, dtype=np.int64)
        out = []
        for m in neighbour_moves(self.ndim, connectivity):
            n = c + m
            if self.is_viable(n):
                out.append(tuple(int(v) for v in n))
        return out

    # -- paths ---------------------------------------------------------------------------
    def default_rc(self) -> float:
        """Largest step of the densest lattice, sqrt(ndim) * resolution [m]."""
        return float(np.sqrt(self.ndim) * self.resolution)

    def check_path(self, path, r_c: float | None = None) -> np.ndarray:
        """Validate a path and return it as an (n+1, ndim) int64 array.

        A feasible path (Sec. III.A) is a non-empty sequence of viable states with
        ``0 < ||s_i - s_{i-1}||_2 * resolution <= r_c``.

        Parameters
        ----------
        path : array-like, shape (n+1, ndim)
        r_c : float, optional
            Largest distance [m] between consecutive states; default ``default_rc()``.

        Raises
        ------
        ValueError
            Naming the first offending state.
        """
        p = np.asarray(path)
        if p.ndim != 2 or p.shape[1] != self.ndim or p.shape[0] < 1:
            raise ValueError(f"path must have shape (n+1, {self.ndim}), got {p.shape}")
        for i, s in enumerate(p):
            self.check_cell(s, what=f"state {i}")
        p = p.astype(np.int64)
        rc = self.default_rc() if r_c is None else float(r_c)
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1) * self.resolution
        for i, d in enumerate(steps, start=1):
            if d == 0:
                raise ValueError(f"state {i} repeats state {i - 1}; consecutive states must differ")
            if d > rc + 1e-9:
                raise ValueError(
                    f"states {i - 1} and {i} are {d:.3f} m apart, more than r_c = {rc:.3f} m"
                )
        return p

    def is_feasible(self, path, r_c: float | None = None) -> bool:
        """True when :meth:`check_path` accepts ``path``."""
        try:
            self.check_path(path, r_c)
        except ValueError:
            return False
        return True

    # -- line of sight -----------------------------------------------------------------------
    def segment_free(self, a, b, step: float = 0.25) -> bool:
        """True when the straight segment between cell coordinates ``a`` and ``b`` only
        crosses viable cells (sampled every ``step`` cells, both ends included; samples
        outside the grid count as blocked). Compiled with numba: about 1 us per call."""
        return bool(
            _segment_free(self._occ3, np.asarray(a, np.float64), np.asarray(b, np.float64), float(step))
        )

    def triangle_free(self, a, b, c, step: float = 0.25) -> bool:
        """True when the filled triangle (a, b, c) in cell coordinates holds no occupied
        cell: a fan of segments from ``a`` to points of ``b -> c`` spaced ``step`` apart."""
        return bool(
            _triangle_free(
                self._occ3,
                np.asarray(a, np.float64),
                np.asarray(b, np.float64),
                np.asarray(c, np.float64),
                float(step),
            )
        )

    @property
    def _occ3(self) -> np.ndarray:
        """The occupancy as a 3D array (2D grids get a unit third axis), for numba."""
        occ = self.__dict__.get("_occ3_cache")
        if occ is None:
            occ = self.occupied if self.ndim == 3 else self.occupied[:, :, None]
            occ = np.ascontiguousarray(occ)
            object.__setattr__(self, "_occ3_cache", occ)
        return occ

    def segments_free(self, a: np.ndarray, b: np.ndarray, step: float = 0.25) -> np.ndarray:
        """:meth:`segment_free` over (m, ndim) arrays of end points (same sampling)."""
        a, b = np.broadcast_arrays(np.atleast_2d(a), np.atleast_2d(b))
        if a.shape[1] != self.ndim:
            raise ValueError(f"segment end points must have {self.ndim} coordinates, got {a.shape[1]}")
        a = np.ascontiguousarray(a, dtype=np.float64)
        b = np.ascontiguousarray(b, dtype=np.float64)
        return _segments_free(self._occ3, a, b, float(step))


@njit(cache=True)
def _segment_free(occ, a, b, step):
    nd = a.shape[0]
    length = 0.0
    for k in range(nd):
        length += (b[k] - a[k]) ** 2
    length = np.sqrt(length)
    n = max(int(np.ceil(length / step)) + 1, 2)
    sx, sy, sz = occ.shape
    for i in range(n):
        t = i / (n - 1)
        ix = int(np.floor(a[0] + t * (b[0] - a[0]) + 0.5))
        iy = int(np.floor(a[1] + t * (b[1] - a[1]) + 0.5))
        iz = 0
        if nd == 3:
            iz = int(np.floor(a[2] + t * (b[2] - a[2]) + 0.5))
        if ix < 0 or iy < 0 or iz < 0 or ix >= sx or iy >= sy or iz >= sz:
            return False
        if occ[ix, iy, iz]:
            return False
    return True


@njit(cache=True)
def _segments_free(occ, a, b, step):
    out = np.empty(a.shape[0], dtype=np.bool_)
    for i in range(a.shape[0]):
        out[i] = _segment_free(occ, a[i], b[i], step)
    return out


@njit(cache=True)
def _triangle_free(occ, a, b, c, step):
    length = 0.0
    for k in range(a.shape[0]):
        length += (c[k] - b[k]) ** 2
    n = max(int(np.ceil(np.sqrt(length) / step)) + 1, 2)
    for i in range(n):
        t = i / (n - 1)
        if not _segment_free(occ, a, b + t * (c - b), step):
            return False
    return True


def as_grid(grid) -> OccupancyGrid:
    """Accept an :class:`OccupancyGrid` or a plain boolean array (True = occupied, 1 m cells)."""
    if isinstance(grid, OccupancyGrid):
        return grid
    return OccupancyGrid(np.asarray(grid))
