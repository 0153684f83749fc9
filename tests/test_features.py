"""The six features (and the free width) on hand-made grids with known answers."""

from itertools import product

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
from risk.features import free_width_column, free_width_field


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


def test_context_visibility_sees_past_the_uavs_grown_obstacles():
    """The camera's lines of sight are blocked by the obstacles (``tether_grid``), not by the
    obstacles grown by the UAV's radius (``grid``): a sight line that grazes a post is clear,
    though the UAV could not fly the cells beside the post."""
    from risk.features import FeatureContext

    real = np.zeros((11, 11), bool)
    real[5, 4] = True  # a post beside the row y = 5
    grown = real.copy()
    grown[4:7, 3:6] = True  # the post grown by one cell for the UAV
    ctx = FeatureContext(OccupancyGrid(grown), camera=(0, 5), tether_grid=OccupancyGrid(real))
    assert visibility_field(OccupancyGrid(grown), camera=(0, 5))[10, 5] == 0.0  # the old test: behind the grown post
    assert ctx.visibility[10, 5] > 0.5  # the line y = 5 clears the post itself
    np.testing.assert_array_equal(ctx.visibility, visibility_field(OccupancyGrid(real), (0, 5)) * ~grown)
    assert ctx.visibility[5, 5] == 0.0  # a cell the UAV cannot occupy has no visibility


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
    # Distance and the action features use the UAV's grid either way (visibility, column 1,
    # sees the obstacles themselves: test_context_visibility_sees_past_the_uavs_grown_obstacles).
    np.testing.assert_allclose(own[:, [0, 2, 3]], uav_only[:, [0, 2, 3]])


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


# -- free width (a seventh locale feature, not one of FEATURE_NAMES) ----------------------------

def _brute_free_width(occ, res, max_range):
    """Per-cell loop: march each of the opposite direction pairs cell by cell (outside = wall)."""
    nd = occ.ndim
    steps = [np.eye(nd, dtype=int)[k] for k in range(nd)]
    steps += [np.array((1, *r)) for r in product((1, -1), repeat=nd - 1)]
    out = np.zeros(occ.shape)
    for idx in np.argwhere(~occ):
        widths = []
        for s in steps:
            w = 0.0
            for d in (s, -s):
                k = 1
                while True:
                    c = idx + k * d
                    if np.any(c < 0) or np.any(c >= occ.shape) or occ[tuple(c)]:
                        break
                    k += 1
                w += min((k - 0.5) * np.linalg.norm(d) * res, max_range)
            widths.append(w)
        out[tuple(idx)] = min(widths)
    return out


def _slab(n_free: int, shape=(12, 15, 15)):
    """A 3-D grid with a slab of ``n_free`` free cells across x (x = 2 .. 2 + n_free - 1)
    between two walls, open in y and z up to the grid edge."""
    occ = np.ones(shape, bool)
    occ[2 : 2 + n_free] = False
    return occ


@pytest.mark.parametrize("shape", [(9, 7), (7, 6, 5)])
def test_free_width_against_brute_force(shape):
    rng = np.random.default_rng(3 + len(shape))
    occ = rng.random(shape) < 0.15
    for res, max_range in ((0.25, 2.0), (0.5, 0.8)):
        w = free_width_field(OccupancyGrid(occ, resolution=res), max_range=max_range)
        np.testing.assert_allclose(w, _brute_free_width(occ, res, max_range), atol=1e-12)


@pytest.mark.parametrize("n_free", [1, 2, 3, 5])
def test_free_width_of_a_corridor_is_its_width(n_free):
    """Between two walls n cells apart every free cell reads n * resolution: the half cells
    to the two wall faces add up, wherever the cell sits across the corridor (away from the
    grid's edges in y and z, which count as walls too)."""
    g = OccupancyGrid(_slab(n_free), resolution=0.25)
    w = free_width_field(g, max_range=10.0)[2 : 2 + n_free, 5:10, 5:10]
    np.testing.assert_allclose(w, n_free * 0.25)


def test_free_width_grows_with_the_corridor():
    widths = [free_width_field(OccupancyGrid(_slab(n), resolution=0.25))[2, 7, 7] for n in (1, 2, 3, 4)]
    assert all(a < b for a, b in zip(widths, widths[1:]))


def test_free_width_in_open_space_reaches_the_cap():
    """Nothing within max_range in any direction (the grid edge counts as a wall, 1.375 m
    away on the axes): both sides of every pair are capped."""
    g = OccupancyGrid(np.zeros((11, 11, 11), bool), resolution=0.25)
    assert free_width_field(g, max_range=1.0)[5, 5, 5] == pytest.approx(2.0)
    # The grid edge is a wall: a border cell of the open grid is one cell wide across it.
    assert free_width_field(g, max_range=1.0)[0, 5, 5] == pytest.approx(0.125 + 1.0)


@pytest.mark.parametrize("diag", [(1, 1, 1), (1, 1, -1), (1, -1, 1), (1, -1, -1)])
def test_free_width_sees_a_gap_across_a_body_diagonal(diag):
    """Two obstacle cells on one body diagonal, 2 steps either side of the centre, all axes
    open: only that diagonal pair sees them, and it sets the width to 2 * 1.5 * sqrt(3) *
    resolution (the simulator's 4 diagonal ray pairs are the same 4 directions)."""
    c, d, res = np.array([7, 7, 7]), np.array(diag), 0.25
    occ = np.zeros((15, 15, 15), bool)
    occ[tuple(c + 2 * d)] = occ[tuple(c - 2 * d)] = True
    g = OccupancyGrid(occ, resolution=res)
    w = free_width_field(g, max_range=5.0)[tuple(c)]
    assert w == pytest.approx(2 * 1.5 * np.sqrt(3) * res)
    open_w = free_width_field(OccupancyGrid(np.zeros_like(occ), resolution=res), max_range=5.0)[tuple(c)]
    assert open_w == pytest.approx(2 * 7.5 * res)  # the axes to the grid edge: 1.875 m a side
    assert w < open_w


def test_free_width_2d_diagonal():
    occ = np.zeros((9, 9), bool)
    occ[2, 6] = occ[6, 2] = True  # on the (1, -1) diagonal through (4, 4)
    w = free_width_field(OccupancyGrid(occ, resolution=0.5), max_range=5.0)
    assert w[4, 4] == pytest.approx(2 * 1.5 * np.sqrt(2) * 0.5)


def test_free_width_occupied_cells_shape_and_dtype():
    rng = np.random.default_rng(0)
    for shape in ((6, 5), (5, 4, 3)):
        occ = rng.random(shape) < 0.3
        g = OccupancyGrid(occ, resolution=0.25)
        w = free_width_field(g)
        assert w.shape == g.shape and w.dtype == np.float64
        assert np.all(w[occ] == 0.0)
        assert np.all((w[~occ] >= 0.25) & (w[~occ] <= 4.0))


def test_free_width_context_and_column():
    g = OccupancyGrid(_slab(3), resolution=0.25)
    ctx = FeatureContext(g, anchor=(3, 7, 7))
    assert ctx.free_width is ctx.free_width  # computed once
    np.testing.assert_array_equal(ctx.free_width, free_width_field(g))
    assert "free_width" not in FEATURE_NAMES  # the paper's six stay six
    path = [(2, 7, 7), (3, 8, 7), (4, 8, 8), (4, 3, 8)]  # any distance between states
    col = free_width_column(ctx, path)
    assert col.shape == (4,)
    np.testing.assert_allclose(col, ctx.free_width[tuple(np.array(path).T)])
    with pytest.raises(ValueError, match="occupied"):
        free_width_column(ctx, [(2, 7, 7), (1, 7, 7)])
    with pytest.raises(ValueError, match="repeats"):
        free_width_column(ctx, [(2, 7, 7), (2, 7, 7)])


@pytest.mark.parametrize("bad", [0.0, -1.0, np.inf, np.nan])
def test_free_width_bad_range(bad):
    with pytest.raises(ValueError, match="max_range must be a positive number of metres"):
        free_width_field(OccupancyGrid(np.zeros((3, 3), bool)), max_range=bad)
