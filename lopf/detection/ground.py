"""The ground plane by RANSAC, fitted only on points below the sensor and near it, with last frame's plane as a
prior: candidates are drawn from a band around it, and it stands in when a frame has no fit (paper §III-A-1)."""

from __future__ import annotations

import numpy as np
from numba import njit

from lopf.detection.kernels import on_ground


class GroundPlane:
    """plane = (n, d) with n · p + d = 0, n pointing up; height of p above the ground = n · p + d."""

    def __init__(
        self,
        distance_m: float = 0.12,
        distance_per_m: float = 0.008,
        iterations: int = 50,
        sample: int = 2000,
        candidate_range_m: float = 15.0,
        below_sensor_m: float = 0.3,
        prior_band_m: float = 0.3,
        max_tilt_deg: float = 25.0,
        seed: int = 0,
    ):
        self.distance_m, self.distance_per_m = distance_m, distance_per_m
        self.iterations, self.sample = iterations, sample
        self.candidate_range_m, self.below_sensor_m = candidate_range_m, below_sensor_m
        self.prior_band_m, self.min_nz = prior_band_m, float(np.cos(np.radians(max_tilt_deg)))
        self.rng = np.random.default_rng(seed)
        self.plane: tuple[np.ndarray, float] | None = None

    @classmethod
    def from_config(cls, cfg) -> GroundPlane:
        return cls(**cfg.model_dump())

    def reset(self) -> None:
        self.plane = None

    def fit(self, xyz: np.ndarray) -> np.ndarray | None:
        """Fit this frame's plane and return the heights of the points above it (None: no ground found)."""
        xyz = np.ascontiguousarray(xyz, dtype=np.float64)
        plane = self._ransac(xyz)
        if plane is not None:
            self.plane = plane
        if self.plane is None:
            return None
        n, d = self.plane
        return xyz @ n + d

    def is_ground(self, xyz: np.ndarray, height: np.ndarray) -> np.ndarray:
        """Points on the ground or below it (noise under the floor), within a range-dependent tolerance."""
        xyz, height = (np.ascontiguousarray(a, dtype=np.float64) for a in (xyz, height))
        return _below(xyz, height, self.distance_m, self.distance_per_m)

    def _ransac(self, xyz: np.ndarray) -> tuple[np.ndarray, float] | None:
        n, d = self.plane if self.plane is not None else (np.zeros(3), 0.0)
        cand = _candidates(
            xyz, self.candidate_range_m, -self.below_sensor_m, self.plane is not None, n, d, self.prior_band_m
        )
        if len(cand) < 20:
            return None
        sub = xyz[cand[self.rng.integers(0, len(cand), self.sample)] if len(cand) > self.sample else cand]
        found, n0, d0 = _best_plane(
            sub, self.rng.integers(0, len(sub), (self.iterations, 3)), self.min_nz, self.distance_m
        )
        if not found:
            return None
        count, mean, cov = _close_moments(xyz, cand, n0, float(d0), self.distance_m)
        if count < 3:
            return None
        n, d = _least_squares_plane(mean, cov)
        return (n, d) if n[2] >= self.min_nz else (n0, float(d0))


def _least_squares_plane(mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, float]:
    """The plane through mean along the two largest principal directions of cov, normal up."""
    _, vec = np.linalg.eigh(cov)
    n = vec[:, 0] * np.sign(vec[2, 0] + 1e-12)
    return n, float(-n @ mean)


@njit(cache=True)
def _best_plane(sub, tri, min_nz, dist):
    """Of the planes through the point triples tri (indices into sub) that tilt at most to min_nz, the one
    with the most points of sub within dist (the first of equals): (found, normal up, d)."""
    best, best_n, best_d = -1, np.zeros(3), 0.0
    for h in range(len(tri)):
        a, b, c = sub[tri[h, 0]], sub[tri[h, 1]], sub[tri[h, 2]]
        n = np.cross(b - a, c - a)
        norm = np.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
        if norm <= 1e-9:
            continue
        n = n / norm
        if n[2] + 1e-12 < 0:
            n = -n
        if n[2] < min_nz:
            continue
        d = -(n[0] * a[0] + n[1] * a[1] + n[2] * a[2])
        count = 0
        for i in range(len(sub)):
            if abs(sub[i, 0] * n[0] + sub[i, 1] * n[1] + sub[i, 2] * n[2] + d) < dist:
                count += 1
        if count > best:
            best, best_n, best_d = count, n, d
    return best >= 0, best_n, best_d


@njit(cache=True)
def _candidates(xyz, max_range, max_z, has_prior, n, d, band):
    """Indices of the points that may be ground: near, below the sensor, and near the prior plane if any."""
    out = np.empty(len(xyz), dtype=np.int64)
    m = 0
    for i in range(len(xyz)):
        x, y, z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        if np.sqrt(x * x + y * y) < max_range and z < max_z:
            if not has_prior or abs(x * n[0] + y * n[1] + z * n[2] + d) < band:
                out[m] = i
                m += 1
    return out[:m]


@njit(cache=True)
def _close_moments(xyz, idx, n, d, dist):
    """Count, mean and covariance of the points xyz[idx] within dist of the plane (n, d)."""
    m = 0
    mean = np.zeros(3)
    close = np.empty(len(idx), dtype=np.bool_)
    for j in range(len(idx)):
        i = idx[j]
        close[j] = abs(xyz[i, 0] * n[0] + xyz[i, 1] * n[1] + xyz[i, 2] * n[2] + d) < dist
        if close[j]:
            m += 1
            for a in range(3):
                mean[a] += xyz[i, a]
    mean /= max(m, 1)
    cov = np.zeros((3, 3))
    for j in range(len(idx)):
        if close[j]:
            i = idx[j]
            for a in range(3):
                for b in range(3):
                    cov[a, b] += (xyz[i, a] - mean[a]) * (xyz[i, b] - mean[b])
    return m, mean, cov / max(m, 1)


@njit(cache=True)
def _below(xyz, height, dist, dist_per_m):
    out = np.empty(len(xyz), dtype=np.bool_)
    for i in range(len(xyz)):
        out[i] = on_ground(height[i], xyz[i, 0], xyz[i, 1], dist, dist_per_m)
    return out
