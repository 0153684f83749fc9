"""Reference paths to the paper's two viewpoints (Sec. V.B), as cell lists of the default grid.

``good`` paths are what a risk-aware plan looks like: pass over the level-2 railing with
clearance, cross the open middle at >= 2 cells from any occupied cell and only then
descend; ``direct`` paths are the shortest lattice paths (what a distance-only planner
flies): they clip the inflated railing, hug it on the way down and (red) squeeze under
flight C next to the stair. Found offline by a clearance/visibility-weighted Dijkstra on
the grid of ``configs/staircase.yaml`` (red then straightened by hand: a level first leg,
fewer 45-degree turns) and frozen here, so that benchmarks and tests fly
the same cells; :func:`reference_paths` checks them against the grid it is given.

=============  ======  =====================================================================
name           states  route
=============  ======  =====================================================================
red            17      level over the railing and across the well to x = 2.6 m, down the
                       well's far side (>= 2 cells from anything), then under flight C to
                       the red viewpoint
red_direct     11      over the railing corner and straight down its inner face
green          11      level over the railing, a 45-degree descent out to the middle, then
                       straight down (the paper's compromise: one pass at 1.4 cells from the
                       rail, otherwise >= 2 cells; two 45-degree turns)
green_direct   10      over the railing corner, down along its inner face to green
=============  ======  =====================================================================
"""

from __future__ import annotations

from .config import StairConfig
from .scene import Scene

__all__ = ["REFERENCE_PATHS", "reference_paths"]

REFERENCE_PATHS: dict[str, tuple[tuple[int, int, int], ...]] = {
    "red": ((2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 18), (6, 8, 18), (7, 8, 18), (8, 8, 18), (9, 8, 18),
            (10, 8, 17), (10, 8, 16), (10, 8, 15), (10, 7, 14), (10, 6, 13), (10, 5, 12), (9, 4, 11), (8, 3, 10),
            (8, 2, 9)),
    "red_direct": ((2, 8, 18), (3, 8, 18), (4, 8, 17), (5, 7, 16), (5, 7, 15), (5, 7, 14), (6, 6, 13), (7, 5, 12),
                   (8, 4, 11), (8, 3, 10), (8, 2, 9)),
    "green": ((2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 17), (6, 8, 16), (7, 8, 15), (8, 8, 14), (8, 8, 13),
              (8, 8, 12), (8, 8, 11), (8, 8, 10)),
    "green_direct": ((2, 8, 18), (3, 8, 18), (4, 8, 17), (5, 8, 16), (5, 8, 15), (5, 8, 14), (6, 8, 13), (6, 8, 12),
                     (7, 8, 11), (8, 8, 10)),
}
"""Frozen reference paths (cells of the default grid), from the start cell to a viewpoint."""


def reference_paths(scene: Scene | StairConfig | None = None) -> dict[str, list[tuple[int, int, int]]]:
    """The reference paths, checked on ``scene`` (default: ``configs/staircase.yaml``).

    Raises
    ------
    ValueError
        When the scene's grid, start or viewpoints differ so that a path is not a feasible
        lattice path from the start cell to its viewpoint there (e.g. another scene file).
    """
    if not isinstance(scene, Scene):
        from .config import load_config

        scene = Scene(scene if scene is not None else load_config())
    out = {}
    for name, cells in REFERENCE_PATHS.items():
        vp = name.split("_")[0]
        try:
            scene.grid.check_path(cells)
        except ValueError as exc:
            raise ValueError(f"reference path {name!r} does not fit this scene: {exc}") from None
        if cells[0] != scene.start_cell or cells[-1] != scene.viewpoint_cells.get(vp):
            raise ValueError(f"reference path {name!r} does not join the start to viewpoint {vp!r} in this scene")
        out[name] = [tuple(c) for c in cells]
    return out
