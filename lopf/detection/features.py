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

from lopf.detection import cluster_kernels as ck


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
    p = np.ascontiguousarray(xyz, dtype=np.float64)
    lab = np.ascontiguousarray(labels, dtype=np.int64)
    cnt, rmin, mean, cov, box_lo, box_hi = ck.moments(p, lab, k)
    axes = principal_axes(cov, mean)
    f3, f4, f5 = ck.histograms(
        p,
        lab,
        k,
        cnt,
        mean,
        axes,
        box_lo,
        box_hi,
        *(tuple(map(int, b)) for b in (spec.f3_bins, spec.f4_bins, spec.grid)),
        float(spec.voxel_pad_m),
    )
    return Features(cnt.astype(np.float64), rmin, f3, f4, f5)


def principal_axes(cov: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """(K, 3, 3): rows e1, e2, e3 of each cluster, largest variance first, e1 up, e2 left of the line of sight."""
    _, vec = np.linalg.eigh(cov)  # ascending eigenvalues, eigenvectors in columns
    return ck.orient_axes(np.ascontiguousarray(vec), np.ascontiguousarray(mean, dtype=np.float64))
