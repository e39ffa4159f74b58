"""Global nearest neighbour: one optimal assignment of detections to tracks over gated costs (the Hungarian
method, scipy's `linear_sum_assignment`), not a greedy match one track at a time."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from lopf.tracking.ukf import inv2

CHI2_2D = {0.95: 5.991, 0.99: 9.210, 0.999: 13.816}  # gates on a squared Mahalanobis distance in 2D


def mahalanobis2(z: np.ndarray, zp: np.ndarray, S: np.ndarray) -> np.ndarray:
    """(T, D) squared Mahalanobis distances of detections z (D, 2) from the predicted measurements zp (T, 2) with
    innovation covariances S (T, 2, 2)."""
    if len(zp) == 0 or len(z) == 0:
        return np.zeros((len(zp), len(z)))
    d = z[None, :, :] - zp[:, None, :]
    Si = inv2(S)
    return np.einsum("tdi,tij,tdj->td", d, Si, d)


def hidden_by(sensor_xy: np.ndarray, xy: np.ndarray, ahead_m: float, width_m: float) -> np.ndarray:
    """(N, N) booleans: [i, k] when position k (of `xy`, (N, 2)) stands between the sensor and position i, at least
    `ahead_m` nearer along the line of sight to i and less than `width_m` across it."""
    rel = np.asarray(xy, dtype=float) - np.asarray(sensor_xy, dtype=float)
    dist = np.linalg.norm(rel, axis=1)
    sight = rel / np.maximum(dist, 1e-9)[:, None]  # unit lines of sight (N, 2)
    along = sight @ rel.T  # [i, k]: k's position along the line of sight to i
    across = np.abs(sight[:, 0:1] * rel[None, :, 1] - sight[:, 1:2] * rel[None, :, 0])
    return (along > 0.0) & (along < dist[:, None] - ahead_m) & (across < width_m) & (dist[:, None] > 1e-6)


def assign(cost: np.ndarray, allowed: np.ndarray, miss: float | None = None) -> list[tuple[int, int]]:
    """Pairs (row, column) of the cheapest assignment using only allowed entries; rows and columns may stay
    unassigned. With `miss`, leaving a row or a column unassigned costs that much, so a pair is made only where
    it beats leaving both alone (a track does not take a far detection that another track explains better,
    just because a fragment nearby keeps the other busy); without it, as many allowed pairs as possible are
    made."""
    if cost.size == 0 or not allowed.any():
        return []
    per_row, per_col = allowed.sum(axis=1), allowed.sum(axis=0)
    if per_row.max() == 1 and per_col.max() == 1:  # no two pairs compete: each allowed pair is the answer
        r, c = np.nonzero(allowed)
        if miss is not None:
            worth = cost[r, c] < 2 * miss
            r, c = r[worth], c[worth]
        return list(zip(r.tolist(), c.tolist(), strict=True))
    rows, cols = np.flatnonzero(per_row), np.flatnonzero(per_col)
    sub, ok = cost[rows][:, cols], allowed[rows][:, cols]
    # forbidden pairs cost more than any set of allowed ones: they are chosen only where nothing else is left,
    # and dropped afterwards
    big = (np.abs(sub[ok]).sum() + 1.0) * 2 + (0.0 if miss is None else 2 * miss * (len(rows) + len(cols)))
    m = np.where(ok, sub, big)
    if miss is not None:  # a dummy column per row and a dummy row per column, the dummies paired at no cost
        nr, nc = m.shape
        full = np.full((nr + nc, nc + nr), big)
        full[:nr, :nc] = m
        full[np.arange(nr), nc + np.arange(nr)] = miss
        full[nr + np.arange(nc), np.arange(nc)] = miss
        full[nr:, nc:] = 0.0
        r, c = linear_sum_assignment(full)
        real = (r < nr) & (c < nc)
        r, c = r[real], c[real]
    else:
        r, c = linear_sum_assignment(m)
    keep = ok[r, c]
    return list(zip(rows[r[keep]].tolist(), cols[c[keep]].tolist(), strict=True))
