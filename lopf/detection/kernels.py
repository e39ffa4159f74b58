"""Compiled loops (numba) over a frame's points and its scan grid: the region of interest, the cells of the
scan, the neighbour candidates, their distances, the mean distance to the m nearest, and union-find over the
links closer than a tolerance. Each is one pass over the points or the ring × column cells;
lopf.detection.neighbours defines what they compute."""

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


@njit(cache=True, inline="always")
def _wrap(c, C):
    return c if c < C else c - C


@njit(cache=True, inline="always")
def _cell_candidates(r, c, C, R, before, after, cand):
    """Fill cand[cell] of the filled cell (r, c)."""
    here = r * C + c
    for k in range(K):
        cand[here, k] = -1
    n1 = after[r, _wrap(c + 1, C)]
    if n1 >= 0 and n1 != c:
        cand[here, 0] = r * C + n1
        n2 = after[r, _wrap(n1 + 1, C)]
        if n2 != c:
            cand[here, 1] = r * C + n2
    for j in range(2):
        rr = r + 1 + j
        if rr < R and before[rr, c] >= 0:
            cand[here, 2 + 2 * j] = rr * C + before[rr, c]
            cand[here, 3 + 2 * j] = rr * C + after[rr, c]


@njit(cache=True, inline="always")
def _cell_distances(here, cand, dist, p32, occupant):
    """dist[cell] from cand[cell], in float32."""
    p = occupant[here]
    x, y, z = p32[p, 0], p32[p, 1], p32[p, 2]
    for k in range(K):
        o = cand[here, k]
        if o >= 0:
            q = occupant[o]
            dx = x - p32[q, 0]
            dy = y - p32[q, 1]
            dz = z - p32[q, 2]
            dist[here, k] = np.sqrt(dx * dx + dy * dy + dz * dz)
        else:
            dist[here, k] = np.inf


@njit(cache=True)
def _scans(valid):
    R, C = valid.shape
    before = np.empty((R, C), dtype=np.int64)
    after = np.empty((R, C), dtype=np.int64)
    for r in range(R):
        _row_scan(valid, r, C, before[r], after[r])
    return before, after


@njit(cache=True)
def candidates(valid, p32, occupant):
    """(R*C, K) candidate cells (-1: none; int32) and distances (inf: none; float32) of every filled cell; p32 the
    points' xyz in float32, occupant the point of each cell."""
    R, C = valid.shape
    cand = np.full((R * C, K), -1, dtype=np.int32)
    dist = np.full((R * C, K), np.inf, dtype=np.float32)
    before, after = _scans(valid)
    for r in range(R):
        for c in range(C):
            if valid[r, c]:
                _cell_candidates(r, c, C, R, before, after, cand)
                _cell_distances(r * C + c, cand, dist, p32, occupant)
    return cand, dist


@njit(cache=True)
def update_candidates(valid, p32, occupant, cand, dist):
    """The candidates after cells were emptied (valid, the cells still filled): a cell's candidates stay when
    they are all still filled (nothing between them can have been filled), else they are found again; emptied
    cells lose theirs. In place."""
    R, C = valid.shape
    flat = valid.ravel()
    before, after = _scans(valid)
    for here in range(R * C):
        if not flat[here]:
            for k in range(K):
                cand[here, k] = -1
                dist[here, k] = np.inf
            continue
        for k in range(K):
            o = cand[here, k]
            if o >= 0 and not flat[o]:
                r = here // C
                _cell_candidates(r, here - r * C, C, R, before, after, cand)
                _cell_distances(here, cand, dist, p32, occupant)
                break


@njit(cache=True)
def mean_nn(cand, dist, m):
    """(R*C,) mean distance of each cell to its m nearest candidates (inf: none), the links seen both ways.
    Each distance goes into the ascending m smallest of both cells by a min / max network, without branches:
    which of a cell's distances is smaller cannot be predicted, and mispredicted branches cost more than the
    work."""
    if m == 3:
        best = _smallest3(cand, dist)
    else:
        best = _smallest(cand, dist, m)
    cells = cand.shape[0]
    out = np.full(cells, np.inf)
    for i in range(cells):
        total, count = 0.0, 0
        for j in range(m):
            if best[j, i] < np.inf:
                total += best[j, i]
                count += 1
        if count:
            out[i] = total / count
    return out


@njit(cache=True)
def _smallest3(cand, dist):
    """(3, R*C) the 3 smallest distances of each cell, ascending (inf: none); a cell's own in registers."""
    cells, kk = cand.shape
    b = np.full((3, cells), np.inf, dtype=np.float32)
    for i in range(cells):
        x0, x1, x2 = b[0, i], b[1, i], b[2, i]
        for k in range(kk):
            o = cand[i, k]
            if o >= 0:
                d = dist[i, k]
                x2, x1, x0 = min(x2, max(x1, d)), min(x1, max(x0, d)), min(x0, d)
                y0, y1, y2 = b[0, o], b[1, o], b[2, o]
                b[2, o], b[1, o], b[0, o] = min(y2, max(y1, d)), min(y1, max(y0, d)), min(y0, d)
        b[0, i], b[1, i], b[2, i] = x0, x1, x2
    return b


@njit(cache=True)
def _smallest(cand, dist, m):
    """(m, R*C) the m smallest distances of each cell, ascending (inf: none)."""
    cells, kk = cand.shape
    b = np.full((m, cells), np.inf, dtype=np.float32)
    for i in range(cells):
        for k in range(kk):
            o = cand[i, k]
            if o >= 0:
                d = dist[i, k]
                for j in range(m - 1, 0, -1):
                    b[j, i] = min(b[j, i], max(b[j - 1, i], d))
                    b[j, o] = min(b[j, o], max(b[j - 1, o], d))
                b[0, i] = min(b[0, i], d)
                b[0, o] = min(b[0, o], d)
    return b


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
def shared_mean_nn(xyz, shared, home, occupant, cand, m):
    """Mean distance of points that are not their cell's own, to the cell's point and its candidates."""
    kk = cand.shape[1]
    out = np.empty(len(shared))
    best = np.empty(m, dtype=np.float32)
    for s in range(len(shared)):
        p = shared[s]
        count = 0
        for k in range(kk + 1):
            cell = home[s] if k == 0 else cand[home[s], k - 1]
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
    cells, kk = cand.shape
    parent = np.arange(cells)
    for i in range(cells):
        if not valid_flat[i]:
            continue
        ri, tol = _find(parent, i), tol_cell[i]  # the root of i's tree, kept as its links join others
        for k in range(kk):
            o = cand[i, k]
            if o >= 0 and dist[i, k] < tol:
                ro = _find(parent, o)
                if ro < ri:
                    parent[ri] = ro
                    ri = ro
                elif ro > ri:
                    parent[ro] = ri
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
def point_components(xyz, cell_of_point, occupant, alive, shared, cand, dist, tol):
    """(N,) component label of each point (-1: not alive): the cells' components with each cell's tolerance
    that of its point, then the points that are not their cell's own joined as join_shared does."""
    cells = len(occupant)
    valid = np.zeros(cells, dtype=np.bool_)
    tol_cell = np.zeros(cells)
    for c in range(cells):
        o = occupant[c]
        if o >= 0 and alive[o]:
            valid[c] = True
            tol_cell[c] = tol[o]
    cell_label, n_labels = components(valid, cand, dist, tol_cell)
    labels = np.full(len(xyz), -1, dtype=np.int64)
    n_shared = 0
    for i in range(len(xyz)):
        if alive[i]:
            if shared[i]:
                n_shared += 1
            else:
                labels[i] = cell_label[cell_of_point[i]]
    if n_shared:
        idx = np.empty(n_shared, dtype=np.int64)
        j = 0
        for i in range(len(xyz)):
            if alive[i] and shared[i]:
                idx[j] = i
                j += 1
        home = cell_of_point[idx]
        labels[idx] = join_shared(xyz, idx, home, occupant, cand, cell_label, tol, n_labels)
    return labels


@njit(cache=True)
def join_shared(xyz, shared, home, occupant, cand, cell_label, tol, first_free):
    """Labels of points that are not their cell's own: the nearest point of the cell or its candidates within
    tolerance lends its label; else a new label each."""
    kk = cand.shape[1]
    out = np.empty(len(shared), dtype=np.int64)
    nxt = first_free
    for s in range(len(shared)):
        p = shared[s]
        best, best_d = -1, np.inf
        for k in range(kk + 1):
            cell = home[s] if k == 0 else cand[home[s], k - 1]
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


@njit(cache=True, inline="always")
def _atan2_approx(y, x):
    """atan2 within 1.2e-5 rad, two to three times faster than libm's: a polynomial on the octant."""
    ax, ay = abs(x), abs(y)
    hi = max(ax, ay)
    if hi == 0.0:
        return 0.0
    a = min(ax, ay) / hi
    s = a * a
    r = ((((0.0208351 * s - 0.0851330) * s + 0.1801410) * s - 0.3302995) * s + 0.9998660) * a
    if ay > ax:
        r = 0.5 * np.pi - r
    if x < 0:
        r = np.pi - r
    return -r if y < 0 else r


@njit(cache=True)
def azimuth_columns(xyz, cols):
    """(N,) azimuth column of each point: its azimuth in float32 from atan2, wrapped to [0, 2π), times cols / 2π.
    The polynomial decides it unless it lies within `margin` columns of a column's edge (its error, float32's
    rounding of the azimuth and of the product, and to spare); there atan2 does, so the columns are atan2's."""
    n = len(xyz)
    scale, two_pi = np.float32(cols / (2 * np.pi)), np.float32(2 * np.pi)
    margin = 2e-5 * cols / (2 * np.pi) + 1e-3
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        t = _atan2_approx(xyz[i, 1], xyz[i, 0])
        t = (t + 2 * np.pi if t < 0 else t) * (cols / (2 * np.pi))
        col = int(t)
        if margin < t - col < 1.0 - margin:
            out[i] = col
        else:
            az = np.float32(np.arctan2(xyz[i, 1], xyz[i, 0]))
            if az < 0:
                az = az + two_pi
            out[i] = min(int(az * scale), cols - 1)
    return out


@njit(cache=True)
def scan_cells(xyz, ring, cols):
    """Each point's cell ring × column (azimuth_columns), the nearest point of each cell (-1: empty; among
    points at the same range, the last), and whether a point is not its cell's own."""
    n = len(xyz)
    rows = 1
    for i in range(n):
        rows = max(rows, ring[i] + 1)
    cell = azimuth_columns(xyz, cols)
    occupant = np.full(rows * cols, -1, dtype=np.int64)
    best = np.full(rows * cols, np.inf)
    for i in range(n):
        c = ring[i] * cols + cell[i]
        cell[i] = c
        r2 = xyz[i, 0] * xyz[i, 0] + xyz[i, 1] * xyz[i, 1] + xyz[i, 2] * xyz[i, 2]
        if r2 <= best[c]:
            best[c] = r2
            occupant[c] = i
    shared = np.empty(n, dtype=np.bool_)
    for i in range(n):
        shared[i] = occupant[cell[i]] != i
    return rows, cell, occupant, shared


@njit(cache=True)
def kept_cells(occupant, alive):
    """(R*C,) whether each cell holds a point (occupant, -1: none) that is kept (alive)."""
    out = np.zeros(len(occupant), dtype=np.bool_)
    for c in range(len(occupant)):
        o = occupant[c]
        out[c] = o >= 0 and alive[o]
    return out


@njit(cache=True)
def region_of_interest(x, y, z, min_range, max_range):
    """Indices and float64 xyz of the finite points with min_range <= range <= max_range."""
    n = len(x)
    idx = np.empty(n, dtype=np.int64)
    xyz = np.empty((n, 3))
    m = 0
    for i in range(n):
        px, py, pz = np.float64(x[i]), np.float64(y[i]), np.float64(z[i])
        r = np.sqrt(px * px + py * py + pz * pz)
        if np.isfinite(r) and min_range <= r <= max_range:
            idx[m] = i
            xyz[m, 0], xyz[m, 1], xyz[m, 2] = px, py, pz
            m += 1
    return idx[:m], xyz[:m]


@njit(cache=True, inline="always")
def on_ground(height, x, y, dist, dist_per_m):
    """Whether a point this high above the ground plane is on it (or under it): within a tolerance that grows
    with the horizontal range."""
    return height < dist + dist_per_m * np.sqrt(x * x + y * y)


@njit(cache=True)
def above_ground(xyz, height, roi, ring, dist, dist_per_m, max_height, ground):
    """The points above the ground plane and at most max_height over it: their xyz, heights, frame indices
    (roi: each point's) and rings (ring: of the frame's points; empty: none). The others within the ground's
    range-dependent tolerance, or under it, are marked in `ground` (of the frame's points)."""
    n = len(xyz)
    keep = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        if on_ground(height[i], xyz[i, 0], xyz[i, 1], dist, dist_per_m):
            ground[roi[i]] = True
        elif height[i] <= max_height:
            keep[m] = i
            m += 1
    out_xyz = np.empty((m, 3))
    out_h = np.empty(m)
    out_roi = np.empty(m, dtype=np.int64)
    out_ring = np.empty(m if len(ring) else 0, dtype=np.int64)
    for j in range(m):
        i = keep[j]
        out_xyz[j, 0], out_xyz[j, 1], out_xyz[j, 2] = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        out_h[j] = height[i]
        out_roi[j] = roi[i]
        if len(ring):
            out_ring[j] = ring[roi[i]]
    return out_xyz, out_h, out_roi, out_ring


@njit(cache=True)
def cluster_summary(xyz, labels, k, intensity, index, height, edges):
    """Per cluster (labels 0..k-1, -1: none) of the points xyz: the count, the mean of the points, the share of
    its points in each intensity band (edges: of the bands; intensity: of the frame's points, index: each
    point's; empty: none, and the shares uniform), the top above the ground (height: of each point; empty:
    none, and nan), and the mean intensity of the legs and the torso (points 0.2-0.8 and 1.0-1.5 m above the
    ground; nan where fewer than 3 or unknown)."""
    bands = len(edges) - 1
    count = np.zeros(k, dtype=np.int64)
    total = np.zeros((k, 3))
    hist = np.zeros((k, bands))
    top = np.full(k, -np.inf if len(height) else np.nan)
    n_part = np.zeros((k, 2), dtype=np.int64)
    sum_part = np.zeros((k, 2))
    has_i, has_h = len(intensity) > 0, len(height) > 0
    for i in range(len(labels)):
        c = labels[i]
        if c < 0:
            continue
        count[c] += 1
        for a in range(3):
            total[c, a] += xyz[i, a]
        if has_h:
            top[c] = max(top[c], height[i])
        if has_i:
            v = np.float64(intensity[index[i]])
            band = bands - 1
            if v == v:  # as numpy's searchsorted (right) puts nan past the last edge
                band = 0
                while band + 1 < bands and edges[band + 1] <= v:
                    band += 1
            hist[c, band] += 1.0
            if has_h:
                h = height[i]
                j = 0 if 0.2 <= h < 0.8 else (1 if 1.0 <= h < 1.5 else -1)
                if j >= 0:
                    n_part[c, j] += 1
                    sum_part[c, j] += v
    centroid = np.empty((k, 3))
    profile = np.full((k, 2), np.nan)
    for c in range(k):
        for a in range(3):
            centroid[c, a] = total[c, a] / max(count[c], 1)
        if has_i:
            row = 0.0
            for b in range(bands):
                row += hist[c, b]
            for b in range(bands):
                hist[c, b] /= max(row, 1.0)
            if has_h:
                for j in range(2):
                    if n_part[c, j] >= 3:
                        profile[c, j] = sum_part[c, j] / n_part[c, j]
        else:
            for b in range(bands):
                hist[c, b] = 1.0 / bands
    return count, centroid, hist, top, profile
