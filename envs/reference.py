"""Reference paths to the paper's two viewpoints (Sec. V.B), as cell lists of the default grid.

``good`` paths are what the paper's planner flies: the exact tether-aware search
(``planners.RiskAwarePlanner``, ``traverse="exact"``) on the paper's hand-set curves
(``risk.paper_elements``), from the start cell to each viewpoint of ``configs/staircase.yaml``.
``direct`` paths are the shortest lattice paths (``planners.ShortestPathPlanner``: what a
distance-only planner flies). Computed once on that scene (2026-12-24, with the viewpoints
placed where the paper's account puts them: seen by the camera, in the anchor's sight, seeing
the point of interest) and frozen here, so that benchmarks and tests fly the same cells when
the planners change; :func:`reference_paths` checks them against the grid it is given.

=============  ======  =====================================================================
name           states  route
=============  ======  =====================================================================
red            13      up one cell over the robot, level across the level-2 railing and the
                       well's near half, then down the well's far side to the red viewpoint
                       beside flight C (hand-set risk 0.839)
red_direct     9       level over the railing, then straight down and across (0.902)
green          12      the red route's first ten states, then down into the open middle
                       (0.776)
green_direct   9       level over the railing, then straight down to green (0.858)
=============  ======  =====================================================================
"""

from __future__ import annotations

from .config import StairConfig
from .scene import Scene

__all__ = ["REFERENCE_PATHS", "reference_paths"]

REFERENCE_PATHS: dict[str, tuple[tuple[int, int, int], ...]] = {
    "red": ((2, 8, 18), (3, 9, 19), (4, 9, 19), (5, 9, 19), (6, 9, 19), (7, 9, 19), (8, 9, 18), (9, 9, 17),
            (10, 9, 16), (11, 8, 15), (11, 7, 14), (10, 6, 13), (10, 5, 13)),
    "red_direct": ((2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 18), (6, 8, 17), (7, 8, 16), (8, 7, 15), (9, 6, 14),
                   (10, 5, 13)),
    "green": ((2, 8, 18), (3, 9, 19), (4, 9, 19), (5, 9, 19), (6, 9, 19), (7, 9, 19), (8, 9, 18), (9, 9, 17),
              (10, 9, 16), (11, 8, 15), (11, 8, 14), (10, 8, 13)),
    "green_direct": ((2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 18), (6, 8, 17), (7, 8, 16), (8, 8, 15), (9, 8, 14),
                     (10, 8, 13)),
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
