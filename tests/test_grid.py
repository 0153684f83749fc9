"""Workspace tessellation: grid, moves, feasibility, line of sight."""

import numpy as np
import pytest

from risk import OccupancyGrid, as_grid, neighbour_moves


@pytest.mark.parametrize("ndim,c", [(2, 4), (2, 8), (3, 6), (3, 18), (3, 26)])
def test_neighbour_moves_count_and_uniqueness(ndim, c):
    m = neighbour_moves(ndim, c)
    assert m.shape == (c, ndim)
    assert len({tuple(r) for r in m}) == c
    assert not np.any(np.all(m == 0, axis=1))
    assert np.abs(m).max() == 1


@pytest.mark.parametrize("ndim,c", [(2, 6), (3, 8), (2, 26), (4, 8), (3, 0)])
def test_bad_connectivity(ndim, c):
    with pytest.raises(ValueError, match="connectivity|2D or 3D"):
        neighbour_moves(ndim, c)


def test_grid_validation():
    with pytest.raises(ValueError, match="2D or 3D"):
        OccupancyGrid(np.zeros(5, bool))
    with pytest.raises(ValueError, match="resolution"):
        OccupancyGrid(np.zeros((3, 3), bool), resolution=0)
    with pytest.raises(ValueError, match="origin"):
        OccupancyGrid(np.zeros((3, 3), bool), origin=(0, 0, 0))
    with pytest.raises(ValueError, match="boolean"):
        OccupancyGrid(np.full((3, 3), 2))


def test_world_cell_round_trip():
    g = OccupancyGrid(np.zeros((4, 5, 6), bool), resolution=0.25, origin=(1.0, -2.0, 0.5))
    w = g.cell_to_world((2, 3, 4))
    np.testing.assert_allclose(w, [1.0 + 2.5 * 0.25, -2.0 + 3.5 * 0.25, 0.5 + 4.5 * 0.25])
    assert g.world_to_index(w) == (2, 3, 4)
    np.testing.assert_allclose(g.world_to_cell(w), [2, 3, 4])


def test_viable_neighbours_and_cells():
    occ = np.zeros((3, 3), bool)
    occ[1, 1] = True
    g = as_grid(occ)
    assert g.is_viable((0, 0)) and not g.is_viable((1, 1)) and not g.is_viable((3, 0))
    assert len(g.neighbours((0, 1), 8)) == 4  # (0,0),(0,2),(1,0),(1,2); (1,1) occupied
    with pytest.raises(ValueError, match="outside"):
        g.check_cell((5, 0))
    with pytest.raises(ValueError, match="occupied"):
        g.check_cell((1, 1))
    with pytest.raises(ValueError, match="integer"):
        g.check_cell((0.5, 1))


def test_check_path():
    occ = np.zeros((4, 4), bool)
    occ[2, 2] = True
    g = OccupancyGrid(occ, resolution=0.5)
    p = g.check_path([(0, 0), (1, 1), (1, 2)])
    assert p.dtype == np.int64 and p.shape == (3, 2)
    with pytest.raises(ValueError, match="states 0 and 1"):
        g.check_path([(0, 0), (2, 0)])
    with pytest.raises(ValueError, match="state 1 .*occupied"):
        g.check_path([(1, 1), (2, 2)])
    with pytest.raises(ValueError, match="outside"):
        g.check_path([(0, 0), (-1, 0)])
    with pytest.raises(ValueError, match="repeats"):
        g.check_path([(0, 0), (0, 0)])
    with pytest.raises(ValueError, match="shape"):
        g.check_path([(0, 0, 0)])
    assert g.is_feasible([(0, 0), (2, 0)], r_c=1.0)
    assert not g.is_feasible([(0, 0), (2, 0)])


def _reference_segment_free(occ, a, b, step=0.25):
    n = max(int(np.ceil(np.linalg.norm(b - a) / step)) + 1, 2)
    for t in np.linspace(0, 1, n):
        idx = np.floor(a + t * (b - a) + 0.5).astype(int)
        if np.any(idx < 0) or np.any(idx >= occ.shape) or occ[tuple(idx)]:
            return False
    return True


def test_segment_free_against_reference():
    rng = np.random.default_rng(3)
    occ = rng.random((12, 10, 8)) < 0.04
    g = OccupancyGrid(occ)
    a = rng.uniform(0, 7, size=(300, 3))
    b = rng.uniform(0, 7, size=(300, 3))
    vec = g.segments_free(a, b)
    ref = np.array([_reference_segment_free(occ, x, y) for x, y in zip(a, b)])
    scal = np.array([g.segment_free(x, y) for x, y in zip(a, b)])
    np.testing.assert_array_equal(vec, ref)
    np.testing.assert_array_equal(scal, ref)
    assert 0.1 < vec.mean() < 0.9  # the instance exercises both answers


def test_segment_blocked_by_wall():
    occ = np.zeros((10, 10), bool)
    occ[5, 2:8] = True
    g = OccupancyGrid(occ)
    assert not g.segment_free((0, 5), (9, 5))
    assert g.segment_free((0, 0), (9, 0))
    assert g.segment_free((0, 9), (9, 9))
    assert not g.segment_free((0, 0), (12, 0))  # leaves the grid


def test_triangle_free():
    occ = np.zeros((10, 10), bool)
    occ[5, 5] = True
    g = OccupancyGrid(occ)
    assert not g.triangle_free((0, 0), (9, 3), (3, 9))  # pillar inside
    assert g.triangle_free((0, 0), (9, 0), (9, 3))


def test_viable_mask_matches_is_viable():
    rng = np.random.default_rng(0)
    g = OccupancyGrid(rng.random((4, 5, 3)) < 0.4)
    cells = rng.integers(-2, 7, size=(200, 3))
    np.testing.assert_array_equal(g.viable_mask(cells), [g.is_viable(c) for c in cells])
