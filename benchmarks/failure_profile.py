"""Failure rates of controlled path families as one factor varies (95% Wilson CIs).

Each family holds everything but one factor fixed: distance to walls, turn angle, action
length, tether length, tether contacts, visibility; plus the two acceptance checks (a
short straight path in the open middle; a railing-hugging path with sharp turns). The
feature values printed come from risk.path_features. Last line: JSON with the rates.

    python benchmarks/failure_profile.py [--trials 200] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
from multiprocessing import Pool

import numpy as np

import risk
from envs.trial import TrialRunner


def _line(start, step, n):
    return [tuple(int(v) for v in np.add(start, np.multiply(k, step))) for k in range(n)]


def _zig(start, a, b, n):
    path, cur = [tuple(start)], np.array(start)
    for k in range(n - 1):
        cur = cur + (a if k % 2 == 0 else b)
        path.append(tuple(int(v) for v in cur))
    return path


FAMILIES: dict[str, list[tuple[str, list]]] = {
    "distance": [(f"x={x}", _line((x, 5, 21), (0, 1, 0), 6)) for x in (8, 12, 13, 14)],
    "turn": [
        ("0deg", _line((6, 6, 20), (1, 0, 0), 7)),
        ("45deg", _zig((6, 6, 20), (1, 0, 0), (1, 1, 0), 7)),
        ("90deg", _zig((6, 6, 20), (1, 0, 0), (0, 1, 0), 7)),
        ("135deg", _zig((6, 6, 20), (1, 0, 0), (-1, 1, 0), 7)),
    ],
    "action_length": [
        ("1cell", _line((6, 5, 19), (1, 0, 0), 6)),
        ("sqrt2", _line((6, 5, 19), (1, 1, 0), 6)),
        ("sqrt3", _line((6, 5, 17), (1, 1, 1), 6)),
    ],
    "tether_length": [(f"x={x}", _line((x, 6, 21), (0, 1, 0), 5)) for x in (3, 7, 11)],
    "contacts": [
        ("over_rail", _line((6, 8, 17), (0, 0, -1), 6)),
        ("under_rail", [(2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 18), (6, 8, 17), (7, 8, 16), (8, 8, 15), (8, 8, 14), (8, 8, 13), (8, 8, 12), (8, 8, 11)][5:]),
    ],
    "visibility": [
        ("visible", _line((6, 8, 20), (0, 0, -1), 4)),
        ("occluded", _line((6, 8, 12), (0, 0, -1), 4)),
    ],
    "checks": [
        ("short_straight_open", _line((7, 7, 20), (0, 1, 0), 5)),
        ("railing_sharp_turns", _zig((5, 10, 14), (1, 0, 0), (-1, 0, 0), 8)),
    ],
}
VIEWPOINT_PATHS = {
    "green": [(2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 18), (6, 8, 17), (7, 8, 16), (8, 8, 15), (8, 8, 14), (8, 8, 13), (8, 8, 12), (8, 8, 11), (8, 8, 10)],
    "red": [(2, 8, 18), (3, 8, 18), (4, 8, 18), (5, 8, 18), (6, 8, 17), (7, 8, 16), (8, 8, 15), (8, 8, 14), (8, 7, 13), (8, 6, 12), (8, 5, 11), (8, 4, 10), (8, 3, 10), (8, 2, 9)],
}

_RUNNER: TrialRunner | None = None


def _fly(job):
    global _RUNNER
    if _RUNNER is None:
        _RUNNER = TrialRunner()
    path, seed = job
    rec = _RUNNER.fly_path(path, seed)
    return rec.failure_reason


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (0.0, 1.0)
    ph = k / n
    d = 1 + z * z / n
    c = (ph + z * z / (2 * n)) / d
    h = z * np.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def main(trials: int = 200, workers: int = 2) -> dict:
    r = TrialRunner()
    ctx = r.scene.feature_context
    cases = [(fam, lab, path) for fam, items in FAMILIES.items() for lab, path in items]
    cases += [("viewpoints", k, v) for k, v in VIEWPOINT_PATHS.items()]
    valid = []
    for fam, lab, path in cases:
        try:
            r.grid.check_path(path)
            valid.append((fam, lab, path))
        except ValueError as exc:
            print(f"skipping {fam}/{lab}: {exc}")
    cases = valid
    jobs = [(path, s) for _, _, path in cases for s in range(trials)]
    with Pool(workers) as pool:
        reasons = pool.map(_fly, jobs, chunksize=max(1, trials // 4))
    out: dict = {}
    for i, (fam, lab, path) in enumerate(cases):
        rs = reasons[i * trials : (i + 1) * trials]
        k = sum(x is not None for x in rs)
        lo, hi = wilson(k, trials)
        f = risk.path_features(ctx, path)
        counts = {x: rs.count(x) for x in set(rs) if x is not None}
        print(f"{fam:14s} {lab:22s} n={len(path):2d} fail={k / trials:.3f} [{lo:.3f}, {hi:.3f}] "
              f"min_dist={f[:, 0].min():.2f} min_vis={f[:, 1].min():.2f} max_turn={f[:, 3].max():.2f} "
              f"max_len={f[:, 2].max():.2f} tether={f[-1, 4]:.2f} contacts={f[:, 5].max():.0f} {counts}")
        out.setdefault(fam, {})[lab] = round(k / trials, 4)
    r.close()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    print(json.dumps(main(a.trials, a.workers)))
