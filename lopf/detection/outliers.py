"""Statistical outlier removal (paper §III-A-1): V_i is the mean distance of point i to its m nearest
neighbours; with V ~ N(mu, sigma^2) over the frame, points with V_i > mu + std_ratio * sigma are outliers.

With `relative`, V_i is divided by the spacing a scan has at the point's range, sqrt(noise² + (range ×
azimuth step)²): the spacing grows with range, and without this every far person would be an outlier, while
close up the range noise sets it.

Points beyond `max_range_m` are all kept. There the nearest neighbours of a point lie on its own ring (the
rings stand 0.35 m apart at 10 m), and a far body's ring holds a handful of points, its ends and a short lower
ring all "isolated" by this measure: on simulated VLP-16 frames the statistic removes 5-6% of all points but
50-65% of those beyond 15 m, and a person at 17-22 m kept 5-9 of their 10-15 points, too few for a cluster.
Lone points beyond it are left to the clustering's minimum size.
"""

from __future__ import annotations

import numpy as np


class OutlierFilter:
    NOISE_M = 0.02  # range noise of a spinning LiDAR, about

    def __init__(
        self,
        neighbours: int = 3,
        std_ratio: float = 1.0,
        relative: bool = True,
        enabled: bool = True,
        max_range_m: float = 10.0,
    ):
        self.m, self.std_ratio, self.relative, self.enabled = neighbours, std_ratio, relative, enabled
        self.max_range_m = max_range_m

    @classmethod
    def from_config(cls, cfg) -> OutlierFilter:
        return cls(**cfg.model_dump())

    def inliers(self, xyz: np.ndarray, nb) -> np.ndarray:
        """(N,) mask of the points kept, given their neighbourhood (lopf.detection.neighbours)."""
        n = len(xyz)
        if not self.enabled or n < 3:
            return np.ones(n, dtype=bool)
        v = nb.mean_nn_distance(self.m)
        if self.relative:
            step = 2 * np.pi / getattr(nb, "cols", 1800)
            v = v / np.sqrt(self.NOISE_M**2 + nb.range2 * step**2)
        keep = ok = np.isfinite(v)
        if ok.sum() >= 3:
            mu, sigma = v[ok].mean(), v[ok].std()
            keep = ok & (v <= mu + self.std_ratio * sigma)
        if self.max_range_m > 0:
            keep = keep | (nb.range2 > self.max_range_m**2)
        return keep
