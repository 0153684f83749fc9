"""Compiled exact tether-aware label search (private).

A label is (cell, incoming move, tether id); tether ids number the distinct contact
sequences met so far (``sid``). Future risk depends only on these three (the taut tether's
next state is a function of its contacts, its position and the next cell), so labels with
equal triples merge and Dijkstra on them is exact.

Most moves leave the contacts unchanged: that happens exactly when ``risk.TautTether.step``
neither unwraps (the triangle (previous fixed point, last contact, new cell) is not free)
nor wraps (the last fixed point sees the new cell). The compiled loop decides this with
the same compiled line-of-sight tests as ``risk.grid`` (lazily, once per (sid, cell)), and
reads the traverse cost of (sid, cell) from a per-sid row. A move that may change the
contacts runs the tether's own compiled step (``risk.tether.tether_step``, the function
``TautTether.step`` calls), once per (sid, from, to), or once per (sid, to) when the step
only unwraps (unwrapping does not depend on where the UAV came from). Only a contact
sequence never met before calls back into Python (``numba.objmode``), for its cost rows.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit, objmode, types
from numba.typed import Dict, List

from risk.grid import _segment_free, _triangle_free
from risk.tether import _find_contact, fixed_bend, tether_step, vertex_angle

from ._core import CHECK_EVERY, _heap_pop, _sift_up, clock

__all__ = ["exact_tether_dijkstra", "cost_to_go_bound", "least_contacts", "bend_row", "ACTIVE"]

_TRIE_KEY = types.UniTuple(types.int64, 4)  # (parent node, contact coordinate codes)

# The Python side of the search in progress (one at a time; see planners.exact_tether).
ACTIVE: list = []


def _new_sid(contacts: np.ndarray, fixed_len: float):
    return ACTIVE[-1].add(contacts, fixed_len)


@njit(cache=True)
def _code(x: float) -> int:
    """Integer key of a contact coordinate: contacts are rounded to 6 decimals
    (``risk.tether``), so equal coordinates and equal codes are the same thing."""
    return int(np.rint(x * 1e6))


@njit(cache=True)
def _trie_node(trie, node_sid, contacts) -> int:
    """Node of the contact sequence ``contacts`` (k, nd) in the trie (made if new)."""
    node = 0
    nd = contacts.shape[1]
    for i in range(contacts.shape[0]):
        key = (node, _code(contacts[i, 0]), _code(contacts[i, 1]), _code(contacts[i, 2]) if nd == 3 else 0)
        if key in trie:
            node = trie[key]
        else:
            trie[key] = len(node_sid)
            node = len(node_sid)
            node_sid.append(-1)
    return node


@njit(cache=True, inline="always")
def _hslot(key, mask):
    """Bucket of ``key`` (>= 0) in an open-addressing table of ``mask + 1`` (a power of two)
    buckets: a 64-bit mix (splitmix64's finaliser), so that keys built from cell indices
    spread over the table."""
    k = np.uint64(key)
    k = (k ^ (k >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    k = (k ^ (k >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    k = k ^ (k >> np.uint64(31))
    return np.int64(k & np.uint64(mask))


@njit(cache=True)
def _map_new(cap):
    """An empty int64 -> int64 map of ``cap`` (a power of two) buckets: (keys, values);
    key -1 marks an empty bucket."""
    return np.full(cap, -1, np.int64), np.empty(cap, np.int64)


@njit(cache=True, inline="always")
def _map_get(keys, vals, key):
    """The value of ``key`` (>= 0), or -1 when absent (linear probing)."""
    mask = keys.shape[0] - 1
    i = _hslot(key, mask)
    while True:
        k = keys[i]
        if k == key:
            return vals[i]
        if k == -1:
            return -1
        i = (i + 1) & mask


@njit(cache=True, inline="always")
def _map_put(keys, vals, key, val):
    """Set ``key`` (>= 0) to ``val``; True when the key is new. The caller keeps the table at
    most half full (:func:`_map_grown`)."""
    mask = keys.shape[0] - 1
    i = _hslot(key, mask)
    while True:
        k = keys[i]
        if k == key:
            vals[i] = val
            return False
        if k == -1:
            keys[i] = key
            vals[i] = val
            return True
        i = (i + 1) & mask


@njit(cache=True)
def _map_grown(keys, vals):
    """The same map in twice as many buckets."""
    nk, nv = _map_new(2 * keys.shape[0])
    for i in range(keys.shape[0]):
        if keys[i] >= 0:
            _map_put(nk, nv, keys[i], vals[i])
    return nk, nv


@njit(cache=True)
def _interp(x, knots, nk):
    """(lo, w) of linear interpolation of ``x`` on ``knots[:nk]``, clamped: the scalar form
    of ``risk.decomposed.interp_weights``, the same operations in the same order."""
    xv = min(max(x, knots[0]), knots[nk - 1])
    if nk == 1:
        return 0, 0.0
    i = 0
    while i < nk and knots[i] <= xv:  # searchsorted(side="right")
        i += 1
    lo = min(max(i - 1, 0), nk - 2)
    w = (xv - knots[lo]) / (knots[lo + 1] - knots[lo])
    return lo, min(max(w, 0.0), 1.0)


@njit(cache=True)
def packed_cost(x, pk_cols, pk_ka, pk_na, pk_kb, pk_nb, pk_tab):
    """Sum of ``-log(1 - r)`` over packed curves and pairs at one state's feature values
    ``x`` (8: the six features, the stop flag, the tether bend). Element p reads column ``pk_cols[p, 0]``
    (and ``pk_cols[p, 1]`` for a pair; -1 for a curve); its hazard is linear (bilinear) on
    ``pk_tab[p]``, as ``risk.decomposed.KnotCurve`` and ``PairFunction`` compute it."""
    total = 0.0
    for p in range(pk_cols.shape[0]):
        la, wa = _interp(x[pk_cols[p, 0]], pk_ka[p], pk_na[p])
        ha = min(la + 1, pk_na[p] - 1)
        if pk_cols[p, 1] < 0:
            h = pk_tab[p, la, 0] * (1.0 - wa) + pk_tab[p, ha, 0] * wa
        else:
            lb, wb = _interp(x[pk_cols[p, 1]], pk_kb[p], pk_nb[p])
            hb = min(lb + 1, pk_nb[p] - 1)
            h = (pk_tab[p, la, lb] * (1 - wa) * (1 - wb) + pk_tab[p, ha, lb] * wa * (1 - wb)
                 + pk_tab[p, la, hb] * (1 - wa) * wb + pk_tab[p, ha, hb] * wa * wb)
        r = min(max(-np.expm1(-h), 0.0), 1.0 - 1e-9)
        total += -np.log1p(-r)
    return total


@njit(cache=True)
def _cell_bend(cells, v, last, prev, ncont, fbend) -> float:
    """Tether bend [rad] with the UAV at padded cell ``v`` for one contact sequence: its
    fixed bend plus the last contact's angle towards the cell (``risk.tether``'s split,
    as ``TautTether.bend`` computes it); 0 without a contact."""
    if ncont == 0:
        return 0.0
    return fbend + vertex_angle(prev, last, cells[v])


@njit(cache=True)
def bend_row(cells, anchor, contacts) -> np.ndarray:
    """(n,) tether bend [rad] at every cell of ``cells`` (n, ndim) for the contact sequence
    ``contacts`` (k, ndim; in order from the anchor)."""
    k = contacts.shape[0]
    out = np.zeros(cells.shape[0])
    if k == 0:
        return out
    fb = fixed_bend(anchor, contacts)
    last = contacts[k - 1]
    prev = anchor if k == 1 else contacts[k - 2]
    for v in range(cells.shape[0]):
        out[v] = _cell_bend(cells, v, last, prev, k, fb)
    return out


@njit(cache=True)
def _lazy_tether_cost(v, cellfeat, cells, last, prev, flen, ncont, fbend, res, pk_cols, pk_ka, pk_na, pk_kb, pk_nb,
                      pk_tab):
    """Packed elements' cost at padded cell ``v`` for one contact sequence: tether length
    [m] = (fixed length + |cell - last fixed point|) * resolution, contacts = ``ncont``,
    bend [rad] = :func:`_cell_bend` (column 7)."""
    x = cellfeat[v].copy()
    d = 0.0
    for k in range(cells.shape[1]):
        e = cells[v, k] - last[k]
        d += e * e
    x[4] = (flen + np.sqrt(d)) * res
    x[5] = float(ncont)
    x[7] = _cell_bend(cells, v, last, prev, ncont, fbend)
    return packed_cost(x, pk_cols, pk_ka, pk_na, pk_kb, pk_nb, pk_tab)


@njit(cache=True)
def _grow(a, n):
    out = np.empty(n, a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True)
def exact_tether_dijkstra(free, offsets, loc, act, occ3, cells, step, start, goal,
                          tcost0, conts0, flen0, anchor, max_contacts, max_labels, h, mclass, fidx, jstat, jcost0,
                          deadline, py_rows, cellfeat, res, pk_cols, pk_ka, pk_na, pk_kb, pk_nb, pk_tab):
    """Label-setting A* (``h`` = consistent lower bound of the cost to go, 0 = Dijkstra); returns (status, goal label, parent, cell, cost, expansions, labels, sids).

    Entering cell v by move j after move p, with contacts sid, costs ``loc[v] + act[p, j] +
    tcost[sid][v] + jstat[fidx[v] * M + mclass[p, j]] + jcost[sid][fidx[v] * M + mclass[p, j]]``:
    ``tcost`` holds the traverse elements and the joint elements that read the tether but
    not the move, ``jstat`` the joint elements that read no tether column (one table for
    every sid), ``jcost`` those that read both (empty when there are none), over free cells
    only (``fidx``: padded cell -> index among the free cells) and M motion classes.

    Elements packed into ``pk_*`` (learned curves and pairs over the tether, see
    :func:`packed_cost`) add their cost at (sid, v) lazily, the first time the search enters
    v with contacts sid, from ``cellfeat`` (n, 8: distance, visibility, -, -, -, -, stop
    flag, - per padded cell) and the sid's tether (length, contacts, bend).

    A move that may change the contacts runs ``risk.tether.tether_step`` here, compiled;
    a contact sequence is interned in a trie keyed on its contacts' coordinates, and only a
    new one calls back into Python (``numba.objmode``) for its cost rows, and only when
    ``py_rows`` (some element is not packed).

    status 0 = goal reached, 1 = unreachable, 2 = more than ``max_labels`` labels,
    3 = past ``deadline`` (a ``time.perf_counter()`` value; ``inf``: none), 4 = more than
    ``max_contacts`` contacts.
    """
    C = offsets.shape[0]
    B = C + 1
    n = free.shape[0]
    M = jstat.shape[0] // max(1, int(free.sum()))
    # per tether id
    tcost = List()
    stay = List()
    last = List()
    prev = List()
    ncont = List()
    jcost = List()
    conts = List()
    flen = List()
    fbend = List()
    trie = Dict.empty(key_type=_TRIE_KEY, value_type=types.int64)
    node_sid = List()
    node_sid.append(-1)  # node 0: no contacts
    m0 = conts0.shape[0]
    tcost.append(tcost0)
    jcost.append(jcost0)
    stay.append(np.zeros(n, np.int8))
    last.append(anchor.copy() if m0 == 0 else conts0[m0 - 1].copy())
    prev.append(anchor.copy() if m0 < 2 else conts0[m0 - 2].copy())
    ncont.append(m0)
    conts.append(conts0)
    flen.append(flen0)
    fbend.append(fixed_bend(anchor, conts0))
    lazy = pk_cols.shape[0] > 0
    tlazy = List()
    tlazy.append(np.full(n if lazy else 0, np.nan))
    zrow = np.zeros(n)
    zj = np.zeros(0)
    node_sid[_trie_node(trie, node_sid, conts0)] = 0
    # contact changes already worked out: (sid, from, to) -> sid, and (sid, to) -> sid for a
    # pure unwrap (it holds from every previous cell); open-addressing tables, ntrans entries
    tr_k, tr_v = _map_new(1 << 16)
    tv_k, tv_v = _map_new(1 << 14)
    ntr = 0
    ntv = 0
    # labels of one (cell, incoming move) slot, a chain through l_next (few sids meet in a slot):
    # array lookups, no hashing, in the loop that runs once per neighbour of every expansion
    head = np.full(n * B, -1, np.int64)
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
    l_next = np.empty(cap, np.int64)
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
    l_next[0] = -1
    head[start * B + C] = 0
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
        st = stay[sid]  # the rows of this label's sid, read once per expansion
        s_tc = tcost[sid]
        s_lz = tlazy[sid]
        s_jc = jcost[sid]
        for j in range(C):
            v = u + offsets[j]
            if not free[v]:
                continue
            # tether id after the move
            s = st[v]
            if s == 0:
                s = 1
                if ncont[sid] > 0 and _triangle_free(occ3, prev[sid], last[sid], cells[v], step):
                    s = 2
                elif not _segment_free(occ3, last[sid], cells[v], step):
                    s = 2
                st[v] = s
            nsid = sid
            if s == 2:
                tk = (sid * n + u) * n + v
                tv = sid * n + v
                nsid = _map_get(tv_k, tv_v, tv)
                if nsid < 0:
                    nsid = _map_get(tr_k, tr_v, tk)
                if nsid < 0:
                    newc, nfl, status, swept = tether_step(occ3, anchor, conts[sid], flen[sid], cells[u], cells[v],
                                                           step, max_contacts)
                    if status != 0:
                        return 4, -1, l_parent[:nlab], l_cell[:nlab], np.inf, expansions, nlab, len(tcost)
                    node = _trie_node(trie, node_sid, newc)
                    nsid = node_sid[node]
                    if nsid < 0:
                        row, jrow = zrow, zj  # every element packed: nothing per sequence in Python
                        if py_rows:
                            with objmode(row="float64[::1]", jrow="float64[::1]", now="float64"):
                                row, jrow = _new_sid(newc, nfl)
                                now = time.perf_counter()
                            if now > deadline:
                                return 3, -1, l_parent[:nlab], l_cell[:nlab], np.inf, expansions, nlab, len(tcost)
                        nsid = len(tcost)
                        tlazy.append(np.full(n if lazy else 0, np.nan))
                        node_sid[node] = nsid
                        k = newc.shape[0]
                        tcost.append(row)
                        jcost.append(jrow)
                        stay.append(np.zeros(n, np.int8))
                        last.append(anchor.copy() if k == 0 else newc[k - 1].copy())
                        prev.append(anchor.copy() if k < 2 else newc[k - 2].copy())
                        ncont.append(k)
                        conts.append(newc)
                        flen.append(nfl)
                        fbend.append(fixed_bend(anchor, newc))
                    if swept:
                        _map_put(tr_k, tr_v, tk, nsid)
                        ntr += 1
                        if 2 * ntr > tr_k.shape[0]:
                            tr_k, tr_v = _map_grown(tr_k, tr_v)
                    else:  # a pure unwrap holds for every previous position
                        _map_put(tv_k, tv_v, tv, nsid)
                        ntv += 1
                        if 2 * ntv > tv_k.shape[0]:
                            tv_k, tv_v = _map_grown(tv_k, tv_v)
            if nsid == sid:
                r_tc, r_lz, r_jc = s_tc, s_lz, s_jc
            else:
                r_tc, r_lz, r_jc = tcost[nsid], tlazy[nsid], jcost[nsid]
            q = fidx[v] * M + mclass[pm, j]
            nd = cu + loc[v] + act[pm, j] + r_tc[v] + jstat[q]
            if lazy:
                lz = r_lz[v]
                if lz != lz:  # NaN: first entry into v with these contacts
                    lz = _lazy_tether_cost(v, cellfeat, cells, last[nsid], prev[nsid], flen[nsid], ncont[nsid],
                                           fbend[nsid], res, pk_cols, pk_ka, pk_na, pk_kb, pk_nb, pk_tab)
                    r_lz[v] = lz
                nd += lz
            if r_jc.shape[0]:
                nd += r_jc[q]
            slot = v * B + j
            t = head[slot]
            while t >= 0 and l_sid[t] != nsid:
                t = l_next[t]
            if t >= 0:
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
                    l_next = _grow(l_next, cap)
                    heap = _grow(heap, cap)
                t = nlab
                nlab += 1
                l_next[t] = head[slot]
                head[slot] = t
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


@njit(cache=True)
def least_contacts(occ, anchor, cells, free, offsets, step):
    """Per padded cell, 1.0 where every tether state the search can reach there has at least
    one contact, else 0.0: an A* bound on the contacts, exact by the rules of
    ``risk.tether.tether_step``.

    A state with no contacts at a cell the anchor cannot see (``_segment_free``) arises only
    from a step out of another state with no contacts whose wrap finds no obstacle to catch
    on: unwrapping the last contact needs the triangle (anchor, contact, cell) free, whose
    last edge is the line anchor -> cell, and a wrap that finds its corner adds a contact.
    That step runs ``_find_contact(anchor, sweep_from, cell)`` with ``sweep_from`` the
    previous cell if the anchor sees it, else the anchor. So a hidden cell gets 1 unless that
    call fails from one of its free neighbours (moves ``offsets``): the same compiled calls
    on the same float64 coordinates as the search's.
    """
    n = cells.shape[0]
    out = np.zeros(n)
    sees = np.zeros(n, np.bool_)
    for w in range(n):
        if free[w]:
            sees[w] = _segment_free(occ, anchor, cells[w], step)
    for w in range(n):
        if not free[w] or sees[w]:
            continue
        ok = True
        from_anchor = False  # the sweep from the anchor is the same for every hidden neighbour
        for j in range(offsets.shape[0]):
            u = w - offsets[j]
            if not free[u]:
                continue
            if not sees[u]:
                if from_anchor:
                    continue
                from_anchor = True
                found, _ = _find_contact(occ, anchor, anchor, cells[w], step)
            else:
                found, _ = _find_contact(occ, anchor, cells[u], cells[w], step)
            if not found:
                ok = False
                break
        if ok:
            out[w] = 1.0
    return out
