"""People: an articulated body (legs, pelvis, torso, arms, head, carried things) posed by a walking gait,
moving along a path of waypoints with speeds and pauses.

Proportions follow the usual anthropometric fractions of standing height H; `build` widens the body. The gait
cycle's frequency rises with speed and the stride lengthens, the legs swing from the hips with knee flexion,
the arms swing in opposition; standing people sway slightly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lopf.sim.meshes import Mesh, box, cylinder, ellipsoid, merge, pose


@dataclass
class Path:
    """Waypoints walked in order: segment k runs at speeds[k]; the walker pauses pauses[k] s on reaching point k."""

    points: np.ndarray  # (K, 2)
    speeds: np.ndarray  # (K-1,)
    pauses: np.ndarray  # (K,)
    start_s: float = 0.0  # stands at points[0] until then
    offsets: tuple[np.ndarray, np.ndarray] | None = None  # (times (T,), xy (T, 2)): a sidestep added to the walk

    def __post_init__(self):
        self.points = np.asarray(self.points, float).reshape(-1, 2)
        k = len(self.points)
        self.speeds = np.broadcast_to(np.asarray(self.speeds, float), (max(k - 1, 0),)).copy()
        self.pauses = np.broadcast_to(np.asarray(self.pauses, float), (k,)).copy()
        seg = np.diff(self.points, axis=0)
        self._len = np.linalg.norm(seg, axis=1)
        walk = self._len / np.maximum(self.speeds, 1e-6)
        # timeline: [pause 0, walk 0, pause 1, walk 1, ..., pause K-1]
        durations = np.empty(2 * k - 1)
        durations[0::2], durations[1::2] = self.pauses, walk
        self._t = self.start_s + np.concatenate([[0.0], np.cumsum(durations)])
        self._s = np.concatenate([[0.0], np.cumsum(self._len)])  # arc length at each waypoint

    @property
    def end_s(self) -> float:
        return float(self._t[-1])

    def state(self, t: np.ndarray | float):
        """(xy (N, 2), speed (N,), arc length walked (N,)) at times t."""
        t = np.atleast_1d(np.asarray(t, float))
        n_pts = len(self.points)
        k = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, 2 * n_pts - 2)  # timeline interval
        walking = k % 2 == 1
        point = np.minimum(k // 2, n_pts - 1)  # the waypoint stood at (even intervals)
        xy, s = self.points[point].copy(), self._s[point].copy()
        speed = np.zeros(len(t))
        if walking.any():
            seg = (k[walking] - 1) // 2
            frac = np.clip((t[walking] - self._t[k[walking]]) / (self._t[k[walking] + 1] - self._t[k[walking]]), 0, 1)
            xy[walking] = self.points[seg] + frac[:, None] * (self.points[seg + 1] - self.points[seg])
            s[walking] = self._s[seg] + frac * self._len[seg]
            speed[walking] = self.speeds[seg]
        if self.offsets is not None:
            at, off = self.offsets
            xy = xy + np.stack([np.interp(t, at, off[:, 0]), np.interp(t, at, off[:, 1])], 1)
        return xy, speed, s

    @property
    def length_m(self) -> float:
        return float(self._s[-1])

    def at_arclength(self, s: np.ndarray) -> np.ndarray:
        """(N, 2) points at arc lengths s along the polyline (clamped to its ends)."""
        s = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, self._s[-1])
        if len(self._len) == 0:
            return np.repeat(self.points[:1], len(s), axis=0)
        seg = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._len) - 1)
        frac = (s - self._s[seg]) / np.maximum(self._len[seg], 1e-9)
        return self.points[seg] + frac[:, None] * (self.points[seg + 1] - self.points[seg])

    def heading(self, t: np.ndarray | float, smooth_s: float = 0.35) -> np.ndarray:
        """Direction of travel, smoothed over ±smooth_s; kept while standing."""
        t = np.atleast_1d(np.asarray(t, float))
        ahead, _, s_a = self.state(t + smooth_s)
        behind, _, s_b = self.state(t - smooth_s)
        d = ahead - behind
        moving = np.linalg.norm(d, axis=1) > 1e-3
        out = np.arctan2(d[:, 1], d[:, 0])
        if not moving.all():
            last = self._last_heading(t[~moving])
            out[~moving] = last
        return out

    def _last_heading(self, t: np.ndarray) -> np.ndarray:
        """Heading of the segment walked last before t (the first segment's before any walking)."""
        seg = np.diff(self.points, axis=0)
        if len(seg) == 0:
            return np.zeros(len(t))
        ang = np.arctan2(seg[:, 1], seg[:, 0])
        walked = np.searchsorted(self._t[1::2], t, side="right") - 1  # last segment begun
        return ang[np.clip(walked, 0, len(ang) - 1)]


def keep_apart(
    paths: list[Path], until_s: float, min_m: float, step_s: float = 0.05, smooth_s: float = 0.4, most_m: float = 0.3
) -> None:
    """Sidesteps (`Path.offsets`) that keep the walkers' centres `min_m` apart at all times up to `until_s`: real
    bodies do not pass through each other. Each pair that comes too close is pushed apart along the line between
    them, a walker standing still yielding a quarter as much as one walking; the pushes are smoothed by a
    Gaussian of `smooth_s` (a person starts stepping aside before the other is there) and kept within `most_m`
    (walks keep that clear of things), and repeated until no pair is too close. Deterministic: a scenario replays
    the same."""
    for p in paths:
        p.offsets = None
    if min_m <= 0 or len(paths) < 2:
        return
    t = np.arange(0.0, until_s + step_s, step_s)
    states = [p.state(t) for p in paths]
    base = np.stack([xy for xy, _, _ in states])  # (N, T, 2)
    mobility = np.stack([np.where(speed > 0, 1.0, 0.25) for _, speed, _ in states])  # (N, T)
    half = int(round(2.5 * smooth_s / step_s))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) * step_s / smooth_s) ** 2)
    kernel /= kernel.sum()
    off = np.zeros_like(base)
    for _ in range(60):
        pos = base + off
        push = np.zeros_like(base)
        worst = 0.0
        for i in range(len(paths)):
            for j in range(i + 1, len(paths)):
                d = pos[i] - pos[j]
                dist = np.hypot(d[:, 0], d[:, 1])
                short = min_m - dist
                close = short > 0
                if not close.any():
                    continue
                worst = max(worst, float(short.max()))
                side = d / np.maximum(dist, 1e-6)[:, None]  # along the line between them
                same = dist < 1e-6
                if same.any():  # two at one spot part across the first one's way
                    way = np.gradient(base[i], axis=0)[same]
                    across = np.stack([-way[:, 1], way[:, 0]], 1)
                    n = np.hypot(across[:, 0], across[:, 1])[:, None]
                    side[same] = np.where(n > 1e-9, across / np.maximum(n, 1e-9), [0.0, 1.0])
                share = mobility[i] / (mobility[i] + mobility[j])
                amount = np.where(close, 1.2 * short, 0.0)[:, None] * side
                push[i] += amount * share[:, None]
                push[j] -= amount * (1 - share)[:, None]
        if worst < 0.01:
            break
        for k in range(len(paths)):
            for c in range(2):
                push[k, :, c] = np.convolve(np.pad(push[k, :, c], half, mode="edge"), kernel, mode="valid")
        off += push
        size = np.hypot(off[..., 0], off[..., 1])
        off *= np.minimum(1.0, most_m / np.maximum(size, 1e-9))[..., None]
    for p, o in zip(paths, off, strict=True):
        if np.abs(o).max() > 1e-4:
            p.offsets = (t, o)


@dataclass
class Body:
    height_m: float = 1.75
    build: float = 1.0  # width factor, 0.8 (slim) to 1.3 (broad)
    shirt: float = 40.0  # reflectivity of the upper clothing, 0-100
    trousers: float = 30.0
    skin: float = 45.0
    carry: str = "none"  # none | backpack | handbag | box


CARRY = ("none", "backpack", "handbag", "box")


def stride_m(height_m: float, speed_mps: np.ndarray) -> np.ndarray:
    return height_m * (0.45 + 0.3 * np.asarray(speed_mps))


def _ry(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class Rig:
    """A body's mesh with its limbs re-posed per gait phase. Limbs turn about the body's y axis only (legs and
    arms swing in the walking plane), so each is a rotation and a joint position."""

    def __init__(self, body: Body):
        self.body = body
        H, b = body.height_m, body.build
        self.hip_z, self.shoulder_z = 0.53 * H, 0.81 * H
        self.thigh, self.shin, self.upper, self.fore = 0.245 * H, 0.25 * H, 0.18 * H, 0.15 * H
        fixed = [
            cylinder((0.11 * b, 0.17 * b), 0.1 * H, body.trousers).transformed(pose(z=0.48 * H)),  # pelvis
            cylinder((0.13 * b, 0.2 * b), 0.24 * H, body.shirt).transformed(pose(x=0.01, z=0.57 * H)),
            cylinder(0.05, 0.05 * H, body.skin).transformed(pose(z=self.shoulder_z)),  # neck
            ellipsoid((0.1, 0.085, 0.12), body.skin).transformed(pose(x=0.01, z=0.925 * H)),
        ]  # head
        if body.carry == "backpack":
            fixed.append(box((0.17, 0.32, 0.42), 25.0).transformed(pose(x=-0.13 * b - 0.08, z=0.68 * H)))
        if body.carry == "box":
            fixed.append(box((0.35, 0.4, 0.3), 55.0).transformed(pose(x=0.13 * b + 0.2, z=0.6 * H)))
        self.hip_y, self.shoulder_y = 0.1 * b, 0.2 * b + 0.045
        # limbs in their own frames: z along the limb from the joint
        limbs = []
        for side in (1.0, -1.0):
            limbs += [
                ("thigh", side, cylinder(0.08 * b, self.thigh, body.trousers)),
                ("shin", side, cylinder(0.06 * b, self.shin, body.trousers)),
                ("foot", side, box((0.24, 0.1, 0.07), body.trousers * 0.6)),
                ("upper", side, cylinder(0.05 * b, self.upper, body.shirt)),
                ("fore", side, cylinder(0.042 * b, self.fore, body.skin)),
            ]
            if body.carry == "handbag" and side < 0:
                limbs.append(("bag", side, box((0.3, 0.12, 0.25), 20.0)))
        self.limbs = limbs
        whole = merge(fixed + [m for _, _, m in limbs])
        self.triangles, self.reflectivity = whole.triangles, whole.reflectivity
        self.fixed_v = merge(fixed).vertices
        self._slices, start = [], len(self.fixed_v)
        for _, _, m in limbs:
            self._slices.append(slice(start, start + len(m.vertices)))
            start += len(m.vertices)
        self._v = np.empty((start, 3))
        self._v[: len(self.fixed_v)] = self.fixed_v

    def mesh(self, phase: float, speed: float, t: float) -> Mesh:
        """The body in its own frame (x forward, z up, feet at z = 0) at gait phase `phase` (rad)."""
        carry_box = self.body.carry == "box"
        amp = min(0.42, 0.12 + 0.22 * speed)  # hip swing, rad
        sway = 0.0 if speed > 0.05 else 0.02 * np.sin(2 * np.pi * 0.25 * t)
        joints = {}
        for side in (1.0, -1.0):
            ph = phase + (0.0 if side > 0 else np.pi)
            # angle from straight down (+ forwards) of each segment in the walking plane
            thigh_a = amp * np.sin(ph)
            shin_a = thigh_a - (0.1 + 1.1 * amp * max(0.0, np.sin(ph + 1.2)))  # the knee bends back
            upper_a = 0.5 if carry_box else -0.7 * amp * np.sin(ph)
            fore_a = upper_a + 0.25 + (1.0 if carry_box else 0.0)  # the elbow bends forward
            hip = np.array([0.0, side * self.hip_y + sway, self.hip_z])
            knee = hip + self.thigh * np.array([np.sin(thigh_a), 0.0, -np.cos(thigh_a)])
            ankle = knee + self.shin * np.array([np.sin(shin_a), 0.0, -np.cos(shin_a)])
            shoulder = np.array([0.0, side * self.shoulder_y, self.shoulder_z])
            elbow = shoulder + self.upper * np.array([np.sin(upper_a), 0.0, -np.cos(upper_a)])
            down = {
                k: _ry(np.pi - a)
                for k, a in (("thigh", thigh_a), ("shin", shin_a), ("upper", upper_a), ("fore", fore_a))
            }
            joints[side] = {
                "thigh": (down["thigh"], hip),
                "shin": (down["shin"], knee),
                "foot": (_ry(-shin_a), ankle + np.array([0.05, 0.0, -0.03])),
                "upper": (down["upper"], shoulder),
                "fore": (down["fore"], elbow),
                "bag": (down["fore"], elbow + (self.fore + 0.14) * np.array([np.sin(fore_a), 0.0, -np.cos(fore_a)])),
            }
        for (kind, side, m), sl in zip(self.limbs, self._slices, strict=True):
            R, p = joints[side][kind]
            self._v[sl] = m.vertices @ R.T + p
        return Mesh(self._v.copy(), self.triangles, self.reflectivity)


@dataclass
class Person:
    id: int
    body: Body
    path: Path
    target: bool = False

    def __post_init__(self):
        self.rig = Rig(self.body)

    def posed(self, times: np.ndarray, ground_z) -> list[tuple[Mesh, float]]:
        """(mesh in the world, heading) at each time; `ground_z(x, y)` gives the floor height."""
        times = np.atleast_1d(np.asarray(times, float))
        xy, speed, s = self.path.state(times)
        heading = self.path.heading(times)
        phase = 2 * np.pi * s / stride_m(self.body.height_m, np.maximum(speed, 0.3))
        z = ground_z(xy[:, 0], xy[:, 1])
        out = []
        for k, t in enumerate(times):
            mesh = self.rig.mesh(float(phase[k]), float(speed[k]), float(t))
            T = pose(x=xy[k, 0], y=xy[k, 1], z=float(z[k]), yaw=float(heading[k]))
            out.append((mesh.transformed(T), float(heading[k])))
        return out
