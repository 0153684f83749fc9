"""The six features on hand-made grids with known answers."""

import numpy as np
import pytest

from risk import (
    FEATURE_NAMES,
    FeatureContext,
    FeatureTracker,
    OccupancyGrid,
    distance_field,
    path_features,
    turn_angle,
    visibility_field,
)


def _brute_distance(occ, res):
    padded = np.pad(occ, 1, constant_values=True)
    obst = np.argwhere(padded) - 1
    out = np.zeros(occ.shape)
    for idx in np.argwhere(~occ):
        out[tuple(idx)] = np.min(np.linalg.norm(obst - idx, axis=1)) * res
    return out


@pytest.mark.parametrize("shape", [(9, 7), (6, 5, 4)])
def test_distance_transform_against_brute_force(shape):
    rng = np.random.default_rng(len(shape))
    occ = rng.random(shape) < 0.12
    g = OccupancyGrid(occ, resolution=0.25)
    np.testing.assert_allclose(distance_field(g), _brute_distance(occ, 0.25), atol=1e-12)


def test_distance_known_values():
    occ = np.zeros((7, 7), bool)
    occ[3, 3] = True
    d = distance_field(OccupancyGrid(occ, resolution=0.5))
    assert d[3, 2] == pytest.approx(0.5)      # next to the pillar
    assert d[2, 2] == pytest.approx(np.sqrt(2) * 0.5)
    assert d[0, 3] == pytest.approx(0.5)      # border: outside counts as obstacle
    assert d[3, 3] == 0


def test_visibility_wall_shadow():
    occ = np.zeros((10, 10), bool)
    occ[5, 3:7] = True  # a wall across x = 5
    g = OccupancyGrid(occ)
    v = visibility_field(g, camera=(1, 5))
    assert v[3, 5] == 1.0          # in front of the wall
    assert v[8, 5] == 0.0          # right behind it: fully occluded
    assert 0.0 < v[8, 8] <= 1.0    # off the shadow's axis
    assert v[5, 4] == 0.0          # occupied
    # partial occlusion at the shadow's edge gives a fraction of the 5 sample points
    edge = v[7, 7]
    assert edge in {0.0, 0.2, 0.4, 0.6, 0.8, 1.0}
    assert np.all((v >= 0) & (v <= 1))


def test_visibility_3d_open_space_is_one():
    g = OccupancyGrid(np.zeros((5, 5, 5), bool))
    v = visibility_field(g, camera=(2, 2, 2))
    assert np.all(v == 1.0)


@pytest.mark.parametrize(
    "a,b,c,angle",
    [
        ((0, 0), (1, 0), (2, 0), 0.0),
        ((0, 0), (1, 0), (2, 1), np.pi / 4),
        ((0, 0), (1, 0), (1, 1), np.pi / 2),
        ((0, 0), (1, 0), (0, 1), 3 * np.pi / 4),
        ((0, 0), (1, 0), (0, 0), np.pi),
        ((0, 0, 0), (1, 1, 0), (2, 1, 1), np.arccos(1 / 2)),
    ],
)
def test_turn_angles(a, b, c, angle):
    assert turn_angle(a, b, c) == pytest.approx(angle)


def test_path_features_columns_and_tracker_agree():
    occ = np.zeros((8, 8), bool)
    occ[4, 4] = True
    g = OccupancyGrid(occ, resolution=0.5)
    ctx = FeatureContext(g, camera=(0, 0), anchor=(0, 0))
    path = [(0, 0), (1, 0), (2, 1), (3, 2), (3, 3)]
    f = path_features(ctx, path)
    assert f.shape == (5, len(FEATURE_NAMES))
    np.testing.assert_allclose(f[:, 2], [0, 0.5, 0.5 * np.sqrt(2), 0.5 * np.sqrt(2), 0.5])
    np.testing.assert_allclose(f[:, 3], [0, 0, np.pi / 4, 0, np.pi / 4], atol=1e-12)
    np.testing.assert_allclose(f[:, 4], np.linalg.norm(np.array(path), axis=1) * 0.5)
    np.testing.assert_array_equal(f[:, 5], 0)
    tr = FeatureTracker(ctx, path[0])
    rows = [tr.features] + [tr.step(c) for c in path[1:]]
    np.testing.assert_allclose(np.array(rows), f)


def test_feature_bad_inputs():
    g = OccupancyGrid(np.zeros((4, 4), bool))
    ctx = FeatureContext(g)
    with pytest.raises(ValueError, match="outside"):
        path_features(ctx, [(0, 0), (0, 4)])
    with pytest.raises(ValueError, match="shape"):
        path_features(ctx, [0, 1])
    with pytest.raises(ValueError, match="camera"):
        visibility_field(g, camera=(0, 0, 0))
    with pytest.raises(ValueError, match="risk.OccupancyGrid"):
        FeatureContext(np.zeros((3, 3), bool))


def _grown_pillar():
    """9x9 grids: the UAV's (pillar grown to a 3x3 block) and the tether's (the bare pillar)."""
    thin = np.zeros((9, 9), bool)
    thin[4, 4] = True
    grown = np.zeros((9, 9), bool)
    grown[3:6, 3:6] = True
    return OccupancyGrid(grown, resolution=0.5), OccupancyGrid(thin, resolution=0.5)


def test_tether_wraps_the_tether_grid_not_the_uav_grid():
    """A line from the anchor that clips the grown pillar but passes clear of the bare one:
    the tether of the UAV's grid bends around the grown block, the tether of its own grid
    stays straight (no contact, straight length)."""
    grown, thin = _grown_pillar()
    path = [(4, 1), (6, 8)]
    uav_only = path_features(FeatureContext(grown, anchor=(4, 0)), path)
    own = path_features(FeatureContext(grown, anchor=(4, 0), tether_grid=thin), path)
    assert uav_only[-1, 5] == 1
    assert own[-1, 5] == 0
    assert own[-1, 4] == pytest.approx(np.hypot(2, 8) * 0.5)
    assert uav_only[-1, 4] > own[-1, 4]
    # The other features use the UAV's grid either way.
    np.testing.assert_allclose(own[:, :4], uav_only[:, :4])


def test_tether_grid_default_and_bad_inputs():
    grown, thin = _grown_pillar()
    assert FeatureContext(grown).tether_grid is grown
    with pytest.raises(ValueError, match="lattice"):
        FeatureContext(grown, tether_grid=OccupancyGrid(np.zeros((9, 8), bool), resolution=0.5))
    with pytest.raises(ValueError, match="lattice"):
        FeatureContext(grown, tether_grid=OccupancyGrid(thin.occupied, resolution=0.25))
    with pytest.raises(ValueError, match=r"occupies 8 cells that grid leaves free \(first \(3, 3\)\)"):
        FeatureContext(thin, tether_grid=grown)
    with pytest.raises(ValueError, match="tether_grid must be a risk.OccupancyGrid"):
        FeatureContext(grown, tether_grid=thin.occupied)
