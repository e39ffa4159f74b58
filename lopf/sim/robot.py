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
    """Trails a walker along the walker's own path, `distance_m` of path behind, starting from `start`; it waits
    while moving on would bring it closer than `min_gap_m` to the walker. It never drives faster than
    `max_speed_mps` (after a wait it catches up at that speed, instead of jumping along the path) nor turns faster
    than `max_turn_radps` (at a sharp corner of the walker's path it comes round over a few tenths of a second, as
    a robot does, instead of pivoting at up to 5 rad/s).

    It stops when the walker stops and turns where the walker turned: a scripted stand-in for a following
    controller (the closed loop replaces it). Its progress along the path is solved once on a 50 Hz grid."""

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
        **kw,
    ):
        super().__init__(ground, **kw)
        self.walker, self.distance = walker, distance_m
        self.track = Path(np.vstack([start, walker.points]), speeds=1.0, pauses=0.0)
        lead = float(np.linalg.norm(np.asarray(start) - walker.points[0]))
        self._t = np.arange(0.0, duration_s + 1.0, 0.02)
        where, _, s_walker = walker.state(self._t)
        arc = np.empty(len(self._t))
        prev, reach = 0.0, max_speed_mps * 0.02
        for k, (s_w, w) in enumerate(zip(s_walker, where, strict=True)):
            want = min(max(prev, s_w + lead - distance_m), prev + reach)
            if want > prev and np.hypot(*(self.track.at_arclength(want)[0] - w)) < min_gap_m:
                want = prev
            arc[k] = prev = want
        self._arc = arc
        # the heading: along the path (a chord of +-0.4 m), else towards the walker; then limited in rate
        d = self.track.at_arclength(arc + 0.4) - self.track.at_arclength(arc - 0.4)
        still = np.hypot(d[:, 0], d[:, 1]) < 1e-6
        d[still] = where[still] - self.track.at_arclength(arc[still])
        want_yaw = np.arctan2(d[:, 1], d[:, 0])
        yaw = np.empty(len(self._t))
        yaw[0], step = want_yaw[0], max_turn_radps * 0.02
        for k in range(1, len(yaw)):
            turn = wrap_angle(want_yaw[k] - yaw[k - 1])
            yaw[k] = yaw[k - 1] + min(max(turn, -step), step)
        self._yaw = yaw  # unwrapped: interpolated as it is

    def xy_yaw(self, t: float) -> tuple[float, float, float]:
        s = float(np.interp(t, self._t, self._arc))
        here = self.track.at_arclength(s)[0]
        yaw = float(np.interp(t, self._t, self._yaw))
        return float(here[0]), float(here[1]), float(wrap_angle(yaw))
