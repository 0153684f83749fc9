"""Taut tether: wrap around a pillar, unwrap on the way back, incremental state."""

import numpy as np
import pytest

from risk import OccupancyGrid, TautTether


def _pillar():
    occ = np.zeros((12, 12), bool)
    occ[5, 5] = True  # cell spans [4.5, 5.5]^2 in cell coordinates
    return OccupancyGrid(occ, resolution=0.5)


def _around_path():
    # east along y=0, north along x=10: the anchor->UAV line sweeps across the pillar
    return [(i, 0) for i in range(11)] + [(10, j) for j in range(1, 11)]


def test_straight_tether_length():
    g = OccupancyGrid(np.zeros((6, 6), bool), resolution=0.5)
    t = TautTether(g, anchor=(0, 0))
    s = t.run([(0, 0), (1, 1), (2, 2), (3, 3), (3, 4)])[-1]
    assert s.n_contacts == 0
    assert t.length_m(s) == pytest.approx(5 * 0.5)


def test_wrap_around_pillar_gives_one_contact_and_taut_length():
    g = _pillar()
    t = TautTether(g, anchor=(0, 0))
    states = t.run(_around_path())
    counts = [s.n_contacts for s in states]
    assert max(counts) == 1 and counts[-1] == 1
    first = counts.index(1)
    assert _around_path()[first] == (10, 9)  # the line (0,0)-(10,9) crosses the pillar
    end = states[-1]
    corner = np.array([5.5, 4.5])  # the pillar corner the tether bends around
    np.testing.assert_allclose(end.contacts[0], corner, atol=0.05)
    expected = (np.linalg.norm(corner) + np.linalg.norm(np.array([10, 10]) - corner)) * 0.5
    assert t.length_m(end) == pytest.approx(expected, abs=0.05)
    straight = np.linalg.norm([10, 10]) * 0.5
    assert t.length_m(end) > straight


def test_bend_is_the_turn_at_the_contacts():
    g = _pillar()
    t = TautTether(g, anchor=(0, 0))
    states = t.run(_around_path())
    assert t.bend(states[0]) == 0.0 and t.bend(states[10]) == 0.0  # no contact yet
    end = states[-1]
    c = np.asarray(end.contacts[0])
    u, v = c - np.array([0.0, 0.0]), np.array([10.0, 10.0]) - c
    expected = np.arccos(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)))
    assert t.bend(end) == pytest.approx(expected)
    assert 0.05 < t.bend(end) < np.pi / 2
    # flying on north past the pillar wraps the cable further round the same corner
    more = t.step(end, (10, 11))
    assert more.contacts == end.contacts and t.bend(more) > t.bend(end)


def test_flying_back_unwraps_to_zero():
    g = _pillar()
    t = TautTether(g, anchor=(0, 0))
    p = _around_path()
    states = t.run(p + p[::-1][1:])
    assert states[len(p) - 1].n_contacts == 1
    assert states[-1].n_contacts == 0
    assert t.length_m(states[-1]) == pytest.approx(0.0)


def test_winding_does_not_unwrap_on_far_side():
    # Keep circling the pillar: the tether stays wound (a bare line-of-sight unwrap test
    # would release it once the anchor sees the UAV past the pillar's far side).
    g = _pillar()
    t = TautTether(g, anchor=(0, 0))
    p = _around_path() + [(i, 10) for i in range(9, -1, -1)]
    s = t.run(p)[-1]
    assert s.n_contacts == 2
    assert t.length_m(s) > np.linalg.norm([0, 10]) * 0.5 + 1.0


def test_step_is_incremental_and_memoised():
    g = _pillar()
    t = TautTether(g, anchor=(0, 0))
    s0 = t.start((0, 0))
    s1 = t.step(s0, (1, 0))
    assert t.step(s0, (1, 0)) is s1
    assert s1.contacts == () and s1.position == (1, 0)


def test_bad_anchor():
    with pytest.raises(ValueError, match="anchor"):
        TautTether(_pillar(), anchor=(0, 0, 0))
    with pytest.raises(ValueError, match="anchor"):
        TautTether(_pillar(), anchor=(np.nan, 0))
