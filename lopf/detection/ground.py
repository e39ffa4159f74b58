"""The ground plane by RANSAC, fitted only on points below the sensor and near it, with last frame's plane as a
prior: candidates are drawn from a band around it, and it stands in when a frame has no fit (paper §III-A-1)."""

from __future__ import annotations

import numpy as np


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
        plane = self._ransac(xyz)
        if plane is not None:
            self.plane = plane
        if self.plane is None:
            return None
        n, d = self.plane
        return xyz @ n + d

    def is_ground(self, xyz: np.ndarray, height: np.ndarray) -> np.ndarray:
        """Points on the ground or below it (noise under the floor), within a range-dependent tolerance."""
        r = np.hypot(xyz[:, 0], xyz[:, 1])
        return height < self.distance_m + self.distance_per_m * r

    def _ransac(self, xyz: np.ndarray) -> tuple[np.ndarray, float] | None:
        r = np.hypot(xyz[:, 0], xyz[:, 1])
        cand = (r < self.candidate_range_m) & (xyz[:, 2] < -self.below_sensor_m)
        if self.plane is not None:
            n, d = self.plane
            cand &= np.abs(xyz @ n + d) < self.prior_band_m
        pts = xyz[cand]
        if len(pts) < 20:
            return None
        sub = pts[self.rng.integers(0, len(pts), self.sample)] if len(pts) > self.sample else pts
        tri = sub[self.rng.integers(0, len(sub), (self.iterations, 3))]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(normal, axis=1)
        ok = norm > 1e-9
        normal = normal[ok] / norm[ok, None]
        normal *= np.sign(normal[:, 2:3] + 1e-12)  # up
        keep = normal[:, 2] >= self.min_nz
        if not keep.any():
            return None
        normal, tri = normal[keep], tri[ok][keep]
        d = -np.sum(normal * tri[:, 0], axis=1)
        inliers = np.abs(sub @ normal.T + d) < self.distance_m  # (sample, hypotheses)
        best = int(np.argmax(inliers.sum(axis=0)))
        n0, d0 = normal[best], d[best]
        close = pts[np.abs(pts @ n0 + d0) < self.distance_m]
        if len(close) < 3:
            return None
        n, d = _least_squares_plane(close)
        return (n, d) if n[2] >= self.min_nz else (n0, float(d0))


def _least_squares_plane(pts: np.ndarray) -> tuple[np.ndarray, float]:
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    n = vt[-1] * np.sign(vt[-1][2] + 1e-12)
    return n, float(-n @ c)
