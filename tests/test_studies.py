"""The studies' own geometry (studies/ are diagnostics; their flights are not tested here)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import risk

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studies"))

from transfer_probe import angle_error  # noqa: E402

from tests.test_tether_bend import _zigzag  # noqa: E402


def test_angle_error_is_the_chord_of_the_first_segments_turn():
    """|a + d u - s| for two vectors of length d from the anchor is the chord 2 d sin(theta / 2),
    theta the angle between the tether's first segment and the straight line to the UAV;
    0 while the tether has no contact; metres through the grid's resolution."""
    occ = np.zeros((12, 12), bool)
    occ[4, 0:8] = True
    occ[8, 4:12] = True
    ctx = risk.FeatureContext(risk.OccupancyGrid(occ, resolution=0.25), anchor=(0.0, 0.0))
    path = np.array(_zigzag())
    err = angle_error(ctx, path)
    states = ctx.tether.run(path)
    assert any(s.n_contacts >= 2 for s in states)
    a = np.zeros(2)
    for e, s in zip(err, states):
        if s.n_contacts == 0:
            assert e == 0.0
            continue
        p, first = np.asarray(s.position, float), np.asarray(s.contacts[0], float)
        d = np.linalg.norm(p - a)
        cos = np.clip(first @ p / (np.linalg.norm(first) * d), -1, 1)
        assert e == pytest.approx(2 * d * np.sin(np.arccos(cos) / 2) * 0.25, abs=1e-9)
    assert err.max() > 0.5  # the zigzag's wraps put the estimate far off


def test_scene_check_sight_lines_and_the_short_stop():
    """studies/scene_check.py's sight line: a wall between two cells blocks it; a target
    inside an obstacle is seen when the line stops short of it, and not when it must reach
    it; cells the UAV can occupy are tabulated with the anchor's and the target's sight."""
    from scene_check import cell_table, sees

    occ = np.zeros((9, 9), bool)
    occ[4, 0:6] = True  # a wall across x = 4 up to y = 5
    occ[8, 8] = True  # the target, in an occupied cell
    grid = risk.OccupancyGrid(occ)
    assert not sees(grid, (2, 2), (6, 2))  # through the wall
    assert sees(grid, (2, 8), (6, 8))  # past its end
    assert not sees(grid, (6, 8), (8, 8))  # into the occupied target
    assert sees(grid, (6, 8), (8, 8), short=1.0)  # up to a cell short of it
    ctx = risk.FeatureContext(grid, camera=(0, 8), anchor=(0, 0))
    cells, tab = cell_table(ctx, (8, 8), 1.0)
    assert len(cells) == int((~occ).sum()) and tab.shape == (len(cells), 3)
    row = {tuple(c): t for c, t in zip(cells, tab)}
    assert row[(2, 2)][0] == 1 and row[(6, 2)][0] == 0  # the anchor sees (2, 2), not behind the wall
    assert row[(6, 6)][1] == 1  # (6, 6) sees the target's neighbourhood
