"""Euclidean cluster extraction, dp-means to split clusters that hold more than one person, and the size
filters (paper §III-A-2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from lopf.detection import cluster_kernels as ck


def euclidean_clusters(xyz: np.ndarray, nb, tolerance_m: float, tolerance_per_m: float = 0.0) -> np.ndarray:
    """(N,) cluster label of each point (-1: dropped): connected components of the neighbour pairs closer than
    max(tolerance_m, tolerance_per_m × range)."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    tol = np.maximum(tolerance_m, tolerance_per_m * np.sqrt(nb.range2))
    return nb.components(tol).astype(np.int64)


DP_ITERATIONS, DP_SAMPLE = 6, 128  # dp-means' iterations, and the most points its centres are found on


def dp_means(
    xy: np.ndarray,
    lam: float,
    fit: np.ndarray | None = None,
    iterations: int = DP_ITERATIONS,
    sample: int = DP_SAMPLE,
    merge: float = 0.38,
) -> np.ndarray:
    """DP-means (Kulis & Jordan 2012) on ground positions: a point farther than lam from every centre opens a
    new one. The centres are found on the points `fit` (default all; at most `sample` of them); centres closer
    than `merge` are made one (a person cut in two: beside a companion, the farthest points open a centre in each
    half), and centres left with under 15% of those points (a stray arm, a bag) are dropped; every point then goes
    to its nearest."""
    pts = xy if fit is None else xy[fit]
    pts = pts if len(pts) <= sample else pts[np.linspace(0, len(pts) - 1, sample).astype(np.int64)]
    xy = np.ascontiguousarray(xy[:, :2], dtype=np.float64)
    return ck.dp_means(
        xy, np.ascontiguousarray(pts[:, :2], dtype=np.float64), float(lam), int(iterations), float(merge)
    )


@dataclass
class Boxes:
    """Per cluster: centroid (K, 3), size (K, 3) as length (along yaw), width, height; yaw (K,)."""

    centroid: np.ndarray
    size: np.ndarray
    yaw: np.ndarray


def cluster_boxes(xyz: np.ndarray, labels: np.ndarray, k: int) -> Boxes:
    """Boxes yawed along each cluster's main horizontal direction (labels 0..k-1, all present)."""
    return _boxes(ck.box_stats(np.ascontiguousarray(xyz, dtype=np.float64), labels.astype(np.int64), k))


def _boxes(stats) -> Boxes:
    _, mean, yaw, lo, hi, _ = stats
    mid = (lo + hi) / 2
    cy, sy = np.cos(yaw), np.sin(yaw)
    centroid = np.stack(
        [mean[:, 0] + cy * mid[:, 0] - sy * mid[:, 1], mean[:, 1] + sy * mid[:, 0] + cy * mid[:, 1], mid[:, 2]], 1
    )
    return Boxes(centroid=centroid, size=hi - lo, yaw=yaw)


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
        dpmeans_merge_m=0.38,
        join_m=0.0,
        min_points=10,
        max_points=4096,
        min_height_m=0.3,
        max_height_m=2.3,
        max_width_m=1.2,
        min_top_m=0.6,
        max_top_m=2.2,
        min_thickness_m=0.012,
        retry_factor=0.6,
        neighbours="auto",
    ):
        self.tol, self.tol_per_m = tolerance_m, tolerance_per_m
        self.lam, self.split_min_width, self.merge = dpmeans_lambda_m, split_min_width_m, dpmeans_merge_m
        self.join = join_m
        self.min_points, self.max_points = min_points, max_points
        self.min_height, self.max_height, self.max_width = min_height_m, max_height_m, max_width_m
        self.min_top, self.max_top, self.min_thickness = min_top_m, max_top_m, min_thickness_m
        self.retry_factor = retry_factor
        self.neighbours = neighbours

    @classmethod
    def from_config(cls, cfg) -> Clusterer:
        return cls(**cfg.model_dump())

    def cluster(self, xyz: np.ndarray, nb, height: np.ndarray | None = None) -> tuple[np.ndarray, Boxes, np.ndarray]:
        """(labels (N,) with -1 for points in no kept cluster, boxes of the kept clusters 0..K-1, whether each came
        from a cluster clustered again (`retry_factor`) (K,)); `height`: of each point above the ground, when
        known."""
        labels = euclidean_clusters(xyz, nb, self.tol, self.tol_per_m)
        again = None
        if self.retry_factor > 0:
            labels, again = self._retry(xyz, nb, labels)
        # clusters of a size that could hold people (two side by side: twice the points of one)
        cnt = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, dtype=np.int64)
        labels = compact(labels, (cnt >= self.min_points) & (cnt <= 2 * self.max_points))
        idx = np.flatnonzero(labels >= 0)
        p, lab = np.take(np.asarray(xyz, dtype=np.float64), idx, axis=0), labels[idx]
        k = int(lab.max()) + 1 if len(lab) else 0
        stats = ck.box_stats(p, lab, k)
        # too wide for two people side by side (so never split) and for one: dropped now (walls, hedges)
        wide = np.maximum(stats[4][:, 0] - stats[3][:, 0], stats[4][:, 1] - stats[3][:, 1])
        never = wide > 2 * self.max_width + self.lam
        if never.any():
            keep = compact(lab, ~never)
            idx, p, lab = idx[keep >= 0], p[keep >= 0], keep[keep >= 0]
            k = int((~never).sum())
            stats = tuple(a[~never] for a in stats)
        boxes = _boxes(stats)
        lab, k = self._split(p, lab, boxes, k)
        if k != len(boxes.yaw):
            cnt = np.bincount(lab, minlength=k)
            small = cnt < self.min_points
            if small.any():
                keep = compact(lab, ~small)
                idx, p, lab = idx[keep >= 0], p[keep >= 0], keep[keep >= 0]
                k = int((~small).sum())
            stats = ck.box_stats(p, lab, k)
            boxes = _boxes(stats)
        if self.join > 0 and k > 1:
            lab, k, stats, boxes = self._join(p, lab, k, stats, boxes)
        cnt, thick = stats[0], stats[5]
        ok = (cnt <= self.max_points) & (boxes.size[:, 2] >= self.min_height) & (boxes.size[:, 2] <= self.max_height)
        ok &= np.maximum(boxes.size[:, 0], boxes.size[:, 1]) <= self.max_width
        ok &= ~((cnt >= 30) & (thick < self.min_thickness))
        if height is not None and k:
            top = ck.label_max(np.ascontiguousarray(height[idx], dtype=np.float64), lab, k)
            ok &= (top >= self.min_top) & (top <= self.max_top)
        out = np.full(len(xyz), -1, dtype=np.int64)
        out[idx] = compact(lab, ok)
        retried = np.zeros(int(ok.sum()), dtype=bool)
        if again is not None:
            retried[out[again & (out >= 0)]] = True
        return out, Boxes(boxes.centroid[ok], boxes.size[ok], boxes.yaw[ok]), retried

    def _join(self, p: np.ndarray, lab: np.ndarray, k: int, stats, boxes: Boxes):
        """Clusters whose box centres stand closer than `join_m` on the ground joined into one (a body cut in
        two: its legs below its torso, or two pieces side by side that a split left), unless the whole would be
        wider than `max_width_m`, taller than `max_height_m` or hold more than `max_points`. Returns (labels, k,
        stats, boxes)."""
        close = cKDTree(boxes.centroid[:, :2]).query_pairs(self.join, output_type="ndarray")
        if len(close) == 0:
            return lab, k, stats, boxes
        pairs = coo_matrix((np.ones(len(close)), (close[:, 0], close[:, 1])), shape=(k, k))
        comp = connected_components(pairs, directed=False)[1].astype(np.int64)
        kc = int(comp.max()) + 1
        joined = ck.box_stats(p, comp[lab], kc)
        size = joined[4] - joined[3]
        too_big = (np.maximum(size[:, 0], size[:, 1]) > self.max_width) | (size[:, 2] > self.max_height)
        too_big |= joined[0] > self.max_points
        if too_big.any():  # those stay apart
            comp = np.where(too_big[comp], kc + np.arange(k), comp)
            comp = np.unique(comp, return_inverse=True)[1].astype(np.int64)
            kc = int(comp.max()) + 1
            if kc == k:
                return lab, k, stats, boxes
            joined = ck.box_stats(p, comp[lab], kc)
        return comp[lab], kc, joined, _boxes(joined)

    def _retry(self, xyz: np.ndarray, nb, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Labels with the points of clusters too large or too wide to hold people (wider along x or y than two
        people side by side, which the box's own axes would find too) clustered again at the tighter tolerances
        (`retry_factor`), and which points were (None: none): a person standing within the tolerance of a wall
        is one cluster with it, and that cluster was dropped whole."""
        if not len(labels) or labels.max() < 0:
            return labels, None
        k = int(labels.max()) + 1
        cnt, _, _, _, lo, hi = ck.moments(np.asarray(xyz, dtype=np.float64), labels, k)
        wide = np.maximum(hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1])
        redo = (cnt > 2 * self.max_points) | (wide > 2 * self.max_width + self.lam)
        if not redo.any():
            return labels, None
        sel = (labels >= 0) & redo[labels]
        # the tighter tolerance on those points alone: no pair they were not in at the full one can join now
        f = self.retry_factor
        tol = np.where(sel, np.maximum(self.tol * f, self.tol_per_m * f * np.sqrt(nb.range2)), 0.0)
        fine = nb.components(tol).astype(np.int64)
        out = labels.copy()
        out[sel] = np.where(fine[sel] >= 0, fine[sel] + k, -1)
        return out, sel

    def _split(self, p: np.ndarray, lab: np.ndarray, boxes: Boxes, k: int) -> tuple[np.ndarray, int]:
        """dp-means on the ground positions of clusters wide enough to hold two people: where the whole body is
        in view, the centres come from above the hips (a walker's legs in stride spread wider than lambda, two
        people's torsos and heads stand apart). One compiled pass does what dp_means does cluster by cluster."""
        width = np.maximum(boxes.size[:, 0], boxes.size[:, 1])
        wide = np.flatnonzero(
            (width >= self.split_min_width)
            & (width <= 2 * self.max_width + self.lam)
            & (boxes.size[:, 2] >= self.min_height)
        )
        if len(wide) == 0:
            return lab, k
        p = np.ascontiguousarray(p, dtype=np.float64)
        return ck.split_clusters(
            p, lab, wide, k, float(self.lam), self.WHOLE_BODY_M, DP_SAMPLE, DP_ITERATIONS, float(self.merge)
        )
