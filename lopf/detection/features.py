"""The five cluster features of the paper (Table I), for all clusters of a frame at once.

- f1: number of points; f2: minimum range from the sensor (both standardised before the network).
- f3, f4: 2D histograms on the PCA planes. e1, e2, e3 are the eigenvectors of the cluster's covariance,
  largest first, e1 flipped to point up; f3 bins the points' (e1, e2) coordinates 14 × 7, f4 their (e1, e3)
  coordinates 9 × 5; each axis spans the cluster's own min-max; each point weighs 1/N.
- f5: voxel occupancy of the cluster's bounding box in the sensor frame, eq. (1)-(2): a point falls in voxel
  floor(Δ (p - p_min) / (p_max - p_min + pad)) per axis, with pad = 1 as the paper writes it, each point
  weighing 1/N. Its grid (Δx, Δy, Δz) is 8 × 8 × 4 in the paper.

e2's sign is fixed to point left of the line of sight and e3 = e1 × e2, so a cluster's histograms do not
mirror at random.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FeatureSpec:
    grid: tuple[int, int, int] = (8, 8, 4)
    f3_bins: tuple[int, int] = (14, 7)
    f4_bins: tuple[int, int] = (9, 5)
    voxel_pad_m: float = 1.0

    @property
    def n_2d(self) -> int:
        return 2 + self.f3_bins[0] * self.f3_bins[1] + self.f4_bins[0] * self.f4_bins[1]


@dataclass
class Features:
    """f1 (K,), f2 (K,), f3 (K, 14, 7), f4 (K, 9, 5), f5 (K, Δx, Δy, Δz)."""

    f1: np.ndarray
    f2: np.ndarray
    f3: np.ndarray
    f4: np.ndarray
    f5: np.ndarray

    def flat_2d(self) -> np.ndarray:
        """(K, 145) raw [f1, f2, f3, f4] (f1, f2 not yet standardised)."""
        k = len(self.f1)
        f3, f4 = (f.reshape(k, int(np.prod(f.shape[1:]))) for f in (self.f3, self.f4))  # also when k = 0
        return np.hstack([self.f1[:, None], self.f2[:, None], f3, f4])

    def __len__(self) -> int:
        return len(self.f1)


def compute_features(xyz: np.ndarray, labels: np.ndarray, k: int, spec: FeatureSpec = FeatureSpec()) -> Features:
    """Features of clusters 0..k-1 (each with at least one point) given each point's label (-1: none)."""
    if k == 0:
        return Features(
            np.zeros(0),
            np.zeros(0),
            np.zeros((0, *spec.f3_bins)),
            np.zeros((0, *spec.f4_bins)),
            np.zeros((0, *spec.grid)),
        )
    keep = labels >= 0
    order = np.argsort(labels[keep], kind="stable")  # points grouped by cluster, for the min/max reductions
    p, lab = xyz[keep][order].astype(np.float64), labels[keep][order]
    starts = np.searchsorted(lab, np.arange(k))
    cnt = np.bincount(lab, minlength=k).astype(np.float64)
    f1 = cnt
    f2 = np.minimum.reduceat(np.linalg.norm(p, axis=1), starts)
    w = 1.0 / cnt[lab]
    mean = np.stack([np.bincount(lab, p[:, a], k) for a in range(3)], 1) / cnt[:, None]
    d = p - mean[lab]
    cov = np.empty((k, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(lab, d[:, a] * d[:, b], k) / cnt
    axes = principal_axes(cov, mean)
    proj = np.einsum("nd,nad->na", d, axes[lab])  # (N, 3) coordinates along e1, e2, e3
    lo, hi = np.minimum.reduceat(proj, starts, axis=0), np.maximum.reduceat(proj, starts, axis=0)
    f3 = _hist2d(proj, lo, hi, (0, 1), lab, w, k, spec.f3_bins)
    f4 = _hist2d(proj, lo, hi, (0, 2), lab, w, k, spec.f4_bins)
    f5 = _voxels(p, lab, w, k, starts, spec.grid, spec.voxel_pad_m)
    return Features(f1, f2, f3, f4, f5)


def principal_axes(cov: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """(K, 3, 3): rows e1, e2, e3 of each cluster, largest variance first, e1 up, e2 left of the line of sight."""
    _, vec = np.linalg.eigh(cov)  # ascending eigenvalues, eigenvectors in columns
    axes = np.transpose(vec[:, :, ::-1], (0, 2, 1)).copy()  # rows, descending
    axes[:, 0] *= np.where(axes[:, 0, 2] < 0, -1.0, 1.0)[:, None]
    sight = mean / np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-9)
    left = np.cross(np.array([0.0, 0.0, 1.0]), sight)
    left = np.where(np.linalg.norm(left, axis=1, keepdims=True) > 1e-6, left, np.array([0.0, 1.0, 0.0]))
    axes[:, 1] *= np.where(np.sum(axes[:, 1] * left, axis=1) < 0, -1.0, 1.0)[:, None]
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return axes


def _bin(values: np.ndarray, lo: np.ndarray, hi: np.ndarray, lab: np.ndarray, n_bins: int) -> np.ndarray:
    """Bin index of each value over its cluster's own min-max range."""
    span = hi - lo
    rel = (values - lo[lab]) / np.where(span > 0, span, 1.0)[lab]
    return np.clip((rel * n_bins).astype(np.int64), 0, n_bins - 1)


def _hist2d(proj, lo, hi, axes, lab, w, k, bins) -> np.ndarray:
    a, b = axes
    ia = _bin(proj[:, a], lo[:, a], hi[:, a], lab, bins[0])
    ib = _bin(proj[:, b], lo[:, b], hi[:, b], lab, bins[1])
    flat = (lab * bins[0] + ia) * bins[1] + ib
    return np.bincount(flat, w, k * bins[0] * bins[1]).reshape(k, *bins)


def _voxels(p, lab, w, k, starts, grid, pad) -> np.ndarray:
    lo, hi = np.minimum.reduceat(p, starts, axis=0), np.maximum.reduceat(p, starts, axis=0)
    g = np.asarray(grid)
    idx = np.floor(g * (p - lo[lab]) / (hi - lo + pad)[lab]).astype(np.int64)
    idx = np.clip(idx, 0, g - 1)
    flat = ((lab * g[0] + idx[:, 0]) * g[1] + idx[:, 1]) * g[2] + idx[:, 2]
    return np.bincount(flat, w, k * int(np.prod(g))).reshape(k, *grid)
