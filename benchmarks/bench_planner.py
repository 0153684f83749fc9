"""Planner benchmark: RiskAwarePlanner vs Alg. 1, a 30^3 instance, exact tether mode, scipy,
and the exact tether-aware search on the learned model in both project scenes.

Run ``python benchmarks/bench_planner.py``; the last printed line is one JSON object.
``--model`` (default ``runs/default/model.pt``, the main job's): the learned case plans every
task (viewpoint) of ``configs/staircase.yaml`` and ``configs/stairwell_wide.yaml`` with it
and, beside it, with the hand-set curves (``learned`` in the JSON; target <= 2 s per task,
issue 29). Without that file the case is skipped and the JSON says so.

Why numba for the hot loop: the directional-component Dijkstra needs a decrease-key heap
over (cell, incoming move) and a per-relaxation cost lookup ``loc[v] + act[prev, move]``.
Vectorised numpy cannot express Dijkstra's sequential order; scipy.sparse.csgraph can run
it, but only on a prebuilt line graph with C^2 edges per cell (19 M edges for 30^3 x 26),
whose construction costs more than the search and many times its memory. Numba runs the
same loop on the implicit graph (offsets into a padded flat grid) with no graph build;
``ratio_vs_scipy`` compares the two searches with scipy's build time excluded.
All timings exclude numba compile time: every compiled function is warmed up first.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

import risk
from planners import Algorithm1Planner, RiskAwarePlanner
from planners._problem import Problem

LOCALE_ACTION = ("distance", "visibility", "action_length", "turn")


def grid2d(n: int = 64) -> risk.OccupancyGrid:
    """Square pillars on a regular lattice plus two short wall segments (no noise)."""
    occ = np.zeros((n, n), bool)
    for x in range(5, n - 4, 9):
        for y in range(5, n - 4, 9):
            occ[x : x + 2, y : y + 2] = True
    occ[n // 2 - 1 : n // 2 + 1, n // 4 : n // 2 - 3] = True
    occ[n // 4 : n // 2 - 3, 3 * n // 4 - 1 : 3 * n // 4 + 1] = True
    occ[0, 0] = occ[n - 1, n - 1] = False
    return risk.OccupancyGrid(occ)


def grid3d(n: int = 30) -> risk.OccupancyGrid:
    """Box obstacles: two walls with openings, pillars and horizontal bars (no noise)."""
    occ = np.zeros((n, n, n), bool)
    occ[10, :, :] = True
    occ[10, 3:9, 2:12] = False          # door low on one side
    occ[20, :, :] = True
    occ[20, 20:27, 15:26] = False       # door high on the other side
    for y in (5, 15, 24):
        for z in (0,):
            occ[14:17, y : y + 2, z:] = True  # pillars between the walls
    occ[3:8, 12:14, 18:20] = True       # bars
    occ[23:28, 4:26, 8:10] = True
    occ[:, 6:8, 25:27] = True
    return risk.OccupancyGrid(occ, resolution=1.0)


def timed(fn, repeat: int = 1):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


def line_graph(prob: Problem, loc: np.ndarray, act: np.ndarray):
    """The directional graph as a CSR matrix: node = cell * (C+1) + incoming move (C = none)."""
    C, B = prob.C, prob.C + 1
    free = np.flatnonzero(prob.free_pad)
    rows, cols, vals = [], [], []
    for j in range(C):
        v = free + prob.offsets[j]
        ok = prob.free_pad[v]
        u, v = free[ok], v[ok]
        for pm in range(B):
            rows.append(u * B + pm)
            cols.append(v * B + j)
            vals.append(loc[v] + act[pm, j])
    rows, cols, vals = (np.concatenate(a) for a in (rows, cols, vals))
    n = prob.n_pad * B
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def main(alg1_grid: int = 32) -> dict:
    out: dict = {"note": "numba compile time excluded (all compiled functions warmed up first); "
                         "Alg. 1 uses stop_at_goal=True (stops at the goal, which only helps it); "
                         "Alg. 1 did not finish the 64x64 instance within 5 min (timed out at 300 s), "
                         "so alg1/ours/speedup are on the alg1_grid instance of the same generator; "
                         "ours_seconds_64 is ours on 64x64"}
    g64 = grid2d(64)
    e64 = risk.paper_elements(risk.FeatureContext(g64, camera=(32.5, 32.5), anchor=(0, 0)), names=LOCALE_ACTION)
    p64 = RiskAwarePlanner(g64, e64, 8)
    p64.plan((0, 0), (63, 63))
    _, out["ours_seconds_64"] = timed(lambda: p64.plan((0, 0), (63, 63)), repeat=5)
    # -- 2D: Alg. 1 vs ours --------------------------------------------------------------
    g2 = grid2d(alg1_grid)
    c2 = alg1_grid / 2 + 0.5  # camera in the middle of the map (between cells)
    els2 = risk.paper_elements(risk.FeatureContext(g2, camera=(c2, c2), anchor=(0, 0)), names=LOCALE_ACTION)
    s2, t2 = (0, 0), (alg1_grid - 1, alg1_grid - 1)
    ours2 = RiskAwarePlanner(g2, els2, 8)
    ours2.plan(s2, t2)  # warm-up (compile + per-cell tables)
    p_ours, ours_s = timed(lambda: ours2.plan(s2, t2), repeat=5)
    p_alg1, alg1_s = timed(lambda: Algorithm1Planner(g2, els2, 8, stop_at_goal=True).plan(s2, t2))
    assert abs(p_alg1.risk - p_ours.risk) <= 1e-9, (p_alg1.risk, p_ours.risk)
    ls_alg1, ls_ours = (float(risk.log_survival(p.table).sum()) for p in (p_alg1, p_ours))
    assert abs(ls_alg1 - ls_ours) <= 1e-9, (ls_alg1, ls_ours)
    out.update(alg1_grid=[alg1_grid, alg1_grid], alg1_seconds=alg1_s, ours_seconds=ours_s,
               speedup_vs_algorithm1=alg1_s / ours_s, risk_2d=p_ours.risk)
    print(f"2D {alg1_grid}x{alg1_grid}: Alg. 1 {alg1_s:.2f} s, ours {ours_s * 1e3:.2f} ms, risk {p_ours.risk:.4f}",
          file=sys.stderr)

    # -- 3D 30^3, locale + action ------------------------------------------------------------
    g3 = grid3d()
    ctx3 = risk.FeatureContext(g3, anchor=(1, 1, 1))
    els3 = risk.paper_elements(ctx3)
    la3 = els3[:4]
    s3, t3 = (1, 1, 1), (28, 28, 28)
    ours3 = RiskAwarePlanner(g3, la3, 26)
    ours3.plan(s3, t3)
    p3, s3_sec = timed(lambda: ours3.plan(s3, t3), repeat=3)
    out.update(grid3d_shape=list(g3.shape), grid3d_seconds=s3_sec, grid3d_risk=p3.risk,
               grid3d_expansions=p3.expansions)
    print(f"3D: {s3_sec:.3f} s, {p3.expansions} expansions, risk {p3.risk:.4f}", file=sys.stderr)

    # -- scipy on the prebuilt directional graph ---------------------------------------------
    prob = ours3.problem
    loc, act = prob.locale_cost(prob.locale), prob.action_cost(prob.action)
    G, build_s = timed(lambda: line_graph(prob, loc, act))
    src = prob.flat(s3) * (prob.C + 1) + prob.C
    dist, sc_s = timed(lambda: dijkstra(G, directed=True, indices=src), repeat=2)
    goal_best = dist[prob.flat(t3) * (prob.C + 1) : prob.flat(t3) * (prob.C + 1) + prob.C].min()
    c0 = prob.start_cost(s3)
    assert abs((goal_best + c0) - p3.cost) <= 1e-9, (goal_best + c0, p3.cost)
    out.update(scipy_linegraph_seconds=sc_s, scipy_build_seconds=build_s, scipy_edges=int(G.nnz),
               ratio_vs_scipy=s3_sec / sc_s)
    print(f"scipy: {sc_s:.3f} s (build {build_s:.1f} s, {G.nnz} edges)", file=sys.stderr)

    # -- 3D with the tether elements, exact mode -----------------------------------------------
    st, gt = (1, 1, 1), (12, 13, 4)  # through the first wall's door: the tether wraps its edge once
    exact = RiskAwarePlanner(g3, els3, 26, traverse="exact", max_labels=20_000_000)
    exact.plan((1, 1, 1), (3, 3, 3))  # warm-up
    pe, ex_s = timed(lambda: exact.plan(st, gt))
    out.update(grid3d_traverse_seconds=ex_s, grid3d_traverse_labels=pe.labels,
               grid3d_traverse_contacts=int(pe.table.shape[0] and risk.path_features(ctx3, pe.path)[-1, 5]),
               grid3d_traverse_max_contacts=int(risk.path_features(ctx3, pe.path)[:, 5].max()),
               grid3d_traverse_start_goal=[list(st), list(gt)], grid3d_traverse_risk=pe.risk)
    print(f"exact tether: {ex_s:.2f} s, {pe.labels} labels, risk {pe.risk:.4f}", file=sys.stderr)
    return out


SCENES = ("configs/staircase.yaml", "configs/stairwell_wide.yaml")
LEARNED_TARGET_S = 2.0


def learned_case(model_path: Path, repeat: int = 3, kappa: float = 1.0) -> dict:
    """Exact tether-aware planning time per task [s] (best of ``repeat``, after a warm-up
    plan of each scene) with the learned model, its pessimistic model (``kappa``) and the
    hand-set curves; per task also each path's states and risk (the pessimistic one under
    its own upper model and under the mean model)."""
    import envs
    from envs.config import resolve_config
    from risk.learned import load_model

    if not model_path.is_file():
        return {"skipped": f"no model at {model_path} (run python training/fit_risk.py)"}
    model = load_model(model_path)
    out: dict = {"model": str(model_path), "target_seconds": LEARNED_TARGET_S, "kappa": kappa, "tasks": {}}
    for sc in SCENES:
        scene = envs.Scene(envs.load_config(resolve_config(sc)))
        ctx, conn = scene.feature_context, scene.cfg.grid.connectivity
        for task, goal in scene.viewpoint_cells.items():
            row = {}
            mean_els = model.elements(ctx, goal=goal)
            for kind, els in (("learned", mean_els), ("pessimistic", model.elements(ctx, goal=goal, kappa=kappa)),
                              ("handset", risk.paper_elements(ctx))):
                planner = RiskAwarePlanner(ctx.grid, els, conn, traverse="exact")
                planner.plan(scene.start_cell, goal)  # warm-up: numba's compiled code loaded
                plan, sec = timed(lambda: planner.plan(scene.start_cell, goal), repeat=repeat)
                row.update({f"{kind}_seconds": sec, f"{kind}_risk": plan.risk, f"{kind}_labels": plan.labels,
                            f"{kind}_states": len(plan.path)})
                if kind == "pessimistic":
                    row["pessimistic_risk_mean_model"] = risk.path_risk(risk.risk_table(plan.path, mean_els))
            out["tasks"][f"{Path(sc).stem}:{task}"] = row
            print(f"{Path(sc).stem}:{task}: learned {row['learned_seconds']:.2f} s, "
                  f"hand-set {row['handset_seconds']:.2f} s", file=sys.stderr)
    worst = max(max(r["learned_seconds"], r["pessimistic_seconds"]) for r in out["tasks"].values())
    out.update(learned_max_seconds=worst, meets_target=bool(worst <= LEARNED_TARGET_S),
               ratio_learned_vs_handset_max=max(r["learned_seconds"] / r["handset_seconds"]
                                                for r in out["tasks"].values()))
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alg1-grid", type=int, default=32, help="side of the 2D grid of the Alg. 1 comparison")
    ap.add_argument("--model", type=Path, default=Path("runs/default/model.pt"),
                    help="learned model file of the learned case (default: the main job's)")
    ap.add_argument("--only-learned", action="store_true", help="run only the learned case")
    args = ap.parse_args()
    res = {} if args.only_learned else main(args.alg1_grid)
    res["learned"] = learned_case(args.model)
    print(json.dumps(res))
