"""Euclidean cluster extraction, dp-means to split clusters that hold more than one person, and the size
filters (paper §III-A-2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def euclidean_clusters(xyz: np.ndarray, nb, tolerance_m: float, tolerance_per_m: float = 0.0) -> np.ndarray:
    """(N,) cluster label of each point (-1: dropped): connected components of the neighbour pairs closer than
    max(tolerance_m, tolerance_per_m × range)."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    tol = np.maximum(tolerance_m, tolerance_per_m * np.linalg.norm(xyz, axis=1))
    return nb.components(tol).astype(np.int64)


def dp_means(
    xy: np.ndarray, lam: float, fit: np.ndarray | None = None, iterations: int = 6, sample: int = 128
) -> np.ndarray:
    """DP-means (Kulis & Jordan 2012) on ground positions: a point farther than lam from every centre opens a
    new one. The centres are found on the points `fit` (default all; at most `sample` of them) and centres
    left with under 15% of those (a stray arm, a bag) are dropped; every point then goes to its nearest."""
    pts = xy if fit is None else xy[fit]
    pts = pts if len(pts) <= sample else pts[np.linspace(0, len(pts) - 1, sample).astype(np.int64)]
    centres = pts.mean(axis=0, keepdims=True)
    lam2 = lam * lam
    for _ in range(iterations):
        d2 = ((pts[:, None, :] - centres[None]) ** 2).sum(axis=2)
        nearest = d2.min(axis=1)
        grew = nearest.max() > lam2
        if grew:
            centres = np.vstack([centres, pts[int(np.argmax(nearest))]])
            d2 = ((pts[:, None, :] - centres[None]) ** 2).sum(axis=2)
        assign = d2.argmin(axis=1)
        cnt = np.bincount(assign, minlength=len(centres))
        used = cnt > 0
        moved = np.stack([np.bincount(assign, pts[:, a], len(centres)) for a in (0, 1)], 1)[used] / cnt[used, None]
        if not grew and len(moved) == len(centres) and np.abs(moved - centres).max() < 1e-3:
            break
        centres = moved
    # a split must leave substantial parts: centres holding under 15% of the points go to their neighbours
    assign = (((pts[:, None, :] - centres[None]) ** 2).sum(axis=2)).argmin(axis=1)
    big = np.bincount(assign, minlength=len(centres)) >= 0.15 * len(pts)
    if big.any():
        centres = centres[big]
    return (((xy[:, None, :] - centres[None]) ** 2).sum(axis=2)).argmin(axis=1)


@dataclass
class Boxes:
    """Per cluster: centroid (K, 3), size (K, 3) as length (along yaw), width, height; yaw (K,)."""

    centroid: np.ndarray
    size: np.ndarray
    yaw: np.ndarray


def segment_min_max(values: np.ndarray, labels: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per label 0..k-1 (every one present), the min and max of each column of values (n, d)."""
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(k))
    v = values[order]
    return np.minimum.reduceat(v, starts, axis=0), np.maximum.reduceat(v, starts, axis=0)


def cluster_boxes(xyz: np.ndarray, labels: np.ndarray, k: int) -> Boxes:
    """Boxes yawed along each cluster's main horizontal direction (labels 0..k-1, all present)."""
    if k == 0:
        return Boxes(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    cnt = np.bincount(labels, minlength=k).astype(np.float64)
    mean = np.stack([np.bincount(labels, xyz[:, a], k) for a in range(3)], 1) / cnt[:, None]
    d = xyz[:, :2] - mean[labels, :2]
    sxx = np.bincount(labels, d[:, 0] ** 2, k)
    syy = np.bincount(labels, d[:, 1] ** 2, k)
    sxy = np.bincount(labels, d[:, 0] * d[:, 1], k)
    yaw = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    c, s = np.cos(yaw)[labels], np.sin(yaw)[labels]
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], xyz[:, 2]], 1)
    lo, hi = segment_min_max(local, labels, k)
    mid = (lo + hi) / 2
    cy, sy = np.cos(yaw), np.sin(yaw)
    centroid = np.stack(
        [mean[:, 0] + cy * mid[:, 0] - sy * mid[:, 1], mean[:, 1] + sy * mid[:, 0] + cy * mid[:, 1], mid[:, 2]], 1
    )
    return Boxes(centroid=centroid, size=hi - lo, yaw=yaw)


def thickness(xyz: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """(k,) RMS distance of each cluster's points from its main horizontal line (the smaller principal
    deviation of x, y)."""
    cnt = np.maximum(np.bincount(labels, minlength=k), 1).astype(np.float64)
    mean = np.stack([np.bincount(labels, xyz[:, a], k) for a in (0, 1)], 1) / cnt[:, None]
    d = xyz[:, :2] - mean[labels]
    sxx, syy, sxy = (np.bincount(labels, w, k) / cnt for w in (d[:, 0] ** 2, d[:, 1] ** 2, d[:, 0] * d[:, 1]))
    return np.sqrt(np.maximum((sxx + syy) / 2 - np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2), 0))


def compact(labels: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Labels renumbered 0..K-1 over the clusters with keep[label] true; -1 for the rest."""
    remap = np.full(len(keep) + 1, -1, dtype=np.int64)  # index -1 (the last) stays -1
    remap[np.flatnonzero(keep)] = np.arange(int(keep.sum()))
    return remap[labels]


class Clusterer:
    """Points (already free of ground and outliers) -> clusters of plausible size."""

    WHOLE_BODY_M = 1.2  # a cluster this tall shows a body from the legs up

    def __init__(
        self,
        tolerance_m=0.25,
        tolerance_per_m=0.04,
        dpmeans_lambda_m=0.45,
        split_min_width_m=0.7,
        min_points=10,
        max_points=4096,
        min_height_m=0.3,
        max_height_m=2.3,
        max_width_m=1.2,
        min_top_m=0.6,
        min_thickness_m=0.012,
        neighbours="auto",
    ):
        self.tol, self.tol_per_m = tolerance_m, tolerance_per_m
        self.lam, self.split_min_width = dpmeans_lambda_m, split_min_width_m
        self.min_points, self.max_points = min_points, max_points
        self.min_height, self.max_height, self.max_width = min_height_m, max_height_m, max_width_m
        self.min_top, self.min_thickness = min_top_m, min_thickness_m
        self.neighbours = neighbours

    @classmethod
    def from_config(cls, cfg) -> Clusterer:
        return cls(**cfg.model_dump())

    def cluster(self, xyz: np.ndarray, nb, height: np.ndarray | None = None) -> tuple[np.ndarray, Boxes]:
        """(labels (N,) with -1 for points in no kept cluster, boxes of the kept clusters 0..K-1); `height`: of
        each point above the ground, when known."""
        labels = euclidean_clusters(xyz, nb, self.tol, self.tol_per_m)
        # clusters of a size that could hold people (two side by side: twice the points of one)
        cnt = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, dtype=np.int64)
        labels = compact(labels, (cnt >= self.min_points) & (cnt <= 2 * self.max_points))
        idx = np.flatnonzero(labels >= 0)
        p, lab = xyz[idx], labels[idx]
        k = int(lab.max()) + 1 if len(lab) else 0
        boxes = cluster_boxes(p, lab, k)
        lab, k = self._split(p, lab, boxes, k)
        if k != len(boxes.yaw):
            cnt = np.bincount(lab, minlength=k)
            small = cnt < self.min_points
            if small.any():
                keep = compact(lab, ~small)
                idx, p, lab = idx[keep >= 0], p[keep >= 0], keep[keep >= 0]
                k = int((~small).sum())
            boxes = cluster_boxes(p, lab, k)
        cnt = np.bincount(lab, minlength=k)
        ok = (cnt <= self.max_points) & (boxes.size[:, 2] >= self.min_height) & (boxes.size[:, 2] <= self.max_height)
        ok &= np.maximum(boxes.size[:, 0], boxes.size[:, 1]) <= self.max_width
        ok &= ~((cnt >= 30) & (thickness(p, lab, k) < self.min_thickness))
        if height is not None and k:
            ok &= segment_min_max(height[idx][:, None], lab, k)[1][:, 0] >= self.min_top
        out = np.full(len(xyz), -1, dtype=np.int64)
        out[idx] = compact(lab, ok)
        return out, Boxes(boxes.centroid[ok], boxes.size[ok], boxes.yaw[ok])

    def _split(self, p: np.ndarray, lab: np.ndarray, boxes: Boxes, k: int) -> tuple[np.ndarray, int]:
        """dp-means on the ground positions of clusters wide enough to hold two people."""
        width = np.maximum(boxes.size[:, 0], boxes.size[:, 1])
        wide = np.flatnonzero(
            (width >= self.split_min_width)
            & (width <= 2 * self.max_width + self.lam)
            & (boxes.size[:, 2] >= self.min_height)
        )
        if len(wide) == 0:
            return lab, k
        out = lab.copy()
        order = np.argsort(lab, kind="stable")
        starts = np.searchsorted(lab[order], np.arange(k + 1))
        for c in wide:
            idx = order[starts[c] : starts[c + 1]]
            z = p[idx, 2]
            top, height = z.max(), np.ptp(z)
            # where the whole body is in view, the centres come from above the hips: a walker's legs in
            # stride spread wider than lambda, two people's torsos and heads stand apart
            fit = z >= top - 0.45 * height if height >= self.WHOLE_BODY_M else None
            parts = dp_means(p[idx, :2], self.lam, fit)
            for part in range(1, int(parts.max()) + 1):
                out[idx[parts == part]] = k
                k += 1
        return out, k
