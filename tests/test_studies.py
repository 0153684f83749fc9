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
