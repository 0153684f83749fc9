"""Compiled Dijkstra over directional components (private; the planners' hot loop).

Minimising Eq. 3, ``1 - prod_i prod_k (1 - r_k)``, is minimising
``sum_i sum_k -log(1 - r_k)``. For locale and action elements the term of state s_i
depends only on (s_{i-2}, s_{i-1}, s_i), so it is an edge weight between *directional
components* (cell, incoming move) (Sec. IV.B): plain Dijkstra on that graph is exact and
needs no re-evaluation of the backtracked path (what Alg. 1 lines 7-9 do).

Layout: cells are indices into the padded flat grid of :class:`planners._problem.Problem`;
component ``c = cell * B + code``. With look-back n >= 2 (Sec. IV.D), ``B = (C+1)^(n-1)``
and ``code`` holds the last n-1 moves in base C+1 (digit ``C`` = none, before the start;
the last move is ``code % (C+1)``): for n = 2 that is the paper's (cell, incoming move).
``B = 1`` is a plain cell graph (the non-directional baselines), reading row ``C`` of the
move-cost table. The heap is an indexed binary heap with decrease-key;
ties are broken by a counter, the order in which components were last improved.

Time limit: nopython code cannot read a clock, so every ``CHECK_EVERY`` (4096) expansions
the loop reads ``time.perf_counter()`` in a ``numba.objmode`` block (:func:`clock`, a few
microseconds: the GIL and boxing) and stops once it passed ``deadline``. Without a limit
(``deadline = inf``) the clock is never read; with one, the hot loop pays one integer test
per expansion and the clock ~0.1 % of its time (no difference measurable on a 1.3 M
expansion search). A timeout is seen within 4096 expansions: ~3 ms on an 8-connected 2D
grid (~1.3 M expansions/s), ~15 ms 26-connected 3D (~0.3 M/s). Batches of a bounded
number of expansions would need the heap to survive between calls; one clock read per
batch-sized stride gives the same bound without that.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit, objmode

__all__ = ["directional_dijkstra", "backtrack", "clock", "CHECK_EVERY", "TIMED_OUT"]

CHECK_EVERY = 4096  # expansions between two reads of the clock (a power of two)
TIMED_OUT = -2  # ``found`` of a search stopped by its deadline


@njit(cache=True)
def clock():
    """``time.perf_counter()`` from compiled code (an objmode block)."""
    with objmode(now="float64"):
        now = time.perf_counter()
    return now


@njit(cache=True, inline="always")
def _less(a, b, dist, tie):
    return dist[a] < dist[b] or (dist[a] == dist[b] and tie[a] < tie[b])


@njit(cache=True, inline="always")
def _sift_up(heap, pos, dist, tie, i):
    c = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        q = heap[p]
        if _less(c, q, dist, tie):
            heap[i] = q
            pos[q] = i
            i = p
        else:
            break
    heap[i] = c
    pos[c] = i


@njit(cache=True, inline="always")
def _sift_down(heap, pos, dist, tie, size):
    c = heap[0]
    i = 0
    while True:
        lc = 2 * i + 1
        if lc >= size:
            break
        r = lc + 1
        m = lc
        if r < size and _less(heap[r], heap[lc], dist, tie):
            m = r
        if _less(heap[m], c, dist, tie):
            heap[i] = heap[m]
            pos[heap[i]] = i
            i = m
        else:
            break
    heap[i] = c
    pos[c] = i


@njit(cache=True, inline="always")
def _heap_pop(heap, pos, dist, tie, size, popped):
    """Remove the minimum; marks it with position ``popped``; returns (item, new size)."""
    top = heap[0]
    size -= 1
    pos[top] = popped
    if size > 0:
        heap[0] = heap[size]
        pos[heap[0]] = 0
        _sift_down(heap, pos, dist, tie, size)
    return top, size


@njit(cache=True)
def directional_dijkstra(free, offsets, loc, act, B, start, goal, deadline):
    """Dijkstra from ``start``'s "no move" component until a component of ``goal`` is settled.

    Parameters
    ----------
    free : (N,) bool, padded flat viability
    offsets : (C,) int64, flat offset of every move
    loc : (N,) float64, locale cost ``sum_k -log(1 - r_k)`` of reaching each cell
    act : (C+1, C) float64, action cost of move j after previous move p (row C = none)
    B : int, components per cell (C+1 directional, 1 plain)
    start, goal : int, padded flat cells
    deadline : float, ``time.perf_counter()`` value to stop at (``inf``: none)

    Returns
    -------
    found : int, settled goal component, -1 (unreachable) or ``TIMED_OUT`` (-2)
    cost : float, its cost (inf if not found)
    parent : (N*B,) int64, predecessor component (-1 = none)
    expansions, labels : int, settled / created components
    """
    n = free.shape[0]
    C = offsets.shape[0]
    ncomp = n * B
    dist = np.full(ncomp, np.inf)
    tie = np.zeros(ncomp, np.int64)
    parent = np.full(ncomp, -1, np.int64)
    pos = np.full(ncomp, -1, np.int64)
    done = np.zeros(ncomp, np.bool_)
    heap = np.empty(ncomp, np.int64)
    s = start * B + (B - 1)
    dist[s] = 0.0
    heap[0] = s
    pos[s] = 0
    size = 1
    counter = 1
    labels = 1
    expansions = 0
    found = -1
    check = deadline < np.inf
    while size > 0:
        if check and (expansions & (CHECK_EVERY - 1)) == 0 and clock() > deadline:
            found = TIMED_OUT
            break
        c, size = _heap_pop(heap, pos, dist, tie, size, -1)
        done[c] = True
        expansions += 1
        u = c // B
        if u == goal:
            found = c
            break
        code = c - u * B
        pm = C if B == 1 else code % (C + 1)
        dc = dist[c]
        for j in range(C):
            v = u + offsets[j]
            if not free[v]:
                continue
            nc = v * B + ((code * (C + 1) + j) % B if B > 1 else 0)
            if done[nc]:
                continue
            nd = dc + loc[v] + act[pm, j]
            if nd < dist[nc]:
                dist[nc] = nd
                parent[nc] = c
                counter += 1
                tie[nc] = counter
                if pos[nc] < 0:
                    labels += 1
                    heap[size] = nc
                    pos[nc] = size
                    size += 1
                _sift_up(heap, pos, dist, tie, pos[nc])
    cost = dist[found] if found >= 0 else np.inf
    return found, cost, parent, expansions, labels


@njit(cache=True)
def backtrack(parent, comp, B):
    """Padded flat cells s_0..s_n of the path ending in component ``comp``."""
    n = 0
    c = comp
    while c >= 0:
        n += 1
        c = parent[c]
    out = np.empty(n, np.int64)
    c = comp
    for i in range(n - 1, -1, -1):
        out[i] = c // B
        c = parent[c]
    return out
