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


class GiveWay:
    """People step aside for the robot: a walker whose way passes closer than `clearance_m` to the robot's centre
    sidesteps (across their walk, easing in over `lead_m` before the robot) to pass it at that distance, on the
    side they are on, or on the other where a thing (or someone) is in the way (not at all where both are);
    someone standing steps out of its way when it comes at them (within `look_s`), and keeps that far from it.

    The robot may be driven by lopf's own commands (the closed loop), so its path is not known in advance: the
    sidesteps are integrated forward in time on a grid of `step_s`, each step from where the robot was at the
    step before (never from where it will be), with a reaction time `react_s`, at `side_mps` at most and by at
    most `most_m`.
    Deterministic: the same robot motion gives the same sidesteps whatever times are asked for, in any order.

    `paths` are the walkers' (their sidesteps for each other included); `robot.xy_yaw(t)` the robot's pose;
    `blocks` the footprints of things (centres (M, 2), half sizes (M, 2), yaws (M,)) a sidestep must not enter."""

    def __init__(
        self,
        paths: list[Path],
        robot,
        until_s: float,
        clearance_m: float = 0.9,
        blocks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        step_s: float = 0.05,
        react_s: float = 0.3,
        lead_m: float = 2.0,
        most_m: float = 1.2,
        body_m: float = 0.25,
        apart_m: float = 0.5,
        side_mps: float = 1.0,
        look_s: float = 0.5,
    ):
        self.robot, self.clearance, self.step = robot, clearance_m, step_s
        self.react, self.lead, self.most, self.body, self.apart = react_s, lead_m, most_m, body_m, apart_m
        self.side_mps, self.look_s = side_mps, look_s
        self.grid = np.arange(0.0, until_s + 2 * step_s, step_s)
        states = [p.state(self.grid) for p in paths]
        self.base = np.stack([xy for xy, _, _ in states])  # (N, T, 2)
        self.walking = np.stack([speed > 0 for _, speed, _ in states])  # (N, T)
        heading = np.stack([p.heading(self.grid) for p in paths])
        self.ahead = np.stack([np.cos(heading), np.sin(heading)], -1)  # (N, T, 2)
        self.blocks = blocks if blocks is not None and len(blocks[0]) else None
        self.off = np.zeros((len(self.grid), len(paths), 2))  # sidesteps at the grid times ...
        self.done = 1  # ... known before this step
        self.side = np.zeros(len(paths))  # +1 / -1: the side of the robot each passes on (0: none yet)

    def _blocked(self, xy: np.ndarray, others: np.ndarray) -> bool:
        """Whether a walker at xy (2,) would stand in a thing's footprint grown by a body's radius, or closer than
        `apart_m` to one of the others (M, 2), where they are now (bodies do not pass through each other)."""
        if len(others) and np.hypot(*(others - xy).T).min() < self.apart:
            return True
        if self.blocks is None:
            return False
        centre, half, yaw = self.blocks
        d = xy - centre
        c, s = np.cos(yaw), np.sin(yaw)
        lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        return bool(((np.abs(lx) < half[:, 0] + self.body) & (np.abs(ly) < half[:, 1] + self.body)).any())

    def _wanted(self, k: int, pose: tuple[float, float, float]) -> np.ndarray:
        """(N, 2) the sidesteps wanted at grid step k, from the robot's `pose` then (and where it was the step
        before)."""
        x, y, yaw = pose
        here = np.array([x, y])
        was = np.array(self.robot.xy_yaw(float(self.grid[k - 1]))[:2]) if k else here
        base, ahead, R = self.base[:, k], self.ahead[:, k], self.clearance
        now = base + self.off[k]  # where everyone is
        want = np.zeros_like(base)
        fwd, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        for j in range(len(base)):
            others = np.delete(now, j, axis=0)
            d = base[j] - here
            if not self.walking[j, k]:
                # standing: out of the robot's way (across it) when it is coming at them within `look_s`, else
                # R from it
                ahead_m, across_m = float(d @ fwd), float(d @ left)
                at = across_m + float(self.off[k, j] @ left)
                reach = R + float(np.hypot(*(here - was))) / self.step * self.look_s
                if 0.0 < ahead_m < reach and abs(across_m) < R:
                    side = np.sign(at) if abs(at) > 0.05 else -1.0
                    step = (side * R - across_m) * left
                elif np.hypot(*d) < R:
                    rel = d + self.off[k, j]
                    step = R * rel / max(float(np.hypot(*rel)), 1e-6) - d
                else:
                    continue
                if not self._blocked(base[j] + step, others):
                    want[j] = step
                continue
            # walking: across the walk, to pass R from the robot on the side they are on (they do not pass through
            # it), or on the other while still in its way; from `lead_m` before it (a robot behind them, once
            # it is nearly beside them)
            across = np.array([-ahead[j, 1], ahead[j, 0]])
            along, lateral = float(d @ ahead[j]), float(d @ across)  # along < 0: the robot is ahead of them
            if not -(R + self.lead) < along < R or abs(lateral) >= R:
                continue
            fade = min(1.0, (R + self.lead + along) / self.lead, 2.0 * (R - along) / R)
            at = lateral + float(self.off[k, j] @ across)
            side = np.sign(at) if abs(at) > 0.05 else (self.side[j] or -1.0)
            for s in (side, -side) if abs(at) < 0.3 else (side,):
                step = (s * R - lateral) * fade * across
                beside = here + s * R * across  # where they will pass the robot
                if not (self._blocked(base[j] + step, others) or self._blocked(beside, others)):
                    want[j], self.side[j] = step, s
                    break
        size = np.hypot(want[:, 0], want[:, 1])
        return want * np.minimum(1.0, self.most / np.maximum(size, 1e-9))[:, None]

    def _eased(self, k: int) -> np.ndarray:
        """(N, 2) the sidesteps at grid step k: towards those wanted at step k - 1 with the reaction time, at
        `side_mps` at most; then anyone closer to the robot than the clearance (back on their way, or squeezed)
        moves out to it where nothing is in the way, and two closer than `apart_m` part, at twice that speed at
        most."""
        pose = self.robot.xy_yaw(float(self.grid[k - 1]))
        move = min(1.0, self.step / self.react) * (self._wanted(k - 1, pose) - self.off[k - 1])
        size = np.hypot(move[:, 0], move[:, 1])
        off = self.off[k - 1] + move * np.minimum(1.0, self.side_mps * self.step / np.maximum(size, 1e-9))[:, None]
        here = np.array(pose[:2])
        now = self.base[:, k] + off
        d = now - here
        dist = np.hypot(d[:, 0], d[:, 1])
        for j in np.flatnonzero(dist < self.clearance):
            out = d[j] / max(float(dist[j]), 1e-6) * min(self.clearance - dist[j], 2 * self.side_mps * self.step)
            if not self._blocked(now[j] + out, np.delete(now, j, axis=0)):
                off[j] += out
        # and two who stepped aside into each other part again (their walks keep them `apart_m` apart)
        now = self.base[:, k] + off
        i, j = np.triu_indices(len(now), 1)
        d = now[i] - now[j]
        dist = np.hypot(d[:, 0], d[:, 1])
        close = dist < self.apart
        if close.any():
            part = np.minimum(self.apart - dist[close], 2 * self.side_mps * self.step) / 2
            push = d[close] / np.maximum(dist[close], 1e-6)[:, None] * part[:, None]
            np.add.at(off, i[close], push)
            np.add.at(off, j[close], -push)
        return off

    def offsets(self, times: np.ndarray) -> np.ndarray:
        """(N, len(times), 2) each walker's sidestep at the times (held after the last grid time)."""
        times = np.atleast_1d(np.asarray(times, float))
        last = min(int(np.ceil(times.max() / self.step)), len(self.grid) - 1)
        for k in range(self.done, last + 1):  # step k from the robot at step k - 1
            self.off[k] = self._eased(k)
        self.done = max(self.done, last + 1)
        at = np.clip(times / self.step, 0.0, len(self.grid) - 1.0)
        k0 = np.minimum(np.floor(at).astype(int), len(self.grid) - 2)
        w = (at - k0)[:, None, None]
        return np.transpose(self.off[k0] * (1 - w) + self.off[k0 + 1] * w, (1, 0, 2))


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

    def posed(self, times: np.ndarray, ground_z, shift: np.ndarray | None = None) -> list[tuple[Mesh, float]]:
        """(mesh in the world, heading) at each time; `ground_z(x, y)` gives the floor height; `shift` (T, 2) moves
        the walker aside (a sidestep: the body keeps its heading)."""
        times = np.atleast_1d(np.asarray(times, float))
        xy, speed, s = self.path.state(times)
        if shift is not None:
            xy = xy + shift
        heading = self.path.heading(times)
        phase = 2 * np.pi * s / stride_m(self.body.height_m, np.maximum(speed, 0.3))
        z = ground_z(xy[:, 0], xy[:, 1])
        out = []
        for k, t in enumerate(times):
            mesh = self.rig.mesh(float(phase[k]), float(speed[k]), float(t))
            T = pose(x=xy[k, 0], y=xy[k, 1], z=float(z[k]), yaw=float(heading[k]))
            out.append((mesh.transformed(T), float(heading[k])))
        return out
