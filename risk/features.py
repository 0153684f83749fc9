"""The six physical features of the paper's risk elements, computed in ONE place.

Every consumer (risk elements, planners, the simulator's ``info["features"]``, trial
records, the learned model) calls this module; nothing recomputes a feature its own way.

=================  ========  =========  =====================================================
feature            unit      category   definition at state s_i (history s_0..s_i)
=================  ========  =========  =====================================================
distance           m         locale     Euclidean distance from the centre of s_i to the
                                        centre of the nearest occupied cell (cells outside
                                        the grid count as occupied), Euclidean distance
                                        transform of the occupancy grid.
visibility         [0, 1]    locale     share of unobstructed lines of sight from the
                                        localising camera (on the ground robot) to the
                                        2^dim + 1 sample points of the UAV cell s_i (its
                                        centre and the points at +-0.35 cell along every
                                        diagonal), tested against the obstacles
                                        (``FeatureContext.tether_grid``), not the UAV's
                                        grown ones; 1 = fully visible, 0 = fully occluded.
action_length      m         action     ||s_i - s_{i-1}|| * resolution; 0 at s_0.
turn               rad       action     angle between the moves s_{i-1}-s_{i-2} and
                                        s_i-s_{i-1}, in [0, pi]; 0 at s_0 and s_1.
tether_length      m         traverse   taut tether length anchor -> contacts -> s_i
                                        (:mod:`risk.tether`).
tether_contacts    count     traverse   number of contact points of the taut tether at s_i.
=================  ========  =========  =====================================================

Beyond the paper's six, three more features (:data:`EXTRA_FEATURES`), not in ``FEATURE_NAMES``
(the trial records keep the paper's six; :func:`feature_rows` appends them from the cells):

* ``stop`` (flag, locale given the goal): 1 at the path's last state, 0 elsewhere. The
  simulated UAV flies through every state but the last, where it brakes to rest and hovers
  until settled; the paper's features do not say which state that is. On a planned path the
  last state is the goal (a path never repeats a cell), so an element of it is a locale
  element of the task (:class:`risk.StopElement`).
* ``free_width`` [m] (locale): :func:`free_width_field` (``FeatureContext.free_width``,
  :func:`free_width_column`), the narrowest free width through a cell.
* ``tether_bend`` [rad] (traverse): :func:`tether_bend_column`, the taut tether's total
  bend at its contacts (:meth:`risk.tether.TautTether.bend`: the sum over the contacts of
  the angle between the segment arriving and the segment leaving; 0 without a contact).
  The contact count says how many edges the cable touches, the bend how far it wraps them.
  Physically the wrap is what matters: the friction a cable meets over an edge grows with
  the wrap angle (the capstan relation, tension ratio exp(mu * bend)), and a cable bent
  over an edge points the tether-angle localisation away from the UAV (docs/simulator.md).
  In the staircase a long cable is nearly always a bent one, so a model without the bend
  lends its risk to the length, and that does not transfer (docs/learned-risk.md).

The locale features and the planners' viability use ``FeatureContext.grid``, the
configuration space of the UAV (obstacles grown by its radius). The taut tether wraps
around ``FeatureContext.tether_grid`` instead: the obstacles grown by the cable's own
radius, since a thin cable touches an edge where the UAV's grown obstacle would have it
bend a UAV radius too early. Both grids share one lattice (shape, resolution, origin).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from itertools import product

import numpy as np
from scipy.ndimage import distance_transform_edt

from .grid import OccupancyGrid
from .tether import TautTether, TetherState

__all__ = [
    "FEATURE_NAMES",
    "FEATURE_UNITS",
    "FeatureContext",
    "distance_field",
    "visibility_field",
    "free_width_field",
    "free_width_column",
    "STOP",
    "FREE_WIDTH",
    "TETHER_BEND",
    "EXTRA_FEATURES",
    "EXTRA_UNITS",
    "tether_bend_column",
    "stop_column",
    "feature_rows",
    "action_length",
    "turn_angle",
    "path_features",
    "state_features",
    "FeatureTracker",
]

FEATURE_NAMES: tuple[str, ...] = (
    "distance",
    "visibility",
    "action_length",
    "turn",
    "tether_length",
    "tether_contacts",
)
FEATURE_UNITS: dict[str, str] = {
    "distance": "m",
    "visibility": "1",
    "action_length": "m",
    "turn": "rad",
    "tether_length": "m",
    "tether_contacts": "count",
}

_VIS_OFFSET = 0.35  # cell units: sample points sit inside the cell, away from its faces


def distance_field(grid: OccupancyGrid) -> np.ndarray:
    """Distance [m] from every cell centre to the nearest occupied cell centre.

    Cells outside the grid count as occupied (the grid is padded by one occupied layer),
    so a cell on the border is one cell from an obstacle. Occupied cells get 0.
    """
    padded = np.pad(grid.viable, 1, constant_values=False)
    d = distance_transform_edt(padded, sampling=grid.resolution)
    return d[tuple(slice(1, -1) for _ in range(grid.ndim))]


def _width_directions(ndim: int) -> np.ndarray:
    """One direction of each opposite pair the free width is measured along, as integer
    cell steps: the ``ndim`` axes, then the ``2^(ndim-1)`` diagonals with every component
    non-zero (3-D: the 4 body diagonals; 2-D: the 2 face diagonals)."""
    axes = np.eye(ndim, dtype=np.int64)
    diagonals = np.array([(1, *rest) for rest in product((1, -1), repeat=ndim - 1)], dtype=np.int64)
    return np.vstack([axes, diagonals])


def _reach(padded: np.ndarray, pad: int, shape: tuple[int, ...], step: np.ndarray, n_steps: int) -> np.ndarray:
    """Per cell, the number of ``step`` moves to the first occupied cell of ``padded`` (the
    occupancy with ``pad`` occupied layers around it), np.inf if none within ``n_steps``."""
    first = np.full(shape, np.inf)
    blocked = np.zeros(shape, dtype=bool)
    for k in range(1, n_steps + 1):
        view = padded[tuple(slice(pad + k * d, pad + k * d + n) for d, n in zip(step, shape))]
        first[view & ~blocked] = k
        blocked |= view
        if blocked.all():
            break
    return first


def free_width_field(grid: OccupancyGrid, max_range: float = 2.0) -> np.ndarray:
    """Narrowest free width [m] through every cell centre: min over opposite direction pairs.

    For each pair of opposite directions (the 3 axes and the 4 body diagonals in 3-D, see
    :func:`_width_directions`), the width is the distance from the cell centre to the first
    occupied cell along the + direction plus that along the - direction, each capped at
    ``max_range``; the field is the smallest of these widths. A direction marches cell by
    cell (one step = ``|step| * resolution``: ``resolution`` on an axis, ``sqrt(3) *
    resolution`` on a body diagonal) and meets the first occupied cell at its near face,
    ``(k - 0.5)`` steps from the centre. So a corridor of ``n`` free cells across is
    ``n * resolution`` wide, and a cell with nothing within ``max_range`` in any direction
    gets ``2 * max_range``.

    Parameters
    ----------
    grid : OccupancyGrid
        Usually ``FeatureContext.grid``, the UAV's configuration space.
    max_range : float, default 2.0
        Reach [m] of each direction: the simulator's range rays are 2 m long.

    Returns
    -------
    width : float64 array, shape ``grid.shape``
        In m, in ``[min(resolution, 2 max_range), 2 max_range]`` at free cells; 0 at
        occupied cells (as the other locale fields give there; no state of a feasible path
        is occupied).

    Raises
    ------
    ValueError
        If ``max_range`` is not a positive finite number of metres.

    Notes
    -----
    Grid edge: cells outside the grid count as occupied, as in :func:`distance_field`. The
    scenes of ``envs`` are enclosed by walls lying on the faces of the grid box, so the
    border layer of their grid is occupied anyway and the choice changes nothing there.

    Relation to the simulator's gap: ``envs.sim`` casts 14 rays of 2 m from the UAV centre
    (the same 7 opposite pairs) against the real geometry, and its gap turbulence falls off
    with ``w - 2 r``, ``w`` the narrowest pair sum and ``r`` the UAV radius. This field is
    measured in the configuration space (obstacles grown by ``r``), so it estimates ``w - 2 r``
    directly, cell-quantised and lower: for a wall across an axis each side reads between
    ``d - r - resolution`` and ``d - r`` for a surface ``d`` away, about half a cell short;
    a march along a row of cells stops at anything within about half a cell plus ``r`` of
    its line, where a ray sees only the line (an edge beside the ray, the bars of a
    railing); on a body diagonal a grown cube reaches ``sqrt(3) r`` towards a wall, not
    ``r``. A diagonal runs through cell corners; a cell it touches only at a corner does not
    stop it. It measures from the cell centre, the simulator from the UAV's position. Over
    the free cells of ``configs/staircase.yaml`` and ``configs/stairwell_wide.yaml`` its
    rank correlation with ``w - 2 r`` of rays cast from the cell centres against the scene
    boxes is 0.76 and 0.77, its median 1.0 m against 2.1 m and 1.9 m.
    """
    rng = float(max_range)
    if not np.isfinite(rng) or rng <= 0:
        raise ValueError(f"max_range must be a positive number of metres, got {max_range!r}")
    shape, res = grid.shape, grid.resolution
    width = np.full(shape, np.inf)
    for step in _width_directions(grid.ndim):
        length = float(np.linalg.norm(step)) * res  # [m] per march step
        n_steps = int(np.ceil(rng / length + 0.5))  # (n - 0.5) steps reach max_range
        padded = np.pad(grid.occupied, n_steps, constant_values=True)
        pair = sum(
            np.minimum((_reach(padded, n_steps, shape, s, n_steps) - 0.5) * length, rng) for s in (step, -step)
        )
        width = np.minimum(width, pair)
    width[grid.occupied] = 0.0
    return width


def free_width_column(ctx: FeatureContext, path) -> np.ndarray:
    """(n+1,) free width [m] (``ctx.free_width``) at the cell of each state of ``path``.

    Raises ValueError (from :meth:`OccupancyGrid.check_path`) naming an occupied, out-of-grid
    or repeated state; consecutive states may be any distance apart.
    """
    p = ctx.grid.check_path(path, r_c=np.inf)
    return ctx.free_width[tuple(p.T)]


def tether_bend_column(ctx: FeatureContext, path) -> np.ndarray:
    """(n+1,) taut-tether bend [rad] (:meth:`risk.tether.TautTether.bend`) at each state of
    ``path``, the tether followed along the whole path from its start (``ctx.tether``).

    Raises ValueError (from :meth:`OccupancyGrid.check_path`) naming an occupied, out-of-grid
    or repeated state.
    """
    p = ctx.grid.check_path(path, r_c=np.inf)
    t = ctx.tether
    return np.array([t.bend(s) for s in t.run(p)])


STOP = "stop"
FREE_WIDTH = "free_width"
TETHER_BEND = "tether_bend"
EXTRA_FEATURES: tuple[str, ...] = (STOP, FREE_WIDTH, TETHER_BEND)
"""Features beyond the paper's six that :func:`feature_rows` computes (module docstring)."""
EXTRA_UNITS: dict[str, str] = {STOP: "flag", FREE_WIDTH: "m", TETHER_BEND: "rad"}
"""Units of :data:`EXTRA_FEATURES` (as :data:`FEATURE_UNITS` for the paper's six)."""


def stop_column(path) -> np.ndarray:
    """(n+1,) stop flag of each state of ``path`` (an (n+1, dim) array of states): 1.0 at
    the last state, where the UAV stops and hovers until settled, 0.0 elsewhere."""
    n = len(path)
    if n < 1:
        raise ValueError("path must hold at least one state")
    out = np.zeros(n)
    out[-1] = 1.0
    return out


def feature_rows(ctx: FeatureContext | None, path, names, features=None) -> np.ndarray:
    """(n+1, len(names)) feature rows of ``path``, columns ``names``: any of the paper's six
    (:data:`FEATURE_NAMES`) and of :data:`EXTRA_FEATURES`, in any order.

    ``features``: the path's (n+1, 6) paper features if already known (a trial record's),
    else computed with :func:`path_features`. ``ctx`` may be None when ``features`` are given
    and no column needs the scene (``free_width`` and ``tether_bend`` do); the path is then not
    checked.
    Raises ValueError naming an unknown feature, a missing ``ctx``, or (from
    :meth:`OccupancyGrid.check_path`) an occupied, out-of-grid or repeated state.
    """
    unknown = [n for n in names if n not in FEATURE_NAMES and n not in EXTRA_FEATURES]
    if unknown:
        raise ValueError(f"unknown features {unknown}; known: {FEATURE_NAMES + EXTRA_FEATURES}")
    scene = [n for n in names if n in (FREE_WIDTH, TETHER_BEND)]
    if ctx is None and (features is None or scene):
        raise ValueError(f"feature_rows of {list(names)} needs the scene's FeatureContext (ctx) "
                         + ("for the " + " and the ".join(n.replace("_", " ") for n in scene) if features is not None
                            else "to compute the paper features"))
    p = np.asarray(path) if ctx is None else ctx.grid.check_path(path, r_c=np.inf)
    if p.ndim != 2:
        raise ValueError(f"path must be an (n+1, dim) array of states, got shape {p.shape}")
    six = path_features(ctx, p) if features is None else np.asarray(features, dtype=float)
    if six.shape != (len(p), len(FEATURE_NAMES)):
        raise ValueError(f"features must have shape ({len(p)}, {len(FEATURE_NAMES)}) for this path, got {six.shape}")
    cols = []
    for n in names:
        if n == STOP:
            cols.append(stop_column(p))
        elif n == FREE_WIDTH:
            cols.append(ctx.free_width[tuple(p.T)])
        elif n == TETHER_BEND:
            cols.append(tether_bend_column(ctx, p))
        else:
            cols.append(six[:, FEATURE_NAMES.index(n)])
    return np.column_stack(cols) if cols else np.zeros((len(p), 0))


def _visibility_offsets(ndim: int) -> np.ndarray:
    corners = np.asarray(list(product((-_VIS_OFFSET, _VIS_OFFSET), repeat=ndim)))
    return np.vstack([np.zeros((1, ndim)), corners])


def visibility_field(grid: OccupancyGrid, camera) -> np.ndarray:
    """Visibility in [0, 1] of every cell from the camera at ``camera`` (cell coordinates).

    See the module table: share of the cell's sample points with a free line of sight to
    the camera. Occupied cells get 0.
    """
    cam = np.asarray(camera, dtype=float)
    if cam.shape != (grid.ndim,) or not np.all(np.isfinite(cam)):
        raise ValueError(f"camera must be {grid.ndim} finite cell coordinates, got {camera!r}")
    free = np.argwhere(grid.viable)
    offs = _visibility_offsets(grid.ndim)
    pts = (free[:, None, :] + offs[None, :, :]).reshape(-1, grid.ndim)
    ok = grid.segments_free(pts, np.broadcast_to(cam, pts.shape), step=0.25)
    # A sample point inside the cell is free by construction; the segment is tested in
    # full, so the result only depends on what lies between the camera and the UAV.
    vis = np.zeros(grid.shape)
    vis[tuple(free.T)] = ok.reshape(len(free), len(offs)).mean(axis=1)
    return vis


def action_length(prev, cur, resolution: float) -> float:
    """Length [m] of the move prev -> cur."""
    return float(np.linalg.norm(np.asarray(cur, float) - np.asarray(prev, float)) * resolution)


def turn_angle(a, b, c) -> float:
    """Angle [rad] between the moves a -> b and b -> c, in [0, pi]."""
    u = np.asarray(b, float) - np.asarray(a, float)
    v = np.asarray(c, float) - np.asarray(b, float)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu == 0 or nv == 0:
        return 0.0
    # atan2 of |u x v| and u . v keeps precision near 0 and pi, where arccos does not.
    if len(u) == 2:
        cross = abs(u[0] * v[1] - u[1] * v[0])
    else:
        cross = float(np.linalg.norm(np.cross(u, v)))
    return float(np.arctan2(cross, float(np.dot(u, v))))


@dataclass
class FeatureContext:
    """What the features of a scene depend on besides the path.

    Parameters
    ----------
    grid : OccupancyGrid
        Occupancy of the UAV's configuration space (obstacles grown by the UAV radius).
    camera : sequence of float, optional
        Localising camera position in cell coordinates; default: the tether anchor.
    anchor : sequence of float, optional
        Tether anchor in cell coordinates; default: the centre of the first free cell.
    tether_grid : OccupancyGrid, optional
        The obstacles themselves, grown by the cable radius only, on the lattice of ``grid``;
        every free cell of ``grid`` must be free in it. The taut tether wraps around them and
        the camera's lines of sight are tested against them. Default: ``grid`` itself (the
        tether and the sight lines treated like the UAV).
    """

    grid: OccupancyGrid
    camera: tuple[float, ...] | None = None
    anchor: tuple[float, ...] | None = None
    tether_grid: OccupancyGrid | None = None
    _tether: TautTether | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.grid, OccupancyGrid):
            raise ValueError("FeatureContext.grid must be a risk.OccupancyGrid")
        if self.tether_grid is None:
            self.tether_grid = self.grid
        self._check_tether_grid()
        if self.anchor is None:
            free = np.argwhere(self.grid.viable)
            if len(free) == 0:
                raise ValueError("grid has no free cell")
            self.anchor = tuple(float(v) for v in free[0])
        self.anchor = tuple(float(v) for v in self.anchor)
        if self.camera is None:
            self.camera = self.anchor
        self.camera = tuple(float(v) for v in self.camera)

    def _check_tether_grid(self) -> None:
        t, g = self.tether_grid, self.grid
        if not isinstance(t, OccupancyGrid):
            raise ValueError("FeatureContext.tether_grid must be a risk.OccupancyGrid")
        if t.shape != g.shape or t.resolution != g.resolution or t.origin != g.origin:
            raise ValueError(
                f"tether_grid (shape {t.shape}, resolution {t.resolution}, origin {t.origin}) is not on the "
                f"lattice of grid (shape {g.shape}, resolution {g.resolution}, origin {g.origin})"
            )
        bad = np.argwhere(t.occupied & ~g.occupied)
        if len(bad):
            raise ValueError(
                f"tether_grid occupies {len(bad)} cells that grid leaves free (first {tuple(bad[0].tolist())}): "
                "the tether's obstacles must lie inside the UAV's"
            )

    @cached_property
    def distance(self) -> np.ndarray:
        """Per-cell distance field [m]."""
        return distance_field(self.grid)

    @cached_property
    def visibility(self) -> np.ndarray:
        """Per-cell visibility field [0, 1]: lines of sight tested against ``tether_grid``,
        the obstacles themselves (a line of sight is blocked by the structure, not by the
        structure grown by the UAV's radius, as ``grid`` has it). Until 2026-12-24 it was
        tested against ``grid``, which put 0.55 against the simulated camera's 0.67 on
        average in the staircase and was off by more than 0.5 on 12% of its cells."""
        return visibility_field(self.tether_grid, self.camera) * self.grid.viable

    @cached_property
    def free_width(self) -> np.ndarray:
        """Per-cell narrowest free width [m] (:func:`free_width_field`, 2 m reach); not one of
        ``FEATURE_NAMES``."""
        return free_width_field(self.grid)

    @property
    def tether(self) -> TautTether:
        """The shared (memoising) taut-tether model of this scene, on ``tether_grid``."""
        if self._tether is None:
            self._tether = TautTether(self.tether_grid, self.anchor)
        return self._tether


def path_features(ctx: FeatureContext, path) -> np.ndarray:
    """(n+1, 6) array of the six features along ``path`` (columns = FEATURE_NAMES)."""
    p = ctx.grid.check_path(path, r_c=np.inf)
    tracker = FeatureTracker(ctx, p[0])
    rows = [tracker.features]
    for cell in p[1:]:
        rows.append(tracker.step(cell))
    return np.asarray(rows)


def state_features(ctx: FeatureContext, recent, tether: TetherState) -> np.ndarray:
    """The six features (columns = FEATURE_NAMES) of state s_i from its last (up to three)
    states ``recent`` = (s_{i-2}, s_{i-1}, s_i) (fewer at s_0, s_1) and the taut tether's
    state at s_i. Cells are not checked here."""
    h, g = [tuple(int(v) for v in c) for c in recent], ctx.grid
    s = h[-1]
    al = action_length(h[-2], s, g.resolution) if len(h) >= 2 else 0.0
    tu = turn_angle(h[-3], h[-2], s) if len(h) >= 3 else 0.0
    return np.array(
        [ctx.distance[s], ctx.visibility[s], al, tu, ctx.tether.length_m(tether), float(tether.n_contacts)]
    )


class FeatureTracker:
    """Incremental features along a path being flown, one state at a time.

    ``features`` is the row of the current state; ``step(cell)`` appends a state and
    returns its row. Used by the simulator for ``info["features"]``.
    """

    def __init__(self, ctx: FeatureContext, start):
        self.ctx = ctx
        s = ctx.grid.check_cell(start, "start")
        self._hist: list[tuple[int, ...]] = [s]
        self._tether: TetherState = ctx.tether.start(s)
        self.features = self._row()

    @property
    def tether_state(self) -> TetherState:
        return self._tether

    def step(self, cell) -> np.ndarray:
        c = self.ctx.grid.check_cell(cell, f"state {len(self._hist)}")
        self._hist.append(c)
        self._tether = self.ctx.tether.step(self._tether, c)
        self.features = self._row()
        return self.features

    def _row(self) -> np.ndarray:
        return state_features(self.ctx, self._hist[-3:], self._tether)
