"""Does the scene let the paper's planned paths be what the paper says they were?

    python studies/scene_check.py [--scene configs/staircase.yaml] [--poi-offset 1.5] [--min-visibility 0.5]

A check of the scene's reconstruction, not part of the framework. The paper's two planned
paths "form no contact" with the tether (Sec. V.B); its viewpoints are good places to watch
the point of interest; and its system localises by the ground robot's camera, falling back
on the tether. For each viewpoint of ``--scene`` it reports:
- whether the tether anchor sees it on the obstacle grid (``tether_grid``: a taut tether
  can reach it with no contact only if it does);
- the camera's visibility of it (``FeatureContext.visibility``);
- whether it sees the point of interest. The point of interest sits between railings, in
  occupied cells, so the sight line is tested up to ``--poi-offset`` cells short of it;
- the taut contacts of the hand-set planner's route to it at its last state.

Over all free cells it counts those that meet all three (anchor sight, point-of-interest
sight, camera visibility >= ``--min-visibility``) and gives the nearest such cell to each
viewpoint: where a viewpoint could sit for the paper's account to hold with this anchor and
camera. No trial is flown. One JSON line.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import envs
import risk
from training.collect_trials import resolve


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="configs/staircase.yaml")
    ap.add_argument("--poi-offset", type=float, default=1.5, help="cells short of the point of interest [cells]")
    ap.add_argument("--min-visibility", type=float, default=0.5)
    a = ap.parse_args(argv)
    if not a.poi_offset > 0:
        ap.error(f"--poi-offset must be > 0 cells, got {a.poi_offset}")
    if not 0 <= a.min_visibility <= 1:
        ap.error(f"--min-visibility must be in [0, 1], got {a.min_visibility}")
    return a


def sees(grid: risk.OccupancyGrid, a, b, short: float = 0.0) -> bool:
    """Free sight line from cell coordinates ``a`` to ``b`` on ``grid``, stopped ``short``
    cells before ``b`` (for a target inside occupied cells)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    u = a - b
    n = float(np.linalg.norm(u))
    if n <= short:
        return True
    end = b + short * u / n if short > 0 else b
    return bool(grid.segment_free(tuple(a), tuple(end), 0.25))


def cell_table(ctx: risk.FeatureContext, poi, poi_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(cells, (n, 3) table): every cell the UAV can occupy, with anchor sight (0/1), point
    of interest sight (0/1) and the camera's visibility."""
    cells = np.argwhere(ctx.grid.viable)
    tab = np.array([(sees(ctx.tether_grid, ctx.anchor, c), sees(ctx.tether_grid, c, poi, poi_offset),
                     ctx.visibility[tuple(c)]) for c in cells], float)
    return cells, tab.reshape(len(cells), 3)


def main(argv: list[str] | None = None) -> dict:
    a = parse(argv)
    from planners import NoPathError
    from training.evaluate import plan_task

    scene = envs.Scene(envs.load_config(resolve(a.scene)))
    ctx = scene.feature_context
    res = ctx.grid.resolution
    poi = np.asarray(scene.grid.world_to_cell(scene.cfg.scene.poi), float)
    cells, tab = cell_table(ctx, poi, a.poi_offset)
    ok = (tab[:, 0] > 0) & (tab[:, 1] > 0) & (tab[:, 2] >= a.min_visibility)
    out = {"scene": a.scene, "anchor": scene.anchor.tolist(), "camera": scene.camera.tolist(),
           "free_cells": len(cells), "anchor_sight": int(tab[:, 0].sum()), "poi_sight": int(tab[:, 1].sum()),
           "all_three": int(ok.sum()), "viewpoints": {}}
    for name, v in sorted(scene.viewpoint_cells.items()):
        v = np.asarray(v)
        try:
            path, _ = plan_task("risk_aware_default", scene, None, scene.start_cell, tuple(v))
            contacts = int(risk.path_features(ctx, np.asarray(path))[-1, risk.FEATURE_NAMES.index("tether_contacts")])
        except NoPathError:
            contacts = None
        row = {"world": scene.cell_centre(v).round(3).tolist(), "anchor_sight": sees(ctx.tether_grid, ctx.anchor, v),
               "camera_visibility": float(ctx.visibility[tuple(v)]), "poi_sight": sees(ctx.tether_grid, v, poi, a.poi_offset),
               "hand_set_route_contacts": contacts, "nearest_all_three": None}
        if ok.any():
            d = np.linalg.norm(cells[ok] - v, axis=1) * res
            j = int(np.argmin(d))
            row["nearest_all_three"] = {"world": scene.cell_centre(cells[ok][j]).round(3).tolist(), "metres": float(d[j])}
        out["viewpoints"][name] = row
    return out


if __name__ == "__main__":
    from training.log import run_cli

    run_cli(lambda: print(json.dumps(main())))
