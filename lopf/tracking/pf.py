"""A particle filter per person, the alternative to the UKF (`tracking.filter: pf`), after the camera trackers
in ../shared/papers adapted to LiDAR: particles over ground position and velocity [x, y, vx, vy] move with
constant velocity and Gaussian noise (the paper's eq. 11-12); each is weighted by how well the frame's
detections near it fit, in position and in appearance — the Hellinger distance (eq. 13) between the track's
template histograms and a detection's (its intensity bands and its 14 × 7 shape histogram f3) — and the weights
carry over from frame to frame (eq. 15); the estimate is the weighted mean (eq. 16). Particles are resampled
(systematic) when too few carry the weight, and spread anew around the detection when none fits.
"""

from __future__ import annotations

import numpy as np


def hellinger(h1: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """Hellinger distance (eq. 13) between histograms along the last axis (broadcast), each normalised."""
    a = h1 / np.maximum(h1.sum(axis=-1, keepdims=True), 1e-12)
    b = h2 / np.maximum(h2.sum(axis=-1, keepdims=True), 1e-12)
    return np.sqrt(np.clip(1.0 - np.sqrt(a * b).sum(axis=-1), 0.0, 1.0))


def appearance_distance(a: np.ndarray, b: np.ndarray, split: int) -> np.ndarray:
    """Mean of the Hellinger distances of the two histograms packed in each appearance vector: [:split] and
    [split:]."""
    return 0.5 * (hellinger(a[..., :split], b[..., :split]) + hellinger(a[..., split:], b[..., split:]))


class ParticleBank:
    """Particles (T, N, 4) and weights (T, N) of all tracks; templates (T, A) of their appearance."""

    def __init__(
        self,
        n_particles: int = 300,
        accel_noise: float = 1.0,
        meas_sigma_m: float = 0.1,
        init_pos_sigma_m: float = 0.15,
        appearance_sigma: float = 0.25,
        template_rate: float = 0.1,
        split: int = 8,
        seed: int = 0,
    ):
        self.n, self.q, self.r = n_particles, accel_noise, meas_sigma_m
        self.init_sigma, self.app_sigma, self.rate, self.split = (
            init_pos_sigma_m,
            appearance_sigma,
            template_rate,
            split,
        )
        self.rng = np.random.default_rng(seed)
        self.p = np.zeros((0, self.n, 4))
        self.w = np.zeros((0, self.n))
        self.template: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.p)

    def _spread(self, xy: np.ndarray, sigma: float) -> np.ndarray:
        p = np.zeros((self.n, 4))
        p[:, :2] = xy + self.rng.normal(0.0, sigma, (self.n, 2))
        p[:, 2:] = self.rng.normal(0.0, 0.5, (self.n, 2))
        return p

    def add(self, xy: np.ndarray, appearance: np.ndarray | None = None) -> None:
        self.p = np.concatenate([self.p, self._spread(xy, self.init_sigma)[None]])
        self.w = np.vstack([self.w, np.full(self.n, 1.0 / self.n)])
        a = np.zeros((1, 0)) if appearance is None else appearance[None].astype(np.float64)
        self.template = a if self.template is None or len(self.template) == 0 else np.vstack([self.template, a])

    def keep(self, mask: np.ndarray) -> None:
        self.p, self.w = self.p[mask], self.w[mask]
        if self.template is not None:
            self.template = self.template[mask]

    def predict(self, dt: float) -> None:
        if not len(self.p):
            return
        # white-noise acceleration, as the UKF's process noise
        a = self.rng.normal(0.0, self.q, self.p.shape[:2] + (2,))
        self.p[..., :2] += self.p[..., 2:] * dt + 0.5 * a * dt**2
        self.p[..., 2:] += a * dt

    def _moments(self) -> tuple[np.ndarray, np.ndarray]:
        mean = np.einsum("tn,tnk->tk", self.w, self.p)
        d = self.p - mean[:, None]
        cov = np.einsum("tn,tni,tnj->tij", self.w, d, d)
        return mean, cov

    def gating(self) -> tuple[np.ndarray, np.ndarray]:
        if not len(self.p):
            return np.zeros((0, 2)), np.zeros((0, 2, 2))
        mean, cov = self._moments()
        return mean[:, :2], cov[:, :2, :2] + np.eye(2) * self.r**2

    def appearance_cost(self, appearance: np.ndarray) -> np.ndarray | None:
        """(T, D) squared appearance distance, in units of its sigma, of every detection from every template."""
        if self.template is None or len(self.template) == 0 or len(appearance) == 0:
            return None
        d = appearance_distance(self.template[:, None], appearance[None], self.split)
        return (d / self.app_sigma) ** 2

    def update(self, rows: np.ndarray, z: np.ndarray, appearance=None, candidates=None) -> None:
        """Tracks `rows` take the detections z (M, 2) assigned to them. `candidates` (positions (D, 2), appearance
        (D, A) or None) are all of the frame's detections: a particle's likelihood sums their fits (weighted by
        appearance), so particles near a detection that looks like the track gain over those near one that
        does not."""
        for k, t in enumerate(rows):
            pos = self.p[t, :, :2]
            if candidates is not None and len(candidates[0]):
                cz, ca = candidates
                near = np.linalg.norm(cz - z[k], axis=1) < 1.0
                cz = cz[near]
                fit = np.ones(len(cz))
                if ca is not None and self.template is not None and len(self.template):
                    fit = np.exp(
                        -0.5 * (appearance_distance(self.template[t], ca[near], self.split) / self.app_sigma) ** 2
                    )
                d2 = ((pos[:, None, :] - cz[None]) ** 2).sum(axis=2) / self.r**2
                like = (np.exp(-0.5 * d2) * fit[None]).sum(axis=1)
            else:
                like = np.exp(-0.5 * ((pos - z[k]) ** 2).sum(axis=1) / self.r**2)
            w = self.w[t] * like
            total = w.sum()
            if not np.isfinite(total) or total < 1e-300:  # no particle fits: spread them anew around the detection
                self.p[t] = self._spread(z[k], self.init_sigma)
                self.w[t] = 1.0 / self.n
            else:
                self.w[t] = w / total
                if 1.0 / np.sum(self.w[t] ** 2) < self.n / 2:
                    self._resample(t)
            if appearance is not None and self.template is not None and len(self.template):
                self.template[t] = (1 - self.rate) * self.template[t] + self.rate * appearance[k]

    def _resample(self, t: int) -> None:
        u = (self.rng.random() + np.arange(self.n)) / self.n
        idx = np.minimum(np.searchsorted(np.cumsum(self.w[t]), u), self.n - 1)
        self.p[t] = self.p[t, idx] + self.rng.normal(0.0, [0.01, 0.01, 0.05, 0.05], (self.n, 4))  # roughening
        self.w[t] = 1.0 / self.n

    def end_frame(self) -> None:
        pass

    def position(self) -> np.ndarray:
        return self._moments()[0][:, :2] if len(self.p) else np.zeros((0, 2))

    def velocity(self) -> np.ndarray:
        return self._moments()[0][:, 2:] if len(self.p) else np.zeros((0, 2))

    def covariance(self) -> np.ndarray:
        return self._moments()[1][:, :2, :2] if len(self.p) else np.zeros((0, 2, 2))
