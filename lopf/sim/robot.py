"""The robot that carries the sensor: where its base is at any time (static, on a scripted path, or trailing
the target along the target's own path), the sensor's mounting, and an optional quadruped-like vibration."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lopf.sim.meshes import pose
from lopf.sim.people import Path
from lopf.sim.world import Ground
from lopf.tracking.ukf import wrap_angle


@dataclass
class Mount:
    height_m: float = 0.9  # sensor above the ground
    tilt_deg: float = 0.0  # pitch, positive looks down
    x_m: float = 0.0  # ahead of the base's centre

    def T_base_sensor(self) -> np.ndarray:
        return pose(x=self.x_m, z=self.height_m, pitch=np.radians(self.tilt_deg))


@dataclass
class Vibration:
    """A trotting gait's body motion: roll and pitch oscillations and a bounce at the gait frequency."""

    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    bounce_m: float = 0.0
    freq_hz: float = 2.5

    def T(self, t: float) -> np.ndarray:
        w = 2 * np.pi * self.freq_hz * t
        return pose(
            z=self.bounce_m * np.sin(2 * w),
            roll=np.radians(self.roll_deg) * np.sin(w),
            pitch=np.radians(self.pitch_deg) * np.sin(w + 0.7),
        )


class Robot:
    """Base pose over time. `xy_yaw(t)` is the motion on the ground; the base sits on the ground, tilted with
    its slope."""

    def __init__(self, ground: Ground, mount: Mount | None = None, vibration: Vibration | None = None):
        self.ground, self.mount, self.vibration = ground, mount or Mount(), vibration
        self._T_bs = self.mount.T_base_sensor()

    def xy_yaw(self, t: float) -> tuple[float, float, float]:
        raise NotImplementedError

    def T_world_base(self, t: float) -> np.ndarray:
        x, y, yaw = self.xy_yaw(t)
        gx, gy = self.ground.gradient(x, y)
        c, s = np.cos(yaw), np.sin(yaw)
        pitch = np.arctan(c * gx + s * gy)  # slope along the heading: nose up when climbing
        roll = np.arctan(-(-s * gx + c * gy))
        T = pose(x=x, y=y, z=float(self.ground.z(x, y)), yaw=yaw, pitch=-pitch, roll=roll)
        return T if self.vibration is None else T @ self.vibration.T(t)

    def T_world_sensor(self, t: float) -> np.ndarray:
        return self.T_world_base(t) @ self._T_bs


class StaticRobot(Robot):
    def __init__(self, ground: Ground, x: float, y: float, yaw: float, **kw):
        super().__init__(ground, **kw)
        self.pose2d = (x, y, yaw)

    def xy_yaw(self, t: float) -> tuple[float, float, float]:
        return self.pose2d


class PathRobot(Robot):
    """Drives along a path of waypoints (speeds, pauses) like a walker."""

    def __init__(self, ground: Ground, path: Path, **kw):
        super().__init__(ground, **kw)
        self.path = path

    def xy_yaw(self, t: float) -> tuple[float, float, float]:
        xy, _, _ = self.path.state(t)
        return float(xy[0, 0]), float(xy[0, 1]), float(self.path.heading(t)[0])


class TrailingRobot(Robot):
    """Trails a walker along the walker's own path, `distance_m` of path behind, starting from `start`: a
    scripted stand-in for a following controller (the closed loop replaces it).

    A reference point moves along the path: it waits while moving on would bring it closer than `min_gap_m` to
    the walker, and never moves faster than `max_speed_mps` (after a wait it catches up at that speed). The robot
    is a unicycle that tracks this reference (Kanayama's tracking law: forward speed and turn rate from the
    error in the robot's own frame), within `max_speed_mps`, `max_turn_radps`, `max_accel_mps2` and
    `max_decel_mps2`, changing its turn rate by at most `max_turn_accel_radps2`: it never moves sideways, cuts
    a sharp corner of the walker's path on an arc, and turns on the spot towards the walker while it waits. Its
    motion is solved once on a 50 Hz grid."""

    DT = 0.02

    def __init__(
        self,
        ground: Ground,
        walker: Path,
        start: tuple[float, float],
        distance_m: float = 1.5,
        min_gap_m: float = 1.0,
        duration_s: float = 600.0,
        max_speed_mps: float = 2.0,
        max_turn_radps: float = 1.5,
        max_accel_mps2: float = 1.5,
        max_decel_mps2: float = 3.0,
        max_turn_accel_radps2: float = 3.0,
        **kw,
    ):
        super().__init__(ground, **kw)
        self.walker, self.distance = walker, distance_m
        self.track = Path(np.vstack([start, walker.points]), speeds=1.0, pauses=0.0)
        lead = float(np.linalg.norm(np.asarray(start) - walker.points[0]))
        dt = self.DT
        self._t = np.arange(0.0, duration_s + 1.0, dt)
        where, _, s_walker = walker.state(self._t)
        arc = np.empty(len(self._t))
        prev, reach = 0.0, max_speed_mps * dt
        for k, (s_w, w) in enumerate(zip(s_walker, where, strict=True)):
            want = min(max(prev, s_w + lead - distance_m), prev + reach)
            if want > prev and np.hypot(*(self.track.at_arclength(want)[0] - w)) < min_gap_m:
                want = prev
            arc[k] = prev = want
        # the reference: its point, speed and heading (along the path, a chord of +-0.4 m; towards the walker
        # while it waits)
        ref = self.track.at_arclength(arc)
        d = self.track.at_arclength(arc + 0.4) - self.track.at_arclength(arc - 0.4)
        v_ref = np.diff(arc, prepend=arc[0]) / dt
        waiting = v_ref < 1e-3
        d[waiting] = where[waiting] - ref[waiting]
        still = np.hypot(d[:, 0], d[:, 1]) < 1e-6
        d[still] = np.array([1.0, 0.0])
        yaw_ref = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        w_ref = np.clip(np.diff(yaw_ref, prepend=yaw_ref[0]) / dt, -max_turn_radps, max_turn_radps)
        self._xy, self._yaw = self._pursue(
            ref,
            yaw_ref,
            v_ref,
            w_ref,
            max_speed_mps,
            max_turn_radps,
            max_accel_mps2,
            max_decel_mps2,
            max_turn_accel_radps2,
        )

    def _pursue(self, ref, yaw_ref, v_ref, w_ref, v_max, w_max, accel, decel, alpha, kx=2.0, ky=4.0, kth=3.0):
        """Unicycle poses (xy (T, 2), unwrapped yaw (T,)) tracking the reference on the grid."""
        dt = self.DT
        n = len(ref)
        xy, yaw = np.empty((n, 2)), np.empty(n)
        x, y, th, v, w = float(ref[0, 0]), float(ref[0, 1]), float(yaw_ref[0]), 0.0, 0.0
        for k in range(n):
            xy[k], yaw[k] = (x, y), th
            c, s = np.cos(th), np.sin(th)
            dx, dy = ref[k, 0] - x, ref[k, 1] - y
            ex, ey = c * dx + s * dy, -s * dx + c * dy
            eth = float(wrap_angle(yaw_ref[k] - th))
            want_v = v_ref[k] * np.cos(eth) + kx * ex
            want_v *= max(np.cos(eth), 0.0)  # far off the heading: turn first
            want_v = min(max(want_v, 0.0), v_max)
            v = min(max(want_v, v - decel * dt), v + accel * dt)
            want_w = w_ref[k] + v_ref[k] * ky * ey + kth * np.sin(eth)
            want_w = min(max(want_w, -w_max), w_max)
            w = min(max(want_w, w - alpha * dt), w + alpha * dt)
            x, y, th = x + v * np.cos(th) * dt, y + v * np.sin(th) * dt, th + w * dt
        return xy, yaw

    def xy_yaw(self, t: float) -> tuple[float, float, float]:
        x = float(np.interp(t, self._t, self._xy[:, 0]))
        y = float(np.interp(t, self._t, self._xy[:, 1]))
        yaw = float(np.interp(t, self._t, self._yaw))
        return x, y, float(wrap_angle(yaw))
