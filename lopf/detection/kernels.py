"""Compiled loops over the scan grid (numba): the neighbour candidates, their distances, the mean distance to
the m nearest, and union-find over the links closer than a tolerance. Each is one pass over the ring × column
cells; lopf.detection.neighbours defines what they compute."""

from __future__ import annotations

import numpy as np
from numba import njit

K = 6  # candidates per cell: next and next-but-one along the ring; before / after on the rings 1 and 2 above


@njit(cache=True)
def _row_scan(valid, r, C, before, after):
    """Filled column at or before / at or after each column of row r, wrapping; -1 when the row is empty."""
    last = -1
    for c in range(C):
        if valid[r, c]:
            last = c
    first = -1
    for c in range(C - 1, -1, -1):
        if valid[r, c]:
            first = c
    if last < 0:
        for c in range(C):
            before[c] = -1
            after[c] = -1
        return
    prev = last
    for c in range(C):
        if valid[r, c]:
            prev = c
        before[c] = prev
    nxt = first
    for c in range(C - 1, -1, -1):
        if valid[r, c]:
            nxt = c
        after[c] = nxt


@njit(cache=True)
def candidates(valid, cell_xyz):
    """(K, R*C) candidate cells (-1: none) and distances (inf: none) of every filled cell."""
    R, C = valid.shape
    cand = np.full((K, R * C), -1, dtype=np.int64)
    dist = np.full((K, R * C), np.inf, dtype=np.float32)
    before = np.empty((R, C), dtype=np.int64)
    after = np.empty((R, C), dtype=np.int64)
    for r in range(R):
        _row_scan(valid, r, C, before[r], after[r])
    for r in range(R):
        for c in range(C):
            if not valid[r, c]:
                continue
            here = r * C + c
            n1 = after[r, (c + 1) % C]
            n2 = after[r, (n1 + 1) % C] if n1 >= 0 else -1
            picks = (n1, n2)
            for k in range(2):
                col = picks[k]
                if col >= 0 and col != c:
                    cand[k, here] = r * C + col
            for j in range(2):
                rr = r + 1 + j
                if rr >= R or before[rr, c] < 0:
                    continue
                cand[2 + 2 * j, here] = rr * C + before[rr, c]
                cand[3 + 2 * j, here] = rr * C + after[rr, c]
            for k in range(K):
                o = cand[k, here]
                if o >= 0:
                    dx = cell_xyz[here, 0] - cell_xyz[o, 0]
                    dy = cell_xyz[here, 1] - cell_xyz[o, 1]
                    dz = cell_xyz[here, 2] - cell_xyz[o, 2]
                    dist[k, here] = np.sqrt(dx * dx + dy * dy + dz * dz)
    return cand, dist


@njit(cache=True, inline="always")
def _push(best, count, m, v):
    """Insert v into the ascending best[:count] that keeps the m smallest; the new count."""
    if not np.isfinite(v) or (count == m and v >= best[m - 1]):
        return count
    i = count if count < m else m - 1
    while i > 0 and best[i - 1] > v:
        best[i] = best[i - 1]
        i -= 1
    best[i] = v
    return count + 1 if count < m else m


@njit(cache=True)
def mean_nn(cand, dist, m):
    """(R*C,) mean distance of each cell to its m nearest candidates (inf: none), the links seen both ways."""
    kk, cells = cand.shape
    best = np.empty((cells, m), dtype=np.float32)
    count = np.zeros(cells, dtype=np.int64)
    for k in range(kk):
        for i in range(cells):
            o = cand[k, i]
            if o >= 0:
                d = dist[k, i]
                count[i] = _push(best[i], count[i], m, d)
                count[o] = _push(best[o], count[o], m, d)
    out = np.full(cells, np.inf)
    for i in range(cells):
        if count[i]:
            total = 0.0
            for j in range(count[i]):
                total += best[i, j]
            out[i] = total / count[i]
    return out


@njit(cache=True)
def shared_mean_nn(xyz, shared, home, occupant, cand, m):
    """Mean distance of points that are not their cell's own, to the cell's point and its candidates."""
    kk = cand.shape[0]
    out = np.empty(len(shared))
    best = np.empty(m, dtype=np.float32)
    for s in range(len(shared)):
        p = shared[s]
        count = 0
        for k in range(kk + 1):
            cell = home[s] if k == 0 else cand[k - 1, home[s]]
            if cell >= 0:
                q = occupant[cell]
                d = np.sqrt((xyz[p, 0] - xyz[q, 0]) ** 2 + (xyz[p, 1] - xyz[q, 1]) ** 2 + (xyz[p, 2] - xyz[q, 2]) ** 2)
                count = _push(best, count, m, d)
        total = 0.0
        for j in range(count):
            total += best[j]
        out[s] = total / count if count else np.inf
    return out


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def components(valid_flat, cand, dist, tol_cell):
    """(R*C,) component label of each valid cell (-1 elsewhere), cells joined where closer than the first
    cell's tolerance; labels are 0..n-1 in order of first appearance."""
    kk, cells = cand.shape
    parent = np.arange(cells)
    for k in range(kk):
        for i in range(cells):
            o = cand[k, i]
            if o >= 0 and valid_flat[i] and dist[k, i] < tol_cell[i]:
                a, b = _find(parent, i), _find(parent, o)
                if a != b:
                    parent[max(a, b)] = min(a, b)
    label = np.full(cells, -1, dtype=np.int64)
    root_label = np.full(cells, -1, dtype=np.int64)
    n = 0
    for i in range(cells):
        if valid_flat[i]:
            r = _find(parent, i)
            if root_label[r] < 0:
                root_label[r] = n
                n += 1
            label[i] = root_label[r]
    return label, n


@njit(cache=True)
def join_shared(xyz, shared, home, occupant, cand, cell_label, tol, first_free):
    """Labels of points that are not their cell's own: the nearest point of the cell or its candidates within
    tolerance lends its label; else a new label each."""
    kk = cand.shape[0]
    out = np.empty(len(shared), dtype=np.int64)
    nxt = first_free
    for s in range(len(shared)):
        p = shared[s]
        best, best_d = -1, np.inf
        for k in range(kk + 1):
            cell = home[s] if k == 0 else cand[k - 1, home[s]]
            if cell < 0:
                continue
            q = occupant[cell]
            d = np.sqrt((xyz[p, 0] - xyz[q, 0]) ** 2 + (xyz[p, 1] - xyz[q, 1]) ** 2 + (xyz[p, 2] - xyz[q, 2]) ** 2)
            if d < best_d:
                best, best_d = cell, d
        if best >= 0 and best_d < tol[p] and cell_label[best] >= 0:
            out[s] = cell_label[best]
        else:
            out[s] = nxt
            nxt += 1
    return out
