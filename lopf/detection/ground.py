"""The ground plane by RANSAC, fitted only on points below the sensor and near it, with last frame's plane as a
prior: hypotheses are drawn from a band around it, and it stands in when a frame has no fit (paper §III-A-1).

Indoors the floor is a small share of what lies below the sensor: from 0.9 m a VLP-16's lowest beam (-15°) meets
the floor 3.4 m out, and in a room or a corridor the walls take most of the beams below the horizon first (in the
simulated rooms 5-20% of the points below the sensor are floor). A plane through the rings' lines on the walls or
the tops of boxes, tilted 1-6° and up to 0.5 m above the floor, then held more points than the floor, and with the
prior band around it the floor never came back. Three things keep the plane on the floor:
- candidates lie in `cell_m` squares of the ground whose points, at any height, span less than `flat_m` in z: a
  wall's rings stack up in the same square, a box's side and top too, the floor's do not;
- a hypothesis scores its inliers less `below_weight` for each candidate more than `below_m` under it (the
  ground is the lowest surface; only noise lies under it), on a sample of all candidates, not only those near
  the prior;
- half of the hypotheses are drawn from the lowest `low_share` of the candidates (by height above the prior
  plane, or z), the rest from the band around the prior.
"""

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
        below_m: float = 0.25,
        below_weight: float = 10.0,
        low_share: float = 0.25,
        cell_m: float = 0.25,
        flat_m: float = 0.15,
        seed: int = 0,
    ):
        self.distance_m, self.distance_per_m = distance_m, distance_per_m
        self.iterations, self.sample = iterations, sample
        self.candidate_range_m, self.below_sensor_m = candidate_range_m, below_sensor_m
        self.prior_band_m, self.min_nz = prior_band_m, float(np.cos(np.radians(max_tilt_deg)))
        self.below_m, self.below_weight, self.low_share = below_m, below_weight, low_share
        self.cell_m, self.flat_m = cell_m, flat_m
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.plane: tuple[np.ndarray, float] | None = None

    @classmethod
    def from_config(cls, cfg) -> GroundPlane:
        return cls(**cfg.model_dump())

    def reset(self) -> None:
        """Forget the prior, and draw the same hypotheses as a new plane would: a recording gives the same planes
        whatever came before it."""
        self.plane = None
        self.rng = np.random.default_rng(self.seed)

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
        cand = _candidates(xyz, self.candidate_range_m, -self.below_sensor_m, self.cell_m, self.flat_m)
        if len(cand) < 20:
            return None
        # hypotheses: from the lowest candidates, and (with a prior) from the band around last frame's plane
        if self.plane is not None:
            n, d = self.plane
            ref = xyz[cand] @ n + d
        else:
            ref = xyz[cand, 2]
        pools = [cand[ref <= np.quantile(ref, self.low_share)]]
        if self.plane is not None:
            pools.append(cand[np.abs(ref) < self.prior_band_m])
        pools = [p for p in pools if len(p) >= 3]
        if not pools:
            return None
        tri = np.concatenate(
            [
                pool[self.rng.integers(0, len(pool), (count, 3))]
                for pool, count in zip(pools, _shares(self.iterations, len(pools)), strict=True)
            ]
        )
        sub = cand[self.rng.integers(0, len(cand), self.sample)] if len(cand) > self.sample else cand
        found, n0, d0 = _best_plane(xyz, tri, sub, self.min_nz, self.distance_m, self.below_m, self.below_weight)
        if not found:
            return None
        count, mean, cov = _close_moments(xyz, cand, n0, float(d0), self.distance_m)
        if count < 3:
            return None
        n, d = _least_squares_plane(mean, cov)
        return (n, d) if n[2] >= self.min_nz else (n0, float(d0))


def _shares(total: int, parts: int) -> list[int]:
    """total split into parts near-equal counts (the first ones larger)."""
    return [total // parts + (i < total % parts) for i in range(parts)]


def _least_squares_plane(mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, float]:
    """The plane through mean along the two largest principal directions of cov, normal up."""
    _, vec = np.linalg.eigh(cov)
    n = vec[:, 0] * np.sign(vec[2, 0] + 1e-12)
    return n, float(-n @ mean)


@njit(cache=True)
def _best_plane(xyz, tri, sub, min_nz, dist, below, weight):
    """Of the planes through the point triples xyz[tri] that tilt at most to min_nz, the one with the most points
    of xyz[sub] within dist less `weight` for each more than `below` under it (the first of equals): (found,
    normal up, d)."""
    best, best_n, best_d, found = 0.0, np.zeros(3), 0.0, False
    for h in range(len(tri)):
        a, b, c = xyz[tri[h, 0]], xyz[tri[h, 1]], xyz[tri[h, 2]]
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
        score = 0.0
        for j in range(len(sub)):
            i = sub[j]
            e = xyz[i, 0] * n[0] + xyz[i, 1] * n[1] + xyz[i, 2] * n[2] + d
            if abs(e) < dist:
                score += 1.0
            elif e < -below:
                score -= weight
        if not found or score > best:
            best, best_n, best_d, found = score, n, d, True
    return found, best_n, best_d


@njit(cache=True)
def _candidates(xyz, max_range, max_z, cell, flat):
    """Indices of the points that may be ground: near and below the sensor, in a `cell`-sized square of the
    ground grid whose points (all of them, at any height) span less than `flat` in z (0: any)."""
    w = int(2 * max_range / cell) + 1
    zmin = np.full(w * w, np.inf)
    zmax = np.full(w * w, -np.inf)
    home = np.full(len(xyz), -1, dtype=np.int64)
    for i in range(len(xyz)):
        x, y, z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        if np.sqrt(x * x + y * y) < max_range:
            k = int((x + max_range) / cell) * w + int((y + max_range) / cell)
            home[i] = k
            zmin[k] = min(zmin[k], z)
            zmax[k] = max(zmax[k], z)
    out = np.empty(len(xyz), dtype=np.int64)
    m = 0
    for i in range(len(xyz)):
        k = home[i]
        if k >= 0 and xyz[i, 2] < max_z and (flat <= 0 or zmax[k] - zmin[k] < flat):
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
