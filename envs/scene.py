"""The staircase scene: one list of axis-aligned boxes -> pybullet bodies and the grid.

The geometry is described once (:class:`envs.config.SceneConfig`: boxes, stair flights,
railings, the ground robot) and expanded to a flat list of :class:`Box`. The same boxes
build the pybullet collision bodies (:func:`build_bodies`) and the planning tessellation
(:meth:`Scene.grid`): a cell is occupied when its cube overlaps a box inflated by the UAV
radius, i.e. a free cell is a place where the UAV (a sphere of that radius) can sit
anywhere in the cell without touching anything. Cells are ``risk.OccupancyGrid`` cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pybullet as p

import risk

from .config import ConfigError, StairConfig

__all__ = ["Box", "Scene", "BodyIds", "build_bodies", "KIND_WALL", "KIND_RAILING", "KIND_ROBOT", "GROUP_CLUTTER",
           "RAY_GROUP"]

KIND_WALL, KIND_RAILING, KIND_ROBOT = "wall", "railing", "robot"

# Collision filter groups (pybullet: a pair collides when group_a & mask_b and group_b & mask_a).
RAY_GROUP = 1
"""The collision group of a pybullet ray (Bullet's default filter group). A ray hits a body
only when the masks match both ways too: the ray's ``collisionFilterMask`` has the body's
group and the body's mask has ``RAY_GROUP``, so every body a sensor ray must see keeps this
bit in its mask. No body takes it as its group: the scene's bodies would then pass each
other's masks, and the broadphase would pair every static body with every other one (20
times the cost of a physics step)."""
GROUP_UAV, GROUP_TETHER, GROUP_CLUTTER, GROUP_ENV = 2, 4, 8, 16

_COLOURS = {KIND_WALL: (0.75, 0.75, 0.72, 1.0), KIND_RAILING: (0.55, 0.35, 0.2, 1.0), KIND_ROBOT: (0.2, 0.4, 0.8, 1.0)}


@dataclass(frozen=True)
class Box:
    name: str
    kind: str
    lo: np.ndarray
    hi: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def half(self) -> np.ndarray:
        return 0.5 * (self.hi - self.lo)


@dataclass(frozen=True)
class BodyIds:
    """pybullet body ids of the static scene: compound bodies of up to 16 boxes per kind."""

    by_kind: dict[str, list[int]]

    @cached_property
    def kind_of(self) -> dict[int, str]:
        return {b: k for k, ids in self.by_kind.items() for b in ids}


def _flight_boxes(f, slab: float) -> list[Box]:
    out = []
    x0, x1 = f.x
    z0, z1 = f.z
    run = (x1 - x0) / f.steps
    rise = (z1 - z0) / f.steps
    for i in range(f.steps):
        xa, xb = sorted((x0 + i * run, x0 + (i + 1) * run))
        top = z0 + (i + 1) * rise
        bottom = z0 if f.solid else max(z0, top - rise - slab)
        out.append(Box(f"{f.name}.step{i}", KIND_WALL, np.array([xa, f.y[0], bottom]), np.array([xb, f.y[1], top])))
    return out


def _railing_boxes(r, style) -> list[Box]:
    a, b = np.asarray(r.start, float), np.asarray(r.end, float)
    axis = 0 if abs(b[0] - a[0]) > 0 else 1
    other = 1 - axis
    length = abs(b[axis] - a[axis])
    n_posts = int(np.ceil(length / style.post_spacing)) + 1
    ps, rs = style.post_size / 2, style.rail_size / 2
    out = []
    ts = np.linspace(0.0, 1.0, n_posts)
    for j, t in enumerate(ts):
        c = a + t * (b - a)
        lo = c.copy()
        hi = c.copy()
        lo[axis] -= ps
        hi[axis] += ps
        lo[other] -= ps
        hi[other] += ps
        lo[2], hi[2] = c[2], c[2] + style.height + rs
        out.append(Box(f"{r.name}.post{j}", KIND_RAILING, lo, hi))
    # Rails: horizontal segments between posts, at the mean base height of the segment
    # (a stepped approximation of a sloped handrail keeps every box axis-aligned).
    heights = [style.height] + ([style.mid_rail] if style.mid_rail > 0 else [])
    for j in range(n_posts - 1):
        ca, cb = a + ts[j] * (b - a), a + ts[j + 1] * (b - a)
        base = 0.5 * (ca[2] + cb[2])
        for h in heights:
            lo, hi = np.minimum(ca, cb), np.maximum(ca, cb)
            lo, hi = lo.copy(), hi.copy()
            lo[other] -= rs
            hi[other] += rs
            lo[2], hi[2] = base + h - rs, base + h + rs
            out.append(Box(f"{r.name}.rail{j}_{h:g}", KIND_RAILING, lo, hi))
    return out


class Scene:
    """Geometry of one scene config: boxes, grid, special points.

    Parameters
    ----------
    cfg : StairConfig

    Raises
    ------
    ConfigError
        When the anchor, camera, start, viewpoints or goal fall in occupied cells.
    """

    def __init__(self, cfg: StairConfig):
        self.cfg = cfg
        sc = cfg.scene
        boxes = [Box(b.name, b.kind, np.asarray(b.min, float), np.asarray(b.max, float)) for b in sc.boxes]
        for f in sc.flights:
            boxes += _flight_boxes(f, sc.slab_thickness)
        for r in sc.railings:
            boxes += _railing_boxes(r, sc.railing)
        rb = sc.robot
        boxes.append(Box("robot", KIND_ROBOT, np.asarray(rb.min, float), np.asarray(rb.max, float)))
        self.boxes: list[Box] = boxes
        self.lo = np.array([b.lo for b in boxes])
        self.hi = np.array([b.hi for b in boxes])
        g = self.grid  # build and check the special points
        self.anchor = np.asarray(rb.anchor, float)
        self.camera = np.asarray(rb.camera, float)
        for key, pt in (("scene.robot.anchor", rb.anchor), ("scene.robot.camera", rb.camera)):
            self._free_cell(pt, key)
        self.start_cell = self._free_cell(sc.start, "scene.start")
        self.viewpoint_cells = {k: self._free_cell(v, f"scene.viewpoints.{k}") for k, v in sc.viewpoints.items()}
        if isinstance(sc.goal, str):
            self.goal_cell = self.viewpoint_cells[sc.goal]
        else:
            self.goal_cell = self._free_cell(sc.goal, "scene.goal")
        self.poi = np.asarray(sc.poi, float)
        _ = g

    def _free_cell(self, pt, key: str) -> tuple[int, ...]:
        idx = self.grid.world_to_index(pt)
        if not self.grid.is_viable(idx):
            raise ConfigError(f"{key} = {list(pt)} lies in cell {idx}, which is occupied or outside the grid")
        return tuple(idx)

    # -- tessellation ------------------------------------------------------------------------
    def _tessellate(self, radius: float) -> risk.OccupancyGrid:
        """Cells whose cube overlaps a box grown by ``radius`` [m] (exact sphere-swept test)."""
        g = self.cfg.grid
        res = g.resolution
        origin = np.asarray(g.origin, float)
        shape = tuple(int(round(s / res)) for s in g.size)
        occ = np.zeros(shape, dtype=bool)
        r = float(radius)
        eps = 1e-9
        for b in self.boxes:
            lo_idx = np.maximum(np.floor((b.lo - r - origin) / res).astype(int), 0)
            hi_idx = np.minimum(np.ceil((b.hi + r - origin) / res).astype(int), shape)
            if np.any(hi_idx <= lo_idx):
                continue
            ii = [np.arange(lo_idx[k], hi_idx[k]) for k in range(3)]
            cl = [origin[k] + ii[k] * res for k in range(3)]  # cell lower faces
            # Per-axis gap between cell [cl, cl+res] and box [lo, hi] (0 if they overlap).
            gaps = [np.maximum(0.0, np.maximum(b.lo[k] - (cl[k] + res), cl[k] - b.hi[k])) for k in range(3)]
            d2 = gaps[0][:, None, None] ** 2 + gaps[1][None, :, None] ** 2 + gaps[2][None, None, :] ** 2
            sub = d2 < (r - eps) ** 2 if r > eps else d2 <= 0.0
            occ[lo_idx[0] : hi_idx[0], lo_idx[1] : hi_idx[1], lo_idx[2] : hi_idx[2]] |= sub
        return risk.OccupancyGrid(occ, resolution=res, origin=tuple(origin))

    @cached_property
    def grid(self) -> risk.OccupancyGrid:
        """risk.OccupancyGrid: the UAV's configuration space, cells whose cube overlaps a box
        grown by the UAV radius."""
        return self._tessellate(self.cfg.uav.radius)

    @cached_property
    def tether_grid(self) -> risk.OccupancyGrid:
        """risk.OccupancyGrid: what the taut tether wraps around, cells whose cube overlaps a
        box grown by the tether's link radius (same lattice as :attr:`grid`)."""
        return self._tessellate(self.cfg.tether.link_radius)

    @cached_property
    def feature_context(self) -> risk.FeatureContext:
        """risk.FeatureContext with the camera, tether anchor and tether obstacles of this scene."""
        return risk.FeatureContext(
            self.grid,
            camera=tuple(self.grid.world_to_cell(self.camera)),
            anchor=tuple(self.grid.world_to_cell(self.anchor)),
            tether_grid=self.tether_grid,
        )

    @cached_property
    def moves(self) -> np.ndarray:
        """(C, 3) lattice moves of the configured connectivity (the env's actions)."""
        return risk.neighbour_moves(3, self.cfg.grid.connectivity)

    def cell_centre(self, cell) -> np.ndarray:
        return self.grid.cell_to_world(cell)

    # -- geometry queries ----------------------------------------------------------------------
    def clearance(self, point) -> float:
        """Distance [m] from a world point to the nearest box surface (0 inside).

        Inside the grid only the boxes that can be nearest to the point's cell are measured
        (:attr:`_near_boxes`), on floats; the result is the same number as the full
        vectorised test over all boxes (:meth:`_clearance_all`), which serves points
        outside the grid."""
        x, y, z = point if isinstance(point, tuple) else (float(v) for v in point)
        g = self.cfg.grid
        res, (ox, oy, oz) = g.resolution, g.origin
        i, j, k = math.floor((x - ox) / res), math.floor((y - oy) / res), math.floor((z - oz) / res)
        near = self._near_boxes
        nx, ny, nz = len(near), len(near[0]), len(near[0][0])
        if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
            return self._clearance_all(point)
        best = math.inf
        for bound, lx, ly, lz, hx, hy, hz in near[i][j][k]:
            if bound > best:  # this box and every later one are farther than the best so far
                break
            # max(0, lo - x, x - hi), branch by branch (a box has lo <= hi)
            dx = lx - x if x < lx else (x - hx if x > hx else 0.0)
            dy = ly - y if y < ly else (y - hy if y > hy else 0.0)
            dz = lz - z if z < lz else (z - hz if z > hz else 0.0)
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
        return math.sqrt(best)

    def _clearance_all(self, point) -> float:
        q = np.asarray(point, float)
        gap = np.maximum(0.0, np.maximum(self.lo - q, q - self.hi))
        return float(np.sqrt((gap**2).sum(axis=1)).min())

    @cached_property
    def _near_boxes(self) -> list:
        """Per grid cell, the boxes that can hold the nearest surface of a point in the cell:
        those whose distance to the cell's cube is at most the smallest farthest-corner
        distance of any box (plus 1 um for rounding). Any point of the cell is within that
        bound of the box attaining it, so no other box can be nearest; the minimum over
        these is the minimum over all. Each as ``(lower bound of the squared distance, lo,
        hi)``, nearest to the cube first, so that a query stops at the first box whose
        bound exceeds its best."""
        g = self.cfg.grid
        res = g.resolution
        origin = np.asarray(g.origin, float)
        shape = tuple(int(round(s / res)) for s in g.size)
        # Separable per axis: a cube-to-box distance is the root of per-axis squared gaps,
        # and the farthest corner picks, axis by axis, the end with the larger gap.
        near2 = far2 = 0.0
        for a in range(3):
            lo_c = (origin[a] + np.arange(shape[a]) * res)[:, None]  # cell lower faces
            blo, bhi = self.lo[:, a], self.hi[:, a]
            g_near = np.maximum(0.0, np.maximum(blo - (lo_c + res), lo_c - bhi))
            g_far = np.maximum(np.maximum(blo - lo_c, lo_c - bhi), np.maximum(blo - (lo_c + res), lo_c + res - bhi))
            g_far = np.maximum(g_far, 0.0)
            near2 = near2 + _expand(g_near**2, a)
            far2 = far2 + _expand(g_far**2, a)
        d_min = np.sqrt(near2).reshape(-1, len(self.boxes))
        d_max = np.sqrt(far2).reshape(-1, len(self.boxes))
        bound = d_max.min(axis=1, keepdims=True) + 1e-6
        boxes = [tuple(b.lo.tolist()) + tuple(b.hi.tolist()) for b in self.boxes]
        # Nearest cube-to-box distance first, each with the square of that distance less
        # 1 um (a lower bound on the squared distance of any point of the cell to the box).
        keep = d_min <= bound
        order = np.argsort(np.where(keep, d_min, np.inf), axis=1, kind="stable").tolist()
        low = (np.maximum(d_min - 1e-6, 0.0) ** 2).tolist()
        flat = [[(lw[n],) + boxes[n] for n in row[:k]] for row, lw, k in zip(order, low, keep.sum(axis=1).tolist())]
        return [[flat[(a * shape[1] + b) * shape[2]:(a * shape[1] + b + 1) * shape[2]] for b in range(shape[1])]
                for a in range(shape[0])]

    def kind_at(self, point, radius: float) -> str | None:
        """Kind of the nearest box within ``radius`` of ``point`` (None if none)."""
        q = np.asarray(point, float)
        gap = np.maximum(0.0, np.maximum(self.lo - q, q - self.hi))
        d = np.sqrt((gap**2).sum(axis=1))
        i = int(np.argmin(d))
        return self.boxes[i].kind if d[i] <= radius else None


def _expand(per_axis: np.ndarray, axis: int) -> np.ndarray:
    """(n_axis, n_boxes) -> broadcastable (nx, ny, nz, n_boxes) along ``axis``."""
    shape = [1, 1, 1, per_axis.shape[1]]
    shape[axis] = per_axis.shape[0]
    return per_axis.reshape(shape)


def build_bodies(scene: Scene, client: int, visual: bool = False, clutter_margin: float = 0.0) -> BodyIds:
    """Create the static scene in pybullet: compound collision bodies per kind (wall,
    railing, robot). pybullet 3.2.7 keeps at most 16 children of a compound shape
    (``createCollisionShapeArray`` silently drops the rest, and ``createVisualShapeArray``
    crashes beyond ~16), so boxes go in chunks of 16. Body ids tell railings from walls.
    With ``visual`` also add visual-only bodies for rendering. With ``clutter_margin`` > 0
    also add ray-only copies of the railings grown by that margin (group
    ``GROUP_CLUTTER``, colliding with nothing): what the localising camera's tracker
    cannot see the UAV through (see :mod:`envs.disturbances`).
    """
    by_kind: dict[str, list[int]] = {}
    chunk = 16
    for kind in (KIND_WALL, KIND_RAILING, KIND_ROBOT):
        boxes = [b for b in scene.boxes if b.kind == kind]
        for lo in range(0, len(boxes), chunk):
            part = boxes[lo : lo + chunk]
            halfs = [b.half.tolist() for b in part]
            poss = [b.centre.tolist() for b in part]
            col = p.createCollisionShapeArray(
                shapeTypes=[p.GEOM_BOX] * len(part), halfExtents=halfs, collisionFramePositions=poss,
                physicsClientId=client,
            )
            vis = -1
            if visual:
                vis = p.createVisualShapeArray(
                    shapeTypes=[p.GEOM_BOX] * len(part), halfExtents=halfs, visualFramePositions=poss,
                    rgbaColors=[list(_COLOURS[kind])] * len(part), physicsClientId=client,
                )
            body = p.createMultiBody(
                baseMass=0.0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                basePosition=[0, 0, 0], physicsClientId=client,
            )
            p.setCollisionFilterGroupMask(body, -1, GROUP_ENV, GROUP_UAV | GROUP_TETHER | RAY_GROUP,
                                     physicsClientId=client)
            p.changeDynamics(body, -1, lateralFriction=0.8, restitution=0.0, physicsClientId=client)
            by_kind.setdefault(kind, []).append(body)
    rails = [b for b in scene.boxes if b.kind == KIND_RAILING] if clutter_margin > 0 else []
    for lo in range(0, len(rails), chunk):
        part = rails[lo : lo + chunk]
        col = p.createCollisionShapeArray(
            shapeTypes=[p.GEOM_BOX] * len(part), halfExtents=[(b.half + clutter_margin).tolist() for b in part],
            collisionFramePositions=[b.centre.tolist() for b in part], physicsClientId=client,
        )
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col, basePosition=[0, 0, 0], physicsClientId=client)
        p.setCollisionFilterGroupMask(body, -1, GROUP_CLUTTER, RAY_GROUP, physicsClientId=client)  # seen by rays only
    return BodyIds(by_kind)
