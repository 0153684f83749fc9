"""Compiled exact tether-aware label search (private).

A label is (cell, incoming move, tether id); tether ids number the distinct contact
sequences met so far (``sid``). Future risk depends only on these three (the taut tether's
next state is a function of its contacts, its position and the next cell), so labels with
equal triples merge and Dijkstra on them is exact.

Most moves leave the contacts unchanged: that happens exactly when ``risk.TautTether.step``
neither unwraps (the triangle (previous fixed point, last contact, new cell) is not free)
nor wraps (the last fixed point sees the new cell). The compiled loop decides this with
the same compiled line-of-sight tests as ``risk.grid`` (lazily, once per (sid, cell)), and
reads the traverse cost of (sid, cell) from a per-sid row. Only a move that changes the
contacts calls back into Python (``numba.objmode``), once per (sid, from, to), or once per
(sid, to) when the step only unwraps (unwrapping does not depend on where the UAV came
from): the shared memoising ``TautTether.step`` computes the new contacts, interned.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit, objmode, types
from numba.typed import Dict, List

from risk.grid import _segment_free, _triangle_free

from ._core import CHECK_EVERY, _heap_pop, _sift_up, clock

__all__ = ["exact_tether_dijkstra", "cost_to_go_bound", "ACTIVE"]

# The Python side of the search in progress (one at a time; see planners.exact_tether).
ACTIVE: list = []


def _resolve(sid: int, u: int, v: int):
    return ACTIVE[-1].resolve(sid, u, v)


@njit(cache=True)
def _grow(a, n):
    out = np.empty(n, a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True)
def exact_tether_dijkstra(free, offsets, loc, act, occ3, cells, step, start, goal,
                          tcost0, last0, prev0, ncont0, max_labels, h, mclass, fidx, jcost0, deadline):
    """Label-setting A* (``h`` = consistent lower bound of the cost to go, 0 = Dijkstra); returns (status, goal label, parent, cell, cost, expansions, labels, sids).

    Entering cell v by move j after move p, with contacts sid, costs ``loc[v] + act[p, j] +
    tcost[sid][v] + jcost[sid][fidx[v] * M + mclass[p, j]]``: the joint elements' share,
    over free cells only (``fidx``: padded cell -> index among the free cells) and M motion
    classes; all zero without joint elements.

    status 0 = goal reached, 1 = unreachable, 2 = more than ``max_labels`` labels,
    3 = past ``deadline`` (a ``time.perf_counter()`` value; ``inf``: none).
    """
    C = offsets.shape[0]
    B = C + 1
    n = free.shape[0]
    M = jcost0.shape[0] // max(1, int(free.sum()))
    SMAX = 1 << 20
    # per tether id
    tcost = List()
    stay = List()
    last = List()
    prev = List()
    ncont = List()
    jcost = List()
    tcost.append(tcost0)
    jcost.append(jcost0)
    stay.append(np.zeros(n, np.int8))
    last.append(last0)
    prev.append(prev0)
    ncont.append(ncont0)
    trans = Dict.empty(key_type=types.int64, value_type=types.int64)
    trans_v = Dict.empty(key_type=types.int64, value_type=types.int64)  # (sid, to): pure unwraps
    keymap = Dict.empty(key_type=types.int64, value_type=types.int64)
    cap = 1 << 16
    l_cost = np.empty(cap)
    l_f = np.empty(cap)
    l_tie = np.empty(cap, np.int64)
    l_parent = np.empty(cap, np.int64)
    l_cell = np.empty(cap, np.int64)
    l_code = np.empty(cap, np.int64)
    l_sid = np.empty(cap, np.int64)
    l_pos = np.empty(cap, np.int64)
    l_done = np.zeros(cap, np.bool_)
    heap = np.empty(cap, np.int64)
    # start label
    l_cost[0] = 0.0
    l_f[0] = h[start]
    l_tie[0] = 0
    l_parent[0] = -1
    l_cell[0] = start
    l_code[0] = C
    l_sid[0] = 0
    l_pos[0] = 0
    heap[0] = 0
    keymap[(start * B + C) * SMAX] = 0
    nlab = 1
    size = 1
    counter = 1
    expansions = 0
    check = deadline < np.inf
    while size > 0:
        if check and (expansions & (CHECK_EVERY - 1)) == 0 and clock() > deadline:
            return 3, -1, l_parent[:nlab], l_cell[:nlab], np.inf, expansions, nlab, len(tcost)
        lab, size = _heap_pop(heap, l_pos, l_f, l_tie, size, -1)
        l_done[lab] = True
        expansions += 1
        u = l_cell[lab]
        if u == goal:
            return 0, lab, l_parent[:nlab], l_cell[:nlab], l_cost[lab], expansions, nlab, len(tcost)
        sid = l_sid[lab]
        pm = l_code[lab]
        cu = l_cost[lab]
        for j in range(C):
            v = u + offsets[j]
            if not free[v]:
                continue
            # tether id after the move
            s = stay[sid][v]
            if s == 0:
                s = 1
                if ncont[sid] > 0 and _triangle_free(occ3, prev[sid], last[sid], cells[v], step):
                    s = 2
                elif not _segment_free(occ3, last[sid], cells[v], step):
                    s = 2
                stay[sid][v] = s
            nsid = sid
            if s == 2:
                tk = (sid * n + u) * n + v
                tv = sid * n + v
                if tv in trans_v:
                    nsid = trans_v[tv]
                elif tk in trans:
                    nsid = trans[tk]
                else:
                    with objmode(nsid="int64", isnew="boolean", row="float64[::1]", jrow="float64[::1]",
                                 la="float64[::1]", pr="float64[::1]", nc="int64", indep="boolean",
                                 now="float64"):
                        nsid, isnew, row, jrow, la, pr, nc, indep = _resolve(sid, u, v)
                        now = time.perf_counter()
                    if now > deadline:
                        return 3, -1, l_parent[:nlab], l_cell[:nlab], np.inf, expansions, nlab, len(tcost)
                    if isnew:
                        tcost.append(row)
                        jcost.append(jrow)
                        stay.append(np.zeros(n, np.int8))
                        last.append(la)
                        prev.append(pr)
                        ncont.append(nc)
                    if indep:
                        trans_v[tv] = nsid
                    else:
                        trans[tk] = nsid
            nd = cu + loc[v] + act[pm, j] + tcost[nsid][v] + jcost[nsid][fidx[v] * M + mclass[pm, j]]
            key = ((v * B + j) * SMAX) + nsid
            if key in keymap:
                t = keymap[key]
                if l_done[t] or nd >= l_cost[t]:
                    continue
            else:
                if nlab >= max_labels:
                    return 2, -1, l_parent[:nlab], l_cell[:nlab], np.inf, expansions, nlab, len(tcost)
                if nlab == cap:
                    cap *= 2
                    l_cost = _grow(l_cost, cap)
                    l_f = _grow(l_f, cap)
                    l_tie = _grow(l_tie, cap)
                    l_parent = _grow(l_parent, cap)
                    l_cell = _grow(l_cell, cap)
                    l_code = _grow(l_code, cap)
                    l_sid = _grow(l_sid, cap)
                    l_pos = _grow(l_pos, cap)
                    l_done = _grow(l_done, cap)
                    heap = _grow(heap, cap)
                t = nlab
                nlab += 1
                keymap[key] = t
                l_cell[t] = v
                l_code[t] = j
                l_sid[t] = nsid
                l_done[t] = False
                l_pos[t] = -1
            l_cost[t] = nd
            l_f[t] = nd + h[v]
            l_parent[t] = lab
            counter += 1
            l_tie[t] = counter
            if l_pos[t] < 0:
                heap[size] = t
                l_pos[t] = size
                size += 1
            _sift_up(heap, l_pos, l_f, l_tie, l_pos[t])
    return 1, -1, l_parent[:nlab], l_cell[:nlab], np.inf, expansions, nlab, len(tcost)


@njit(cache=True)
def cost_to_go_bound(free, offsets, node, move_min, goal):
    """Exact cost to go to ``goal`` on the relaxed cell graph (entering v by move j costs
    ``node[v] + move_min[j]``), by Dijkstra backwards from the goal: a consistent A* bound
    whenever the true cost of that step is never lower. Moves come in opposite pairs."""
    n = free.shape[0]
    C = offsets.shape[0]
    dist = np.full(n, np.inf)
    tie = np.zeros(n, np.int64)
    pos = np.full(n, -1, np.int64)
    heap = np.empty(n, np.int64)
    dist[goal] = 0.0
    heap[0] = goal
    pos[goal] = 0
    size = 1
    counter = 0
    while size > 0:
        v, size = _heap_pop(heap, pos, dist, tie, size, -2)
        for j in range(C):
            u = v - offsets[j]  # u --move j--> v
            if not free[u] or pos[u] == -2:
                continue
            nd = dist[v] + node[v] + move_min[j]
            if nd < dist[u]:
                dist[u] = nd
                counter += 1
                tie[u] = counter
                if pos[u] < 0:
                    heap[size] = u
                    pos[u] = size
                    size += 1
                _sift_up(heap, pos, dist, tie, pos[u])
    return dist
