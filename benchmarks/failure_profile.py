"""Failure rates of controlled path families as one factor varies (95% Wilson CIs).

Each family holds everything but one factor fixed: distance to walls, turn angle, action
length, tether length, tether contacts, visibility; plus the two acceptance checks (a
short straight path in the open middle; a railing-hugging path with sharp turns) and the
reference paths to the two viewpoints (:func:`envs.reference_paths`). The paths are not
hard-coded: each family fixes a move pattern and the feature values it wants (from
``risk.path_features``, never recomputed here), and :func:`place` searches the env's grid
for the first start cell (in index order) where the whole path is free and matches, so a
scene change moves the paths with it. Last line: JSON with the rates.

    python benchmarks/failure_profile.py [--trials 200] [--workers 2] [--viewpoint-trials N]
        [--physics OVERLAY] [--off turbulence wake snags ...] [--detectors loss_of_control ...]

``--physics`` merges a simulator overlay over the scene file; ``--off`` switches stochastic
channels off (:data:`CHANNELS`) and ``--detectors`` chooses the failure detectors, as
``benchmarks/ablation.py`` does in turn.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

import risk
from envs import reference_paths
from envs.config import StairConfig, load_config
from envs.scene import Scene
from envs.trial import TrialRunner
from training.executor import Executor, tick
from training.metrics import wilson_interval

FEATURES = {name: i for i, name in enumerate(risk.FEATURE_NAMES)}


@dataclass(frozen=True)
class Want:
    """Feature bounds a placed path must meet: ``{feature: (lo, hi)}`` over every state
    (``all``) and over the flown states 1.. (``flown``); ``tether_target`` breaks ties."""

    all: tuple[tuple[str, float, float], ...] = ()
    flown: tuple[tuple[str, float, float], ...] = ()
    tether_target: float = 2.0


OPEN = (("distance", 0.7, 9.0), ("visibility", 1.0, 1.0), ("tether_contacts", 0, 0))
"""Open middle: >= 0.7 m (about three cells) to the nearest occupied cell, in full view, no contact."""


def pattern_path(start, moves) -> list[tuple[int, ...]]:
    """Cells visited from ``start`` by the move list ``moves``."""
    path = [tuple(int(v) for v in start)]
    for m in moves:
        path.append(tuple(int(a + b) for a, b in zip(path[-1], m)))
    return path


def _ok(f: np.ndarray, want: Want) -> bool:
    for rows, bounds in ((f, want.all), (f[1:], want.flown)):
        for name, lo, hi in bounds:
            col = rows[:, FEATURES[name]]
            if col.min() < lo - 1e-9 or col.max() > hi + 1e-9:
                return False
    return True


def _cells_ok(ctx, path: list[tuple], want: Want) -> bool:
    """The part of :func:`_ok` that reads per-cell fields (distance, visibility: the values
    ``risk.path_features`` copies from ``ctx``), checked before the path's features are
    computed: a placement it rejects :func:`_ok` rejects too."""
    cells = tuple(np.asarray(path).T)
    for first, bounds in ((0, want.all), (1, want.flown)):
        for name, lo, hi in bounds:
            if name in ("distance", "visibility"):
                col = (ctx.distance if name == "distance" else ctx.visibility)[cells][first:]
                if col.min() < lo - 1e-9 or col.max() > hi + 1e-9:
                    return False
    return True


def place(scene: Scene, patterns: list[list[tuple[int, int, int]]], want: Want | list[Want]) -> list[list[tuple]]:
    """One start cell for all ``patterns`` (move lists) such that every path is free and
    meets its :class:`Want`; among the matches the one whose tether lengths are nearest
    ``tether_target``. Raises RuntimeError when the grid holds no such placement."""
    grid, ctx = scene.grid, scene.feature_context
    wants = want if isinstance(want, list) else [want] * len(patterns)
    best, best_score = None, np.inf
    for start in map(tuple, np.argwhere(grid.viable)):
        paths = [pattern_path(start, m) for m in patterns]
        if not all(grid.is_feasible(p) for p in paths):
            continue
        if not all(_cells_ok(ctx, p, w) for p, w in zip(paths, wants)):
            continue
        score, ok = 0.0, True
        for p, w in zip(paths, wants):
            f = risk.path_features(ctx, p)
            if not _ok(f, w):
                ok = False
                break
            score += abs(f[:, FEATURES["tether_length"]].mean() - w.tether_target)
        if ok and score < best_score:
            best, best_score = paths, score
    if best is None:
        raise RuntimeError(f"no free placement of {patterns} meeting {wants}")
    return best


_FAMILIES: dict[str, dict] = {}


def families(scene: Scene) -> dict[str, list[tuple[str, list]]]:
    """The profile's path families, placed on ``scene``'s grid (placed once per scene
    config in a process: the placement search takes seconds and depends on nothing else)."""
    key = repr(scene.cfg)
    if key not in _FAMILIES:
        _FAMILIES[key] = _families(scene)
    return {k: [(lab, list(p)) for lab, p in v] for k, v in _FAMILIES[key].items()}


def _families(scene: Scene) -> dict[str, list[tuple[str, list]]]:
    X, Y, XY, XYZ = (1, 0, 0), (0, 1, 0), (1, 1, 0), (1, 1, -1)
    fam: dict[str, list[tuple[str, list]]] = {}

    def level(label, moves, want):
        # ``moves``: one move list, or several alternatives tried in order.
        alts = moves if isinstance(moves[0], list) else [moves]
        for m in alts[:-1]:
            try:
                return (label, place(scene, [m], want)[0])
            except RuntimeError:
                pass
        return (label, place(scene, [alts[-1]], want)[0])

    # Distance: a straight 5-state line at constant clearance, in view, no contact.
    rest = (("visibility", 1.0, 1.0), ("tether_contacts", 0, 0))
    fam["distance"] = [
        level(f"d={d:.2f}", [X] * 4 if d > 0.3 else [Y] * 4, Want(all=(("distance", d, hi), *rest)))
        for d, hi in ((0.75, 9.0), (0.5, 0.5), (0.25, 0.25))
    ]
    # Turn: 6 states alternating two diagonal moves of equal length (sqrt2 cells), so only
    # the angle between them changes (4 turns); each level placed in the open.
    turns = {"0deg": (XY, XY), "60deg": (XY, (1, 0, 1)), "120deg": (XY, (-1, 0, 1)), "180deg": (XY, (-1, -1, 0))}
    def zig(a, b, flip_z=False):
        b = (b[0], b[1], -b[2]) if flip_z else b  # climbing or descending: the same angle
        return [a if k % 2 == 0 else b for k in range(5)]

    fam["turn"] = [level(lab, [zig(a, b), zig(a, b, True)], Want(all=OPEN)) for lab, (a, b) in turns.items()]
    # Action length: 5 equal moves of 1, sqrt2, sqrt3 cells from one start in the open.
    lens = {"1cell": X, "sqrt2": XY, "sqrt3": XYZ}
    fam["action_length"] = list(zip(lens, place(scene, [[m] * 4 for m in lens.values()], Want(all=OPEN))))
    # Tether length: a straight 5-state line in the open at increasing tether length.
    fam["tether_length"] = [
        level(f"L={t:.0f}m", [Y] * 4, Want(all=(*OPEN, ("tether_length", t - 0.4, t + 0.4)), tether_target=t))
        for t in (1.0, 2.0, 3.0)
    ]
    # Contacts: a straight 5-state line, away from walls and in the camera's full view, with 0 / 1
    # taut-tether contacts (two contacts only occur next to walls on this grid, which would
    # confound distance; an occluded line would confound visibility, which acts since the ray
    # fix of 2026-12-24: the first c=1 line found then was fully occluded).
    fam["contacts"] = [
        level(f"c={c}", [[Y] * 4, [X] * 4, [(0, 0, -1)] * 4],
              Want(all=(("distance", 0.35, 9.0), ("visibility", 1.0, 1.0), ("tether_contacts", c, c)), tether_target=2.5))
        for c in (0, 1)
    ]
    # Visibility: in full view, partly and fully occluded, away from walls, each with the
    # tether over one obstacle edge. The camera sits off the anchor, so a contact in full
    # view occurs (occlusion with a free tether only next to walls on this grid, which would
    # confound distance); the contact count is held fixed instead.
    fam["visibility"] = [
        level(f"v={lab}", [[Y] * 3, [X] * 3, [(0, 0, -1)] * 3, [(0, -1, 0)] * 3, [(-1, 0, 0)] * 3],
              Want(all=(("distance", 0.35, 9.0), ("visibility", lo, hi), ("tether_contacts", 1, 1)), tether_target=2.2))
        for lab, lo, hi in (("1", 1.0, 1.0), ("0.3-0.6", 0.3, 0.6), ("0", 0.0, 0.0))
    ]
    # Near obstacles: four ways into the same cell N next to a surface ahead (N + a is an
    # occupied cell): a straight face line that stops at N, the same line turning back at N
    # (a face reversal at 0.5 m/s), a diagonal line turning back at N (the turn family's
    # 180 degrees, 0.71 m/s), and a line of sqrt3-cell moves that stops at N (0.87 m/s). The
    # surface is where an overshoot goes: what turning back and flying faster do there.
    fam["near_obstacle"] = near_wall(scene)
    fam["checks"] = [
        level("short_straight_open", [Y] * 4, Want(all=OPEN)),
        ("railing_sharp_turns", railing_zigzag(scene)),
    ]
    return fam


def near_wall(scene: Scene, tether_target: float = 2.0) -> list[tuple[str, list]]:
    """The near-obstacle family (see :func:`families`): paths ending or turning back at one
    cell N whose horizontal face neighbour N + a is occupied, approached along a (``straight``,
    ``reversal``), along the horizontal diagonal a + b (``reversal_diag``, b horizontal across
    a) or along a + b + c (``sqrt3``, c vertical). Every lattice move takes ``move_time``, so
    each path closes on the wall at one cell per move; the diagonals share the tilt-limited
    horizontal acceleration between two axes, so they have less of it to brake with. Every path
    feasible, in full view and with the taut tether free, the first three states at least
    0.45 m from the nearest occupied cell; among the placements the one whose
    tether lengths are nearest ``tether_target`` [m]."""
    grid, ctx = scene.grid, scene.feature_context
    occ = grid.occupied
    faces = [tuple(int(v) for v in row) for row in np.vstack([np.eye(3, dtype=int), -np.eye(3, dtype=int)])]
    want = Want(flown=(("visibility", 1.0, 1.0), ("tether_contacts", 0, 0)))
    best, best_score = None, np.inf
    for n in map(tuple, np.argwhere(grid.viable)):
        for a in faces:
            if a[2] != 0:
                continue  # the surface ahead is a wall or a rail: horizontally the vehicle is tilt-limited
            ahead = tuple(x + y for x, y in zip(n, a))
            if not grid.in_bounds(ahead) or not occ[ahead]:
                continue
            side = [f for f in faces if np.dot(f, a) == 0 and f[2] == 0]  # horizontal, across a
            for b in side:
                for c in ((0, 0, 1), (0, 0, -1)):
                    e = tuple(x + y for x, y in zip(a, b))
                    d = tuple(x + y + z for x, y, z in zip(a, b, c))
                    back_a, back_e = tuple(-v for v in a), tuple(-v for v in e)
                    plans = [(a, [a] * 4), (a, [a] * 4 + [back_a] * 2), (e, [e] * 4 + [back_e] * 2), (d, [d] * 4)]
                    paths = [pattern_path(tuple(x - 4 * y for x, y in zip(n, m)), moves) for m, moves in plans]
                    if not all(grid.in_bounds(p[0]) and grid.is_feasible(p) for p in paths):
                        continue
                    feats = [risk.path_features(ctx, p) for p in paths]
                    if not all(_ok(f, want) and f[:3, FEATURES["distance"]].min() >= 0.45 for f in feats):
                        continue  # the first three states away from surfaces: only N's matters
                    score = sum(abs(f[:, FEATURES["tether_length"]].mean() - tether_target) for f in feats)
                    if score < best_score:
                        best, best_score = paths, score
    if best is None:
        raise RuntimeError("no free placement of the near-obstacle family on this grid")
    return list(zip(("straight", "reversal", "reversal_diag", "sqrt3"), best))


def railing_zigzag(scene: Scene) -> list[tuple]:
    """8 states hugging a railing (every state one cell from an occupied cell, the nearest
    box within 0.55 m a railing) with 135-degree turns: back and forth along the rail."""
    grid, ctx = scene.grid, scene.feature_context
    pats = [[(1, 0, 0) if k % 2 == 0 else (-1, s, 0) for k in range(7)] for s in (1, -1)]
    pats += [[(0, 1, 0) if k % 2 == 0 else (s, -1, 0) for k in range(7)] for s in (1, -1)]
    for start in map(tuple, np.argwhere(grid.viable)):
        for moves in pats:
            p = pattern_path(start, moves)
            if not grid.is_feasible(p):
                continue
            f = risk.path_features(ctx, p)
            if f[:, 0].max() > 0.36:
                continue
            if all(scene.kind_at(grid.cell_to_world(c), 0.55) == "railing" for c in p):
                return p
    raise RuntimeError("no railing-hugging zigzag on this grid")


CHANNELS: dict[str, dict[str, object]] = {
    "turbulence": {"disturbances.turbulence_base": 0.0, "disturbances.turbulence_wall": 0.0,
                   "disturbances.turbulence_gap": 0.0, "disturbances.tether_sway": 0.0},
    "localisation": {"disturbances.loc_noise_base": 0.0, "disturbances.loc_noise_vis": 0.0,
                     "disturbances.loc_noise_range": 0.0, "disturbances.vel_noise": 0.0,
                     "disturbances.loc_latency": 0.0, "disturbances.loc_tether_bias": 0.0},
    "wake": {"wake.fraction": 0.0},
    "snags": {"disturbances.snag_rate": 0.0},
    "cable": {"tether.enabled": False},
}
"""The stochastic channels of the simulator and the settings that switch each off:
confined-flow turbulence (and the gusts' tug on the cable), the vehicle's own wake met again
(envs.wake), localisation noise (camera, tether angle, velocity, and the fix's latency), snags,
and the cable itself (an untethered UAV)."""


def profile_config(physics: str | None = None, off=(), detectors=None) -> StairConfig:
    """The default scene with the simulator overlay ``physics``, the channels ``off`` and, if
    given, the failure detectors ``detectors`` switched on (``failure.detectors``; collisions
    and ``stuck`` are always on)."""
    unknown = sorted(set(off) - set(CHANNELS))
    if unknown:
        raise ValueError(f"unknown channel(s) {unknown}; channels are {sorted(CHANNELS)}")
    overrides: dict[str, object] = {}
    for ch in off:
        overrides.update(CHANNELS[ch])
    if detectors is not None:
        overrides["failure.detectors"] = list(detectors)
    return load_config(overlay=physics, **overrides)


def _fly(runner: TrialRunner, jobs: list[tuple[list, int]]) -> list[str | None]:
    """Failure reasons (None: success) of ``(path, seed)`` jobs."""
    out = []
    for path, seed in jobs:
        out.append(runner.fly_path(path, seed).failure_reason)
        tick()
    return out


def main(trials: int = 200, workers: int = 2, viewpoint_trials: int | None = None,
         physics: str | None = None, off=(), quiet: bool = False, only=None, detectors=None) -> dict:
    """Fly every family (or the families in ``only``) ``trials`` times; rates with CIs."""
    cfg = profile_config(physics, off, detectors)
    r = TrialRunner(cfg)
    ctx = r.scene.feature_context
    fams = families(r.scene)
    if only is not None:
        unknown = sorted(set(only) - set(fams) - {"viewpoints"})
        if unknown:
            raise ValueError(f"unknown famil(ies) {unknown}; families are {sorted(fams) + ['viewpoints']}")
        fams = {k: v for k, v in fams.items() if k in only}
        viewpoint_trials = viewpoint_trials if "viewpoints" in only else 0
    cases = [(fam, lab, path) for fam, items in fams.items() for lab, path in items]
    if viewpoint_trials != 0:
        cases += [("viewpoints", k, v) for k, v in reference_paths(r.scene).items()]
    r.close()
    n_of = [viewpoint_trials or trials if fam == "viewpoints" else trials for fam, _, _ in cases]
    jobs = [(path, s) for (_, _, path), n in zip(cases, n_of) for s in range(n)]
    size = max(1, trials // 8)
    chunks = [jobs[lo : lo + size] for lo in range(0, len(jobs), size)]
    reasons: list = [None] * len(jobs)
    with tqdm(total=len(jobs), desc="failure profile" + (f" (off: {', '.join(off)})" if off else ""),
              unit="trial") as bar, Executor(TrialRunner, (cfg,), workers=workers) as ex:
        for i, res in ex.run(_fly, chunks, progress=bar):
            reasons[i * size : i * size + len(res)] = res
    out: dict = {}
    first = np.concatenate([[0], np.cumsum(n_of)])
    for i, (fam, lab, path) in enumerate(cases):
        n = n_of[i]
        rs = reasons[first[i] : first[i] + n]
        k = sum(x is not None for x in rs)
        lo, hi = (float(v) for v in wilson_interval(k, n))
        f = risk.path_features(ctx, path)
        counts = {x: rs.count(x) for x in sorted(set(rs) - {None})}
        if not quiet:
            print(f"{fam:14s} {lab:20s} n={len(path):2d} trials={n} fail={k / n:.3f} [{lo:.3f}, {hi:.3f}] "
              f"min_dist={f[:, 0].min():.2f} min_vis={f[:, 1].min():.2f} max_turn={f[:, 3].max():.2f} "
                  f"max_len={f[:, 2].max():.2f} tether={f[:, 4].mean():.2f} contacts={f[:, 5].max():.0f} {counts} "
                  f"start={path[0]}")
        out.setdefault(fam, {})[lab] = {"rate": round(k / n, 4), "ci95": [round(float(lo), 4), round(float(hi), 4)],
                                        "trials": n, "reasons": counts}
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--viewpoint-trials", type=int, default=None,
                    help="trials per reference path (default --trials; 0 leaves them out)")
    ap.add_argument("--physics", default=None, help="simulator overlay merged over the scene file")
    ap.add_argument("--off", nargs="*", default=(), help=f"channels switched off: {sorted(CHANNELS)}")
    ap.add_argument("--only", nargs="*", default=None, help="families to fly (default all)")
    ap.add_argument("--detectors", nargs="*", default=None,
                    help="failure detectors switched on (default the config's; choose from "
                         "loss_of_control, oscillation, near_collision)")
    a = ap.parse_args()
    try:
        print(json.dumps(main(a.trials, a.workers, a.viewpoint_trials, a.physics, tuple(a.off), only=a.only,
                              detectors=a.detectors)))
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
