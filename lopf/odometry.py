"""Ego-motion: the pose of the sensor in the world (T_world_sensor) for every frame, so that people are tracked
in the world however the robot moves.

`odometry.mode`:
- `auto`: the frame's own pose when the source has one (the simulator's ground truth), else a fixed sensor;
- `none`: a fixed sensor (the world is the sensor frame);
- `truth`: the source's poses (an error if it has none);
- `kiss_icp`: KISS-ICP registration of every frame (the world is the first sensor frame);
- `poses`: a poses file (`odometry.poses_file`): TUM lines `stamp_s x y z qx qy qz qw`, matched to frames by the
  nearest stamp, or KITTI lines of 12 numbers (a 3 × 4 matrix), one per frame in order.

When KISS-ICP fails on a frame (an exception, too few points, or a step far from the motion so far) the pose
is extrapolated from the last motion instead, the failure is counted and logged once.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from lopf.errors import ConfigError
from lopf.types import Frame

log = logging.getLogger(__name__)


class Odometry:
    def __init__(self, cfg):
        self.cfg, self.mode = cfg, cfg.mode
        self.failures = 0
        self.last = np.eye(4)
        self.delta = np.eye(4)
        self.last_ns: int | None = None
        self._icp = None
        self._poses: tuple[np.ndarray | None, np.ndarray] | None = None
        if self.mode == "poses":
            self._poses = read_poses(Path(cfg.poses_file)) if cfg.poses_file else None
            if self._poses is None:
                raise ConfigError("odometry.mode is 'poses' but odometry.poses_file is empty")
        if self.mode == "kiss_icp":
            self._icp = self._make_icp()

    def _make_icp(self):
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP

        c = KISSConfig()
        c.mapping.voxel_size = self.cfg.voxel_size_m
        c.data.max_range, c.data.min_range = self.cfg.max_range_m, self.cfg.min_range_m
        c.data.deskew = self.cfg.deskew
        c.registration.max_num_threads = 1
        return KissICP(c)

    def reset(self) -> None:
        self.__init__(self.cfg)

    def pose(self, frame: Frame) -> np.ndarray:
        """T_world_sensor of this frame."""
        if self.mode == "none":
            return np.eye(4)
        if self.mode in ("auto", "truth"):
            if frame.T_world_sensor is not None:
                return np.asarray(frame.T_world_sensor, dtype=np.float64)
            if self.mode == "truth":
                raise ConfigError(
                    f"frame {frame.index}: odometry.mode 'truth' needs poses from the source; it has none"
                )
            return np.eye(4)
        if self.mode == "poses":
            return self._from_file(frame)
        return self._register(frame)

    def _from_file(self, frame: Frame) -> np.ndarray:
        stamps, poses = self._poses
        if stamps is None:
            if frame.index >= len(poses):
                raise ConfigError(
                    f"{self.cfg.poses_file}: {len(poses)} poses, but the recording has frame {frame.index}"
                )
            return poses[frame.index]
        i = int(np.argmin(np.abs(stamps - frame.stamp_ns * 1e-9)))
        return poses[i]

    def _register(self, frame: Frame) -> np.ndarray:
        if self.last_ns is not None and frame.stamp_ns <= self.last_ns:
            return self.last  # out of order or repeated: the pose stays
        self.last_ns = frame.stamp_ns
        xyz = frame.xyz.astype(np.float64)
        ok = np.isfinite(xyz).all(axis=1)
        xyz = xyz[ok]
        if "t" in frame.points.dtype.names and self.cfg.deskew:
            t = frame.points["t"][ok].astype(np.float64)
            span = float(t.max() - t.min()) if len(t) else 0.0
            stamps = (t - t.min()) / span if span > 0 else np.zeros(len(xyz))
        else:
            stamps = np.zeros(len(xyz))
        guess = _rigid(self.last @ self.delta)
        try:
            if len(xyz) < self.cfg.min_points:
                raise ValueError(f"{len(xyz)} points")
            self._icp.register_frame(xyz, stamps)
            pose = np.asarray(self._icp.last_pose, dtype=np.float64)
            step = np.linalg.norm((np.linalg.inv(guess) @ pose)[:3, 3])
            if not np.isfinite(pose).all() or step > self.cfg.max_jump_m:
                raise ValueError(f"a jump of {step:.2f} m from the motion so far")
        except Exception as err:  # kiss-icp raises from C++; anything it does wrong is a failed frame
            self.failures += 1
            if self.failures == 1:
                log.warning("frame %d: odometry failed (%s); extrapolating the last motion", frame.index, err)
            pose = guess
            self._icp = self._restart(pose)
        self.delta = _rigid(np.linalg.inv(self.last) @ pose)
        self.last = pose
        return pose

    def _restart(self, pose: np.ndarray):
        """A fresh registration that continues from `pose` (its map starts empty)."""
        icp = self._make_icp()
        icp.last_pose = _rigid(pose)
        icp.last_delta = _rigid(self.delta)
        return icp


def _rigid(T: np.ndarray) -> np.ndarray:
    """T with its rotation made exactly orthonormal (KISS-ICP aborts the process on one that is not)."""
    u, _, vt = np.linalg.svd(T[:3, :3])
    R = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R, T[:3, 3]
    return out


def read_poses(path: Path) -> tuple[np.ndarray | None, np.ndarray]:
    """(stamps in s or None, poses (N, 4, 4)) of a TUM or KITTI poses file."""
    try:
        rows = [line.split() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]
        values = np.array(rows, dtype=np.float64)
    except OSError as err:
        raise ConfigError(f"{path}: cannot read poses: {err.strerror or err}") from None
    except ValueError:
        raise ConfigError(f"{path}: poses must be lines of numbers (TUM: 8 per line, KITTI: 12)") from None
    if values.ndim != 2 or values.shape[1] not in (8, 12) or len(values) == 0:
        raise ConfigError(f"{path}: poses must be lines of 8 (TUM) or 12 (KITTI) numbers")
    n = len(values)
    T = np.tile(np.eye(4), (n, 1, 1))
    if values.shape[1] == 12:
        T[:, :3, :] = values.reshape(n, 3, 4)
        return None, T
    x, y, z, w = values[:, 4], values[:, 5], values[:, 6], values[:, 7]
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    T[:, 0, :3] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], 1)
    T[:, 1, :3] = np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], 1)
    T[:, 2, :3] = np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1)
    T[:, :3, 3] = values[:, 1:4]
    return values[:, 0], T
