"""The unscented Kalman filter of every tracked person, in the world frame (paper §III-B).

Each person has a UKF of their own: filterpy's scaled sigma points (`MerweScaledSigmaPoints`) and the additive
-noise unscented transform of filterpy's `UnscentedKalmanFilter`, step for step (a test checks that both give
the same numbers). The steps run on all tracks of a frame at once, as arrays: filterpy's object per track costs
~0.3 ms a step, too much for ten people inside a 2 ms budget.

Motion models: constant velocity, state [x, y, vx, vy] with white-noise acceleration; and coordinated turn,
state [x, y, v, heading, turn rate] with white-noise acceleration and turn acceleration. The measurement is the
person's position on the ground, [x, y], in both.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints


class MotionModel:
    n: int
    angle: int | None = None  # index of an angle in the state (wrapped in means and residuals)

    def f(self, x: np.ndarray, dt: float) -> np.ndarray:  # (..., n) -> (..., n)
        raise NotImplementedError

    def Q(self, dt: float) -> np.ndarray:
        raise NotImplementedError

    def initial(self, xy: np.ndarray, pos_var: float) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def velocity(self, x: np.ndarray) -> np.ndarray:  # (T, n) -> (T, 2)
        raise NotImplementedError


class ConstantVelocity(MotionModel):
    n = 4

    def __init__(self, accel_noise: float = 1.0, speed_sigma: float = 1.0):
        self.q, self.speed_sigma = accel_noise, speed_sigma

    def f(self, x, dt):
        y = x.copy()
        y[..., 0] += dt * x[..., 2]
        y[..., 1] += dt * x[..., 3]
        return y

    def Q(self, dt):
        q = self.q**2
        a, b, c = dt**4 / 4, dt**3 / 2, dt**2
        return q * np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]])

    def initial(self, xy, pos_var):
        return np.array([xy[0], xy[1], 0.0, 0.0]), np.diag([pos_var, pos_var, self.speed_sigma**2, self.speed_sigma**2])

    def velocity(self, x):
        return x[:, 2:4]


class CoordinatedTurn(MotionModel):
    n = 5
    angle = 3

    def __init__(self, accel_noise: float = 1.0, turn_noise: float = 1.0, speed_sigma: float = 1.0):
        self.q, self.qw, self.speed_sigma = accel_noise, turn_noise, speed_sigma

    def f(self, x, dt):
        px, py, v, th, w = (x[..., i] for i in range(5))
        small = np.abs(w) < 1e-4
        ws = np.where(small, 1.0, w)
        th2 = th + w * dt
        dx = np.where(small, v * np.cos(th) * dt, v / ws * (np.sin(th2) - np.sin(th)))
        dy = np.where(small, v * np.sin(th) * dt, v / ws * (np.cos(th) - np.cos(th2)))
        return np.stack([px + dx, py + dy, v, wrap_angle(th2), w], axis=-1)

    def Q(self, dt):
        q, qw = self.q**2, self.qw**2
        Q = np.zeros((5, 5))
        # the speed and turn rate take white accelerations; position and heading follow them
        Q[0, 0] = Q[1, 1] = q * dt**4 / 4
        Q[2, 2] = q * dt**2
        Q[3, 3] = qw * dt**4 / 4
        Q[3, 4] = Q[4, 3] = qw * dt**3 / 2
        Q[4, 4] = qw * dt**2
        return Q

    def initial(self, xy, pos_var):
        return np.array([xy[0], xy[1], 0.0, 0.0, 0.0]), np.diag(
            [pos_var, pos_var, self.speed_sigma**2, np.pi**2, 0.5**2]
        )

    def velocity(self, x):
        return np.stack([x[:, 2] * np.cos(x[:, 3]), x[:, 2] * np.sin(x[:, 3])], 1)


def wrap_angle(a):
    """The angle a (rad) in [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


class BatchUKF:
    """UKF steps over T tracks at once: states x (T, n), covariances P (T, n, n). The measurement is [x, y]."""

    def __init__(self, model: MotionModel, meas_sigma_m: float = 0.1, alpha=1.0, beta=2.0, kappa=0.0):
        """alpha 1, kappa 0: every sigma point has a positive weight, so covariances stay positive definite."""
        self.model = model
        n = model.n
        self.points = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
        self.Wm, self.Wc = self.points.Wm, self.points.Wc
        self.lam = alpha**2 * (n + self.points.kappa) - n
        self.R = np.eye(2) * meas_sigma_m**2

    def sigmas(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """(T, 2n+1, n) sigma points: filterpy's (rows of the upper Cholesky factor of (lambda + n) P)."""
        n = self.model.n
        try:
            L = np.linalg.cholesky((self.lam + n) * _sym(P))  # lower: its columns are the upper factor's rows
        except np.linalg.LinAlgError:  # rounding made a covariance indefinite: the nearest positive one instead
            L = np.linalg.cholesky((self.lam + n) * _positive(P))
        U = np.swapaxes(L, 1, 2)
        return np.concatenate([x[:, None], x[:, None] + U, x[:, None] - U], axis=1)

    def _mean(self, s: np.ndarray) -> np.ndarray:
        m = np.einsum("k,tkn->tn", self.Wm, s)
        a = self.model.angle
        if a is not None:
            m[:, a] = np.arctan2(self.Wm @ np.sin(s[:, :, a]).T, self.Wm @ np.cos(s[:, :, a]).T)
        return m

    def _cov(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(T, i, j) sums over the sigma points k of Wc[k] a[t, k, i] b[t, k, j]."""
        return np.swapaxes(a * self.Wc[None, :, None], 1, 2) @ b

    def _residual(self, s: np.ndarray, m: np.ndarray) -> np.ndarray:
        d = s - m[:, None]
        a = self.model.angle
        if a is not None:
            d[..., a] = wrap_angle(d[..., a])
        return d

    def predict(
        self, x: np.ndarray, P: np.ndarray, dt: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_prior, P_prior, sigma points of the prior); dt per track or one for all. As filterpy does, the
        sigma points are drawn again from the prior, so that the update sees the process noise."""
        dt = np.broadcast_to(np.asarray(dt, dtype=np.float64), (len(x),))
        s = self.sigmas(x, P)
        if np.all(dt == dt[0]):
            sf = self.model.f(s, float(dt[0]))
            Q = self.model.Q(float(dt[0]))[None]
        else:
            sf = self.model.f(s, dt[:, None])
            Q = np.stack([self.model.Q(float(d)) for d in dt])
        xm = self._mean(sf)
        d = self._residual(sf, xm)
        Pm = _sym(self._cov(d, d) + Q)
        return xm, Pm, self.sigmas(xm, Pm)

    def innovation(self, xm: np.ndarray, sf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(predicted measurement (T, 2), its covariance S (T, 2, 2), cross covariance Pxz (T, n, 2))."""
        zs = sf[:, :, :2]
        zp = np.einsum("k,tkn->tn", self.Wm, zs)
        dz = zs - zp[:, None]
        S = self._cov(dz, dz) + self.R
        Pxz = self._cov(self._residual(sf, xm), dz)
        return zp, S, Pxz

    def update(self, xm, Pm, sf, z: np.ndarray, innovation=None) -> tuple[np.ndarray, np.ndarray]:
        """Posterior of the tracks given their measurements z (T, 2); `innovation`: theirs, when computed already."""
        zp, S, Pxz = self.innovation(xm, sf) if innovation is None else innovation
        K = Pxz @ inv2(S)
        x = xm + np.einsum("tij,tj->ti", K, z - zp)
        a = self.model.angle
        if a is not None:
            x[:, a] = wrap_angle(x[:, a])
        P = Pm - K @ S @ np.swapaxes(K, 1, 2)
        return x, _sym(P)


def inv2(S: np.ndarray) -> np.ndarray:
    """Inverses of 2 x 2 matrices S (..., 2, 2), in closed form."""
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    out = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2)
    return out / (a * d - b * c)[..., None, None]


def _sym(P: np.ndarray) -> np.ndarray:
    return (P + np.swapaxes(P, -1, -2)) / 2


def _positive(P: np.ndarray, floor: float = 1e-9) -> np.ndarray:
    """P (..., n, n) with its eigenvalues raised to at least `floor`."""
    w, V = np.linalg.eigh(_sym(P))
    return np.einsum("...ij,...j,...kj->...ik", V, np.maximum(w, floor), V)


def make_model(name: str, accel_noise: float, turn_noise: float = 1.0) -> MotionModel:
    if name == "cv":
        return ConstantVelocity(accel_noise)
    if name == "ct":
        return CoordinatedTurn(accel_noise, turn_noise)
    raise ValueError(f"unknown motion model {name!r} (cv | ct)")


class UkfBank:
    """The UKFs of all tracks, row by row: states (T, n) and covariances (T, n, n)."""

    def __init__(self, model: MotionModel, meas_sigma_m: float, init_pos_sigma_m: float):
        self.ukf = BatchUKF(model, meas_sigma_m)
        self.model, self.init_var = model, init_pos_sigma_m**2
        self.x, self.P = np.zeros((0, model.n)), np.zeros((0, model.n, model.n))
        self._prior: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._innovation: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # of the prior, this frame

    def __len__(self) -> int:
        return len(self.x)

    def add(self, xy: np.ndarray, appearance: np.ndarray | None = None) -> None:
        x, P = self.model.initial(xy, self.init_var)
        self.x, self.P = np.vstack([self.x, x[None]]), np.concatenate([self.P, P[None]])
        self._prior = self._innovation = None

    def keep(self, mask: np.ndarray) -> None:
        self.x, self.P = self.x[mask], self.P[mask]
        self._prior = self._innovation = None

    def predict(self, dt: float) -> None:
        if len(self.x):
            xm, Pm, sf = self.ukf.predict(self.x, self.P, dt)
            self._prior, self._innovation = (xm, Pm, sf), None
            self.x, self.P = xm, Pm

    def gating(self) -> tuple[np.ndarray, np.ndarray]:
        """Predicted positions (T, 2) and innovation covariances (T, 2, 2)."""
        if not len(self.x):
            return np.zeros((0, 2)), np.zeros((0, 2, 2))
        zp, S, _ = self._prior_innovation()
        return zp, S

    def _prior_innovation(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The innovation of the prior (this frame's prediction; without one, the current state), computed once a
        frame."""
        if self._prior is None:
            self._prior = (self.x, self.P, self.ukf.sigmas(self.x, self.P))
        if self._innovation is None:
            self._innovation = self.ukf.innovation(self._prior[0], self._prior[2])
        return self._innovation

    def appearance_cost(self, appearance: np.ndarray) -> None:
        return None

    def update(self, rows: np.ndarray, z: np.ndarray, appearance=None, candidates=None) -> None:
        if len(rows) == 0:
            return
        zp, S, Pxz = self._prior_innovation()
        xm, Pm, sf = self._prior
        x, P = self.ukf.update(xm[rows], Pm[rows], sf[rows], z, (zp[rows], S[rows], Pxz[rows]))
        self.x[rows], self.P[rows] = x, P

    def end_frame(self) -> None:
        self._prior = self._innovation = None

    def position(self) -> np.ndarray:
        return self.x[:, :2]

    def velocity(self) -> np.ndarray:
        return self.model.velocity(self.x) if len(self.x) else np.zeros((0, 2))

    def covariance(self) -> np.ndarray:
        return self.P[:, :2, :2]
