"""Compiled passes over a frame's clustered points (numba): per-cluster box statistics, the five features'
reductions and histograms, and dp-means. Each is one or two passes over the points, O(N + K); numpy's
bincount / reduceat equivalents cost an argsort and a dozen temporaries each. lopf.detection.clustering and
lopf.detection.features define what they compute."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def box_stats(xyz, lab, k):
    """For labels 0..k-1: count, mean (k, 3), yaw of the main horizontal direction, min / max of the points
    in the box frame (along yaw, across it, z), and the RMS distance from the main horizontal line."""
    cnt, _, mean, cov, box_lo, box_hi = moments(xyz, lab, k)
    yaw = np.empty(k)
    thick = np.zeros(k)
    for c in range(k):
        a, b, ab = cov[c, 0, 0], cov[c, 1, 1], cov[c, 0, 1]
        yaw[c] = 0.5 * np.arctan2(2 * ab, a - b)
        thick[c] = np.sqrt(max((a + b) / 2 - np.sqrt(((a - b) / 2) ** 2 + ab * ab), 0.0))
    cy, sy = np.cos(yaw), np.sin(yaw)
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    lo[:, 2], hi[:, 2] = box_lo[:, 2], box_hi[:, 2]
    for i in range(len(lab)):
        c = lab[i]
        dx, dy = xyz[i, 0] - mean[c, 0], xyz[i, 1] - mean[c, 1]
        u = cy[c] * dx + sy[c] * dy
        v = -sy[c] * dx + cy[c] * dy
        lo[c, 0], hi[c, 0] = min(lo[c, 0], u), max(hi[c, 0], u)
        lo[c, 1], hi[c, 1] = min(lo[c, 1], v), max(hi[c, 1], v)
    return cnt, mean, yaw, lo, hi, thick


@njit(cache=True)
def label_max(values, lab, k):
    """(k,) the largest value of each label (-inf where none)."""
    out = np.full(k, -np.inf)
    for i in range(len(lab)):
        if lab[i] >= 0 and values[i] > out[lab[i]]:
            out[lab[i]] = values[i]
    return out


@njit(cache=True)
def moments(xyz, lab, k):
    """For labels 0..k-1 (-1: skipped): count, minimum range, mean (k, 3), covariance (k, 3, 3) and the
    bounding box (k, 3) min / max."""
    cnt = np.zeros(k, dtype=np.int64)
    rmin = np.full(k, np.inf)
    mean = np.zeros((k, 3))
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    for i in range(len(lab)):
        c = lab[i]
        if c < 0:
            continue
        cnt[c] += 1
        r = np.sqrt(xyz[i, 0] ** 2 + xyz[i, 1] ** 2 + xyz[i, 2] ** 2)
        rmin[c] = min(rmin[c], r)
        for a in range(3):
            v = xyz[i, a]
            mean[c, a] += v
            lo[c, a], hi[c, a] = min(lo[c, a], v), max(hi[c, a], v)
    for c in range(k):
        for a in range(3):
            mean[c, a] /= max(cnt[c], 1)
    cov = np.zeros((k, 3, 3))
    for i in range(len(lab)):
        c = lab[i]
        if c < 0:
            continue
        d0, d1, d2 = xyz[i, 0] - mean[c, 0], xyz[i, 1] - mean[c, 1], xyz[i, 2] - mean[c, 2]
        cov[c, 0, 0] += d0 * d0
        cov[c, 0, 1] += d0 * d1
        cov[c, 0, 2] += d0 * d2
        cov[c, 1, 1] += d1 * d1
        cov[c, 1, 2] += d1 * d2
        cov[c, 2, 2] += d2 * d2
    for c in range(k):
        m = max(cnt[c], 1)
        for a in range(3):
            for b in range(a, 3):
                cov[c, a, b] /= m
                cov[c, b, a] = cov[c, a, b]
    return cnt, rmin, mean, cov, lo, hi


@njit(cache=True, inline="always")
def _bin(v, lo, hi, bins):
    span = hi - lo
    b = int((v - lo) / (span if span > 0 else 1.0) * bins)
    return min(max(b, 0), bins - 1)


@njit(cache=True)
def histograms(xyz, lab, k, cnt, mean, axes, box_lo, box_hi, f3_bins, f4_bins, grid, pad):
    """f3 (k, *f3_bins) over (e1, e2), f4 (k, *f4_bins) over (e1, e3), each axis over the cluster's own
    min-max, and f5 (k, *grid) over the bounding box by eq. (1)-(2); each point weighs 1/N."""
    n = len(lab)
    proj = np.empty((n, 3))
    plo = np.full((k, 3), np.inf)
    phi = np.full((k, 3), -np.inf)
    for i in range(n):
        c = lab[i]
        if c < 0:
            continue
        d0, d1, d2 = xyz[i, 0] - mean[c, 0], xyz[i, 1] - mean[c, 1], xyz[i, 2] - mean[c, 2]
        for a in range(3):
            v = d0 * axes[c, a, 0] + d1 * axes[c, a, 1] + d2 * axes[c, a, 2]
            proj[i, a] = v
            plo[c, a], phi[c, a] = min(plo[c, a], v), max(phi[c, a], v)
    f3 = np.zeros((k, f3_bins[0], f3_bins[1]))
    f4 = np.zeros((k, f4_bins[0], f4_bins[1]))
    f5 = np.zeros((k, grid[0], grid[1], grid[2]))
    for i in range(n):
        c = lab[i]
        if c < 0:
            continue
        w = 1.0 / cnt[c]
        e1 = proj[i, 0]
        f3[c, _bin(e1, plo[c, 0], phi[c, 0], f3_bins[0]), _bin(proj[i, 1], plo[c, 1], phi[c, 1], f3_bins[1])] += w
        f4[c, _bin(e1, plo[c, 0], phi[c, 0], f4_bins[0]), _bin(proj[i, 2], plo[c, 2], phi[c, 2], f4_bins[1])] += w
        v = np.empty(3, dtype=np.int64)
        for a in range(3):
            g = grid[a]
            j = int(np.floor(g * (xyz[i, a] - box_lo[c, a]) / (box_hi[c, a] - box_lo[c, a] + pad)))
            v[a] = min(max(j, 0), g - 1)
        f5[c, v[0], v[1], v[2]] += w
    return f3, f4, f5


@njit(cache=True)
def _nearest(pts, centres, m):
    """Per point: index of and squared distance to the nearest of centres[:m]."""
    n = len(pts)
    idx = np.zeros(n, dtype=np.int64)
    d2 = np.full(n, np.inf)
    for i in range(n):
        for c in range(m):
            d = (pts[i, 0] - centres[c, 0]) ** 2 + (pts[i, 1] - centres[c, 1]) ** 2
            if d < d2[i]:
                d2[i], idx[i] = d, c
    return idx, d2


@njit(cache=True)
def _shares(pts, centres, m):
    """Per centre of centres[:m]: how many of pts are nearest to it."""
    assign, _ = _nearest(pts, centres, m)
    cnt = np.zeros(m, dtype=np.int64)
    for i in range(len(pts)):
        cnt[assign[i]] += 1
    return cnt


@njit(cache=True)
def dp_means(xy, pts, lam, iterations, merge):
    """DP-means on pts (the fitting points), then every point of xy to its nearest centre; see
    lopf.detection.clustering.dp_means."""
    lam2 = lam * lam
    cap = iterations + 1
    centres = np.zeros((cap, 2))
    moved = np.zeros((cap, 2))
    for a in range(2):
        centres[0, a] = pts[:, a].mean()
    m = 1
    for _ in range(iterations):
        assign, d2 = _nearest(pts, centres, m)
        j = int(np.argmax(d2))
        grew = d2[j] > lam2
        if grew:
            centres[m] = pts[j]
            m += 1
            assign, d2 = _nearest(pts, centres, m)
        cnt = np.zeros(m, dtype=np.int64)
        moved[:m] = 0.0
        for i in range(len(pts)):
            cnt[assign[i]] += 1
            moved[assign[i], 0] += pts[i, 0]
            moved[assign[i], 1] += pts[i, 1]
        used = 0
        shift = 0.0
        for c in range(m):
            if cnt[c]:
                x, y = moved[c, 0] / cnt[c], moved[c, 1] / cnt[c]
                shift = max(shift, abs(x - centres[c, 0]), abs(y - centres[c, 1]))
                moved[used, 0], moved[used, 1] = x, y
                used += 1
        if not grew and used == m and shift < 1e-3:
            break
        centres[:used] = moved[:used]
        m = used
    # centres closer than `merge` are one person cut in two: the two closest are made one (their points' mean)
    while m > 1:
        best, ba, bb = np.inf, 0, 0
        for a in range(m):
            for b in range(a + 1, m):
                d = (centres[a, 0] - centres[b, 0]) ** 2 + (centres[a, 1] - centres[b, 1]) ** 2
                if d < best:
                    best, ba, bb = d, a, b
        if best >= merge * merge:
            break
        cnt = _shares(pts, centres, m)
        w = max(cnt[ba] + cnt[bb], 1)
        for a in range(2):
            centres[ba, a] = (cnt[ba] * centres[ba, a] + cnt[bb] * centres[bb, a]) / w
            centres[bb, a] = centres[m - 1, a]
        m -= 1
    # a split must leave substantial parts: centres holding under 15% of the points go to their neighbours
    cnt = _shares(pts, centres, m)
    big = 0
    for c in range(m):
        if cnt[c] >= 0.15 * len(pts):
            centres[big] = centres[c]
            big += 1
    if big:
        m = big
    return _nearest(xy, centres, m)[0]


@njit(cache=True)
def orient_axes(vec, mean):
    """(K, 3, 3) rows e1, e2, e3 from eigenvectors in columns of ascending eigenvalues (K, 3, 3): largest
    variance first, e1 pointing up, e2 to the left of the line of sight to the cluster's mean (or +y where the
    cluster lies straight above or below the sensor), e3 = e1 × e2."""
    k = len(vec)
    axes = np.empty((k, 3, 3))
    for c in range(k):
        for r in range(3):
            for a in range(3):
                axes[c, r, a] = vec[c, a, 2 - r]
        if axes[c, 0, 2] < 0:
            for a in range(3):
                axes[c, 0, a] = -axes[c, 0, a]
        norm = np.sqrt(mean[c, 0] * mean[c, 0] + mean[c, 1] * mean[c, 1] + mean[c, 2] * mean[c, 2])
        norm = max(norm, 1e-9)
        sx, sy = mean[c, 0] / norm, mean[c, 1] / norm
        lx, ly = -sy, sx  # (0, 0, 1) × sight
        if not np.sqrt(lx * lx + ly * ly) > 1e-6:
            lx, ly = 0.0, 1.0
        if axes[c, 1, 0] * lx + axes[c, 1, 1] * ly < 0:
            for a in range(3):
                axes[c, 1, a] = -axes[c, 1, a]
        e1, e2 = axes[c, 0], axes[c, 1]
        axes[c, 2, 0] = e1[1] * e2[2] - e1[2] * e2[1]
        axes[c, 2, 1] = e1[2] * e2[0] - e1[0] * e2[2]
        axes[c, 2, 2] = e1[0] * e2[1] - e1[1] * e2[0]
    return axes


@njit(cache=True)
def split_clusters(p, lab, wide, k, lam, whole_body_m, sample, iterations, merge):
    """dp-means on the ground positions of the clusters `wide` (labels of lab, of the points p): each part
    after the first becomes cluster k, k + 1, ... (the new lab, k). Where a cluster is at least whole_body_m
    tall the centres come from its points in the top 45% of its height, at most `sample` of them evenly spread
    (as np.linspace picks them); see lopf.detection.clustering."""
    out = lab.copy()
    n = len(lab)
    for c in wide:
        cnt = 0
        for i in range(n):
            if lab[i] == c:
                cnt += 1
        idx = np.empty(cnt, dtype=np.int64)
        xy = np.empty((cnt, 2))
        j = 0
        top, bottom = -np.inf, np.inf
        for i in range(n):
            if lab[i] == c:
                idx[j] = i
                xy[j, 0], xy[j, 1] = p[i, 0], p[i, 1]
                top, bottom = max(top, p[i, 2]), min(bottom, p[i, 2])
                j += 1
        height = top - bottom
        whole = height >= whole_body_m
        low = top - 0.45 * height
        nf = 0
        for j in range(cnt):
            if not whole or p[idx[j], 2] >= low:
                nf += 1
        fit = np.empty((nf, 2))
        f = 0
        for j in range(cnt):
            if not whole or p[idx[j], 2] >= low:
                fit[f, 0], fit[f, 1] = xy[j, 0], xy[j, 1]
                f += 1
        if nf > sample:
            step = (nf - 1) / (sample - 1)
            picked = np.empty((sample, 2))
            for s in range(sample):
                q = nf - 1 if s == sample - 1 else int(s * step)
                picked[s, 0], picked[s, 1] = fit[q, 0], fit[q, 1]
            fit = picked
        parts = dp_means(xy, fit, lam, iterations, merge)
        top_part = 0
        for j in range(cnt):
            top_part = max(top_part, parts[j])
        for part in range(1, top_part + 1):
            for j in range(cnt):
                if parts[j] == part:
                    out[idx[j]] = k
            k += 1
    return out, k
