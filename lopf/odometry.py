"""Ego-motion: the pose of the sensor in the world (T_world_sensor) for every frame, so that people are tracked
in the world however the robot moves.

`odometry.mode`:
- `auto`: the frame's own pose when the source has one (the simulator's ground truth), else a fixed sensor;
- `none`: a fixed sensor (the world is the sensor frame);
- `truth`: the source's poses (an error if it has none);
- `kiss_icp`: KISS-ICP registration of every frame (the world is the first sensor frame);
- `poses`: a poses file (`odometry.poses_file`): TUM lines `stamp_s x y z qx qy qz qw`, matched to frames by the
  nearest stamp, or KITTI lines of 12 numbers (a 3 × 4 matrix), one per frame in order.

With `odometry.ground: drop` (the default), KISS-ICP registers only the points the detector does not call ground,
and only within `odometry.max_range_m` (30 m): a spinning LiDAR's rings on the ground move with it and hold the
estimate back (outdoors, where they are most of a scan, KISS-ICP saw half the distance driven), and past the
detector's region of interest (32 m) nothing is told ground (`scripts/odometry_error.py`, README).

With `odometry.level` (on by default) each sweep is levelled by its ground before it is registered, part by part
in time: a legged robot rolls and pitches by degrees within one sweep, which bends it, and KISS-ICP, undoing a
constant motion over the sweep, lost its way (`vibration`: 2.75 → 0.19 m RMS over 150 frames). The world frame's
z axis is then the ground's normal at the first frame, not the first sensor frame's z.

When KISS-ICP fails on a frame (an exception, too few points, a step far from the motion so far, or a motion
faster than any robot makes: `max_speed_mps`, `max_turn_radps`) the pose is extrapolated from the last motion
instead, the failure is counted and logged once. Without the bound on speed, registrations each within
`max_jump_m` of the motion so far added up, and the extrapolated motion with them: in `campus-follow` the world
frame ran away at 6 m/s. The checks are gross (2 m, 10 m/s, 10 rad/s): KISS-ICP's single-frame steps are noisy
by up to 0.3 m, so a robot's own bounds rejected good frames, and each restart on an empty map kept the error it
started from (README, "Ego-motion outdoors").
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from numba import njit

from lopf.errors import ConfigError, LopfError
from lopf.types import Frame

log = logging.getLogger(__name__)

LEVELLED = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<f4")])  # a sweep levelled by its ground
SHARED = np.dtype(LEVELLED.descr + [("keep", "u1"), ("ground", "u1")])  # a frame handed to the odometry process


class Odometry:
    """`pose(frame)` per frame. With `odometry.background`, KISS-ICP runs in its own process, off the frame loop
    (lopf live's default): a frame is handed over when the registration is free, and its pose is predicted from
    the last registered frames (their motion carried on to this frame's stamp)."""

    def __init__(self, cfg):
        self.cfg, self.mode = cfg, cfg.mode
        self._poses: tuple[np.ndarray | None, np.ndarray] | None = None
        self._reg: Registration | BackgroundRegistration | None = None
        if self.mode == "poses":
            self._poses = read_poses(Path(cfg.poses_file)) if cfg.poses_file else None
            if self._poses is None:
                raise ConfigError("odometry.mode is 'poses' but odometry.poses_file is empty")
        if self.mode == "kiss_icp":
            self._reg = BackgroundRegistration(cfg) if cfg.background else Registration(cfg)

    @property
    def failures(self) -> int:
        """Frames whose registration failed (their pose was extrapolated)."""
        return self._reg.failures if self._reg is not None else 0

    def reset(self) -> None:
        defer = isinstance(self._reg, BackgroundRegistration) and self._reg.defer
        self.close()
        self.__init__(self.cfg)
        if defer:
            self.defer_hand_over()

    def close(self) -> None:
        if isinstance(self._reg, BackgroundRegistration):
            self._reg.close()

    def defer_hand_over(self) -> None:
        """Registration in the background: `pose` no longer hands its frame over; `hand_over` does."""
        if isinstance(self._reg, BackgroundRegistration):
            self._reg.defer = True

    def hand_over(self) -> None:
        """Registration in the background, with `defer_hand_over`: hand the last frame over now."""
        if isinstance(self._reg, BackgroundRegistration):
            self._reg.hand_over()

    def pose(self, frame: Frame, ground: np.ndarray | None = None, people: np.ndarray | None = None) -> np.ndarray:
        """T_world_sensor of this frame; `ground`: which of its points the detector calls ground; `people`: which
        belong to people it found (they move: kept out of the registration with `odometry.drop_people`)."""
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
        keep = ~ground if self.cfg.ground == "drop" and ground is not None else None
        if self.cfg.drop_people and people is not None and people.any():
            keep = ~people if keep is None else keep & ~people
        return self._reg.pose(frame, keep, ground)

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


LEVEL_PARTS = 12  # a sweep is levelled in this many parts by time (a VLP-16 at 10 Hz: 8 ms, 30° of azimuth each)
LEVEL_RANGE_M = 20.0  # a part's ground is fitted on ground points within this range ...
LEVEL_MIN_POINTS = 60  # ... at least this many
LEVEL_MIN_SPREAD_M = 0.5  # ... spread this far across (the lowest ring on a wall is a line, not a plane)
LEVEL_MAX_TILT_DEG = 10.0  # a part's ground tilted more than this from the whole sweep's is not believed
LEVEL_MIN_SHARE = 0.75  # a sweep is levelled only when at least this share of its parts have a ground of their own


def level_sweep(points: np.ndarray, ground: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The sweep levelled by its ground, part by part: a legged robot rolls and pitches by degrees within one
    sweep (a trot at 2-3 Hz), which bends the sweep; KISS-ICP, undoing a constant motion over it, cannot follow
    and loses its way (`vibration`). Each part of the sweep by time (`LEVEL_PARTS`) gets the plane of the ground
    points (`ground`, the detector's) in it, refined on the points near that plane, and is turned so that its
    plane is level and moved so that it lies at the whole sweep's height; a part without a trustworthy plane takes
    the whole sweep's. Returns (x, y, z, t of the levelled points, in the order given; `L`, the transform of the
    sweep's first part into the levelled frame: T_world_sensor = T_world_levelled @ L), or None when the sweep is
    not to be levelled (it is registered as it is): without per-point times, or without ground all round (fewer
    than `LEVEL_MIN_SHARE` of the parts have a plane of their own that agrees with the whole sweep's; in a
    corridor the detector's "ground" can be the walls' lowest rings, whose plane is no floor)."""
    if "t" not in points.dtype.names or not len(points):
        return None
    t = points["t"].astype(np.float64)
    lo, span = float(np.nanmin(t)), float(np.nanmax(t) - np.nanmin(t))
    if not span > 0:
        return None
    parts = np.clip(np.nan_to_num((t - lo) / span * LEVEL_PARTS).astype(np.int64), 0, LEVEL_PARTS - 1)
    x, y, z = (np.ascontiguousarray(points[c], dtype=np.float64) for c in "xyz")
    R, dz = np.empty((LEVEL_PARTS, 3, 3)), np.empty(LEVEL_PARTS)
    out = np.zeros(len(x), LEVELLED)
    ok = _level(
        x, y, z, parts, np.ascontiguousarray(ground, dtype=np.bool_), LEVEL_PARTS, LEVEL_RANGE_M, LEVEL_MIN_POINTS,
        LEVEL_MIN_SPREAD_M, float(np.cos(np.radians(LEVEL_MAX_TILT_DEG))), LEVEL_MIN_SHARE, R, dz,
        out["x"], out["y"], out["z"],
    )  # fmt: skip
    if not ok:
        return None
    out["t"] = points["t"]
    L = np.eye(4)
    L[:3, :3], L[2, 3] = R[0], dz[0]
    return out, L


@njit(cache=True)
def _level(x, y, z, parts, ground, n_parts, max_range, min_points, min_spread, min_cos, min_share, R, dz, ox, oy, oz):
    """level_sweep's work: the planes part by part (moments of the ground points near the sensor, then twice of
    those near each part's plane), the rotations `R` and shifts `dz` that level them, and the points levelled
    (ox, oy, oz). False when the whole sweep has no plane to level by, or fewer than `min_share` of its parts have
    one of their own that agrees with it."""
    S0 = np.zeros(n_parts)
    S1 = np.zeros((n_parts, 3))
    S2 = np.zeros((n_parts, 3, 3))
    normal = np.zeros((n_parts, 3))
    offset = np.zeros(n_parts)
    have = np.zeros(n_parts, dtype=np.bool_)
    near = np.empty(len(x), dtype=np.bool_)  # within range and finite: the points a plane is fitted on
    ranges = np.empty(len(x))
    for i in range(len(x)):
        ranges[i] = np.hypot(x[i], y[i])
        near[i] = ranges[i] < max_range and np.isfinite(z[i])
    for rnd in range(3):  # the ground points, then twice the points near each part's plane
        S0[:], S1[:], S2[:] = 0.0, 0.0, 0.0
        for i in range(len(x)):
            if not near[i]:
                continue
            r = ranges[i]
            k = parts[i]
            if rnd == 0:
                if not ground[i]:
                    continue
            elif not have[k] or abs(normal[k, 0] * x[i] + normal[k, 1] * y[i] + normal[k, 2] * z[i] + offset[k]) >= (
                0.08 + 0.01 * r
            ):
                continue
            p = (x[i], y[i], z[i])
            S0[k] += 1.0
            for a in range(3):
                S1[k, a] += p[a]
                for b in range(3):
                    S2[k, a, b] += p[a] * p[b]
        if rnd == 0:  # the whole sweep's plane first
            n, d, good = _plane(S0.sum(), S1.sum(axis=0), S2.sum(axis=0), min_points, min_spread)
            if not good:
                return False
            whole_n, whole_d = n, d
        for k in range(n_parts):
            n, d, good = _plane(S0[k], S1[k], S2[k], min_points, min_spread)
            if good:
                normal[k], offset[k], have[k] = n, d, True
    own = np.zeros(n_parts, dtype=np.bool_)  # the parts with a plane of their own that agrees with the sweep's
    for k in range(n_parts):
        own[k] = have[k] and normal[k] @ whole_n >= min_cos
    if own.sum() < min_share * n_parts:  # no ground all round: walls' lowest rings, a blend of them, not a floor
        return False
    for k in range(n_parts):
        n, d = (normal[k], offset[k]) if own[k] else (whole_n, whole_d)
        R[k] = _rotation_to_z(n)
        dz[k] = d - whole_d  # turned level, the plane is z = -d; moved to the whole sweep's height
    for i in range(len(x)):
        k = parts[i]
        ox[i] = R[k, 0, 0] * x[i] + R[k, 0, 1] * y[i] + R[k, 0, 2] * z[i]
        oy[i] = R[k, 1, 0] * x[i] + R[k, 1, 1] * y[i] + R[k, 1, 2] * z[i]
        oz[i] = R[k, 2, 0] * x[i] + R[k, 2, 1] * y[i] + R[k, 2, 2] * z[i] + dz[k]
    return True


@njit(cache=True)
def _plane(s0, s1, s2, min_points, min_spread):
    """The least-squares plane (n up, d: n · p + d = 0) from the moments of points, and whether they span one
    (enough points, spread at least min_spread across: the lowest ring on a wall is a line, not a plane)."""
    n = np.array([0.0, 0.0, 1.0])
    if s0 < min_points:
        return n, 0.0, False
    c = s1 / s0
    w, v = np.linalg.eigh(s2 / s0 - np.outer(c, c))
    if np.sqrt(max(w[1], 0.0)) < min_spread:
        return n, 0.0, False
    n = v[:, 0].copy()
    if n[2] < 0:
        n = -n
    return n, -(n @ c), True


@njit(cache=True)
def _rotation_to_z(n):
    """The smallest rotation that takes the unit vector n to +z (Rodrigues' formula)."""
    axis = np.array([n[1], -n[0], 0.0])  # n × z
    s = np.sqrt(axis @ axis)
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    angle = np.arctan2(s, n[2])
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def registration_input(
    points: np.ndarray, deskew: bool, keep: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The finite points of a frame's points (those in `keep`, when given) and their times within the sweep (0..1;
    zeros without per-point times)."""
    xyz = np.stack([points["x"], points["y"], points["z"]], 1).astype(np.float64)
    ok = np.isfinite(xyz.sum(axis=1))
    if keep is not None:
        ok &= keep
    if not ok.all():
        xyz = xyz[ok]
    if "t" in points.dtype.names and deskew and len(xyz):
        t = points["t"][ok].astype(np.float64)
        lo, span = float(t.min()), float(np.ptp(t))
        stamps = (t - lo) / span if span > 0 else np.zeros(len(xyz))
    else:
        stamps = np.zeros(len(xyz))
    return xyz, stamps


DESKEW_FRAMES = 3  # a sweep is deskewed with the mean motion of this many frames before it


def deskew_to_start(xyz: np.ndarray, stamps: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """Points measured at times `stamps` (0..1 over the sweep), each in the sensor frame of its own time, moved into
    the sensor frame of the sweep's first point, the sensor moving by `motion` (4 × 4) over the sweep at a constant
    rate: its rotation vector and translation scaled by each point's time."""
    w, t = _rotation_log(motion[:3, :3]), motion[:3, 3]
    angle = float(np.sqrt(w @ w))
    s = stamps[:, None]
    out = xyz + s * t
    if angle > 1e-9:
        k = w / angle
        kp = np.cross(k, xyz)
        kkp = np.cross(k, kp)
        out += np.sin(s * angle) * kp + (1.0 - np.cos(s * angle)) * kkp
    return out


class _TooFewPoints(ValueError):
    """A frame with too few points to register (the sensor blinded, or a cut frame)."""


class Registration:
    """KISS-ICP on every frame, in this process. A failed frame (an exception, too few points, a jump) gets the
    pose extrapolated from the last motion, halved on every further failed frame in a row (a sensor blinded for
    seconds, by someone standing against it, does not spin the world frame on at the last turn rate). After a
    wrong registration, registration restarts from there on an empty map; a frame with too few points keeps the
    map (nothing wrong went into it), so the next frame with points is registered against it."""

    def __init__(self, cfg, start: np.ndarray | None = None, motion: np.ndarray | None = None):
        """`start`: the pose at the first frame's first point (default the origin); `motion`: the sensor's motion
        over a sweep then (default none known)."""
        self.cfg = cfg
        self.failures = 0
        self.failed_run = 0  # failed frames in a row
        self.last = np.eye(4) if start is None else _rigid(start)
        self.delta = np.eye(4)
        self.last_ns: int | None = None
        self.motions: list[np.ndarray] = []  # the last registered motions, per frame (for deskewing)
        self._icp = self._make_icp()
        if start is not None:
            self._icp.last_pose = self.last
        if motion is not None:
            self.delta = self._icp.last_delta = _rigid(motion)
            self.motions = [self.delta]

    def _make_icp(self):
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP

        c = KISSConfig()
        c.mapping.voxel_size = self.cfg.voxel_size_m
        c.mapping.max_points_per_voxel = self.cfg.max_points_per_voxel
        c.data.max_range, c.data.min_range = self.cfg.max_range_m, self.cfg.min_range_m
        c.data.deskew = False  # lopf deskews (to the sweep's first point, with a steadier motion)
        c.registration.max_num_threads = 1
        return KissICP(c)

    def pose(self, frame: Frame, keep: np.ndarray | None = None, ground: np.ndarray | None = None) -> np.ndarray:
        """The pose of the frame, registering its points (those in `keep`, when given), levelled by the ground
        (`ground`: which points the detector calls ground) with `odometry.level`."""
        return self.register_points(frame.points, frame.stamp_ns, frame.index, keep, ground)

    def register_points(
        self, points: np.ndarray, stamp_ns: int, index: int, keep: np.ndarray | None, ground: np.ndarray | None
    ) -> np.ndarray:
        levelled = level_sweep(points, ground) if self.cfg.level and ground is not None else None
        if levelled is not None:
            points, L = levelled  # the levelled sweep's pose is registered; the sensor stood tilted by L in it
        xyz, stamps = registration_input(points, self.cfg.deskew, keep)
        if len(self.motions) and len(stamps) and np.ptp(stamps) > 0:
            xyz = deskew_to_start(xyz, stamps, self._steady_motion())
        pose = self.register(xyz, np.zeros(len(xyz)), stamp_ns, index)
        return pose if levelled is None else pose @ L

    def _steady_motion(self) -> np.ndarray:
        """The mean of the last DESKEW_FRAMES registered motions (rotation vectors and translations averaged): a
        single frame's motion from KISS-ICP is noisy by centimetres, most under a legged robot's trot."""
        w = np.mean([_rotation_log(m[:3, :3]) for m in self.motions], axis=0)
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = _rotation_exp(w), np.mean([m[:3, 3] for m in self.motions], axis=0)
        return out

    def register(self, xyz: np.ndarray, stamps: np.ndarray, stamp_ns: int, index: int) -> np.ndarray:
        if self.last_ns is not None and stamp_ns <= self.last_ns:
            return self.last  # out of order or repeated: the pose stays
        dt = None if self.last_ns is None else (stamp_ns - self.last_ns) * 1e-9
        self.last_ns = stamp_ns
        guess = _rigid(self.last @ self.delta)
        try:
            if len(xyz) < self.cfg.min_points:
                raise _TooFewPoints(f"{len(xyz)} points")
            self._icp.register_frame(xyz, stamps)
            pose = np.asarray(self._icp.last_pose, dtype=np.float64)
            step = np.linalg.norm((np.linalg.inv(guess) @ pose)[:3, 3])
            if not np.isfinite(pose).all() or step > self.cfg.max_jump_m:
                raise ValueError(f"a jump of {step:.2f} m from the motion so far")
            if dt:
                motion = np.linalg.inv(self.last) @ pose
                speed, turn = np.linalg.norm(motion[:3, 3]) / dt, _angle(motion[:3, :3]) / dt
                if speed > self.cfg.max_speed_mps or turn > self.cfg.max_turn_radps:
                    raise ValueError(f"a motion of {speed:.1f} m/s, {turn:.1f} rad/s")
        except Exception as err:  # kiss-icp raises from C++; anything it does wrong is a failed frame
            self.failures += 1
            if self.failures == 1:
                log.warning("frame %d: odometry failed (%s); extrapolating the last motion", index, err)
            pose = guess if self.failed_run == 0 else _rigid(self.last @ scaled_motion(self.delta, 0.5))
            self.failed_run += 1
            self.delta = _rigid(np.linalg.inv(self.last) @ pose)
            if isinstance(err, _TooFewPoints):
                self._icp.last_pose, self._icp.last_delta = pose, self.delta  # the map holds none of this frame
            else:
                self._icp = self._restart(pose)
        else:
            self.failed_run = 0
            self.delta = _rigid(np.linalg.inv(self.last) @ pose)
            if dt:  # the motion over one sweep (a frame's time apart)
                self.motions = [*self.motions[-(DESKEW_FRAMES - 1) :], self.delta]
        self.last = pose
        return pose

    def _restart(self, pose: np.ndarray):
        """A fresh registration that continues from `pose` (its map starts empty)."""
        icp = self._make_icp()
        icp.last_pose = _rigid(pose)
        icp.last_delta = _rigid(self.delta)
        return icp


class BackgroundRegistration:
    """Registration in a child process. `pose(frame)` never waits for it: it takes in the poses registered so
    far, hands this frame over if the child is free (else the frame is not registered), and returns the last
    registered pose moved on by the last registered motion, scaled to this frame's stamp. A child that dies
    (KISS-ICP can abort its process) is restarted from the last pose and counted as a failure."""

    READY_S = 60.0  # the child's start (imports) may take this long

    def __init__(self, cfg):
        self.cfg = cfg
        self.restarts = 0
        self._child_failures = 0
        self.registered: list[tuple[int, np.ndarray]] = []  # (stamp_ns, pose): the last two
        self.skipped = 0  # frames handed over while the child was busy
        self._busy = False
        self._last_ns: int | None = None
        self._shm = None  # the points of the frame handed over (shared memory)
        self.inline: Registration | None = None  # when the child cannot be restarted
        self.defer = False  # hand frames over only when hand_over() is called
        self._pending: tuple[Frame, np.ndarray | None] | None = None
        self._start(None)

    def _start(self, pose: np.ndarray | None, motion: np.ndarray | None = None) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_registration_child,
            args=(child, self.cfg.model_dump(), pose, motion),
            daemon=True,
            name="lopf-odometry",
        )
        self._proc.start()
        child.close()
        try:
            ready = self._conn.poll(self.READY_S) and self._conn.recv() == "ready"
        except (EOFError, OSError):
            ready = False
        if not ready:
            self.close()
            raise LopfError(
                f"the odometry process did not start within {self.READY_S:.0f} s (KISS-ICP); set "
                "odometry.background: false to register in the frame loop instead"
            )
        self._busy = False

    def _collect(self, stamp_ns: int | None = None) -> None:
        """Take in the poses the child has registered (restart it, from the pose at `stamp_ns`, if it died)."""
        try:
            while self._conn.poll():
                stamp, pose, failures = self._conn.recv()
                self._busy = False
                self._child_failures = failures
                self.registered = [*self.registered[-1:], (stamp, pose)]
        except (EOFError, OSError):
            self._restart(stamp_ns)

    def _restart(self, stamp_ns: int | None = None) -> None:
        """A new child that starts from the pose predicted at `stamp_ns` (default the last frame's): its first
        frame registers against an empty map, so it keeps the pose it starts from (starting from the last
        registered pose instead set the world frame back by the motion since then)."""
        self.restarts += 1
        log.warning("the odometry process ended; restarting it from the pose predicted now")
        at = self._last_ns if stamp_ns is None else stamp_ns  # set whenever a pose was registered
        last = self.predict(at) if self.registered else None
        motion = self.motion()
        self.close()
        try:
            self._start(last, motion)
        except LopfError as err:  # the run goes on: registration in the frame loop from here
            log.warning("%s; registering in the frame loop from now on", err)
            self.inline = Registration(self.cfg, last, motion)

    def _share(
        self, points: np.ndarray, keep: np.ndarray | None = None, ground: np.ndarray | None = None
    ) -> tuple[str, int, bool, bool, bool]:
        """Copy x, y, z, t and the flags `keep` and `ground` into the shared buffer (grown when too small): (its
        name, points, whether t is real, whether keep and ground were given)."""
        from multiprocessing import shared_memory

        n = len(points)
        if self._shm is None or self._shm.size < n * SHARED.itemsize:
            self._free()
            self._shm = shared_memory.SharedMemory(create=True, size=max(n, 1 << 17) * 2 * SHARED.itemsize)
        buf = np.ndarray(n, SHARED, buffer=self._shm.buf)
        has_t = "t" in points.dtype.names
        for name in ("x", "y", "z", "t"):
            buf[name] = points[name] if name != "t" or has_t else 0.0
        buf["keep"] = True if keep is None else keep
        buf["ground"] = False if ground is None else ground
        return self._shm.name, n, has_t, keep is not None, ground is not None

    def _free(self) -> None:
        if self._shm is not None:
            self._shm.close()
            self._shm.unlink()
            self._shm = None

    def wait(self, timeout_s: float = 10.0) -> None:
        """Until the frame handed over last is registered (or timeout_s)."""
        if self.inline is None and self._busy and self._conn.poll(timeout_s):
            self._collect()

    def pose(self, frame: Frame, keep: np.ndarray | None = None, ground: np.ndarray | None = None) -> np.ndarray:
        if self.inline is None:
            self._collect(frame.stamp_ns)
        if self.inline is None and not self._proc.is_alive() and not self._conn.poll():
            self._restart(frame.stamp_ns)
        if self.inline is not None:
            return self.inline.pose(frame, keep, ground)
        if self._last_ns is None or frame.stamp_ns > self._last_ns:
            self._last_ns = frame.stamp_ns
            if self._busy:
                self.skipped += 1
            else:
                self._pending = (frame, keep, ground)
                if not self.defer:
                    self.hand_over()
        return self.predict(frame.stamp_ns)

    def hand_over(self) -> None:
        """Hand the frame that `pose` took over to the child (with `defer`, the caller says when: lopf live does
        once the frame's command is sent, so that copying it out is not on the command's path, and the
        registration does not run beside the frame's detection)."""
        pending, self._pending = self._pending, None
        if pending is None or self.inline is not None:
            return
        frame, keep, ground = pending
        try:
            self._conn.send((*self._share(frame.points, keep, ground), frame.stamp_ns, frame.index))
            self._busy = True
        except (BrokenPipeError, OSError):
            self._restart()

    @property
    def failures(self) -> int:
        """Failed frames in the child, and restarts of it."""
        return self.restarts + self._child_failures + (self.inline.failures if self.inline else 0)

    def predict(self, stamp_ns: int) -> np.ndarray:
        """The last registered pose carried on to stamp_ns by the last registered motion."""
        if not self.registered:
            return np.eye(4)
        t1, last = self.registered[-1]
        if len(self.registered) < 2 or stamp_ns <= t1:
            return last
        t0, before = self.registered[0]
        return last @ scaled_motion(np.linalg.inv(before) @ last, (stamp_ns - t1) / max(t1 - t0, 1))

    def motion(self) -> np.ndarray | None:
        """The last registered motion (between the last two registered frames), or None."""
        if len(self.registered) < 2:
            return None
        return np.linalg.inv(self.registered[0][1]) @ self.registered[1][1]

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self._proc.join(timeout=2.0)
        if self._proc.is_alive():
            self._proc.kill()
        self._conn.close()
        self._free()


def _registration_child(conn, cfg: dict, start, motion) -> None:
    """The odometry process: registers each frame it is sent and sends back (stamp_ns, pose, failures)."""
    from multiprocessing import shared_memory

    from lopf.config import OdometryConfig

    reg = Registration(OdometryConfig(**cfg), start, motion)
    conn.send("ready")
    shm = None
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg is None:
                return
            name, n, has_t, has_keep, has_ground, stamp_ns, index = msg
            if shm is None or shm.name != name:
                if shm is not None:
                    shm.close()
                shm = shared_memory.SharedMemory(name=name)  # the parent's (its resource tracker too)
            shared = np.ndarray(n, SHARED, buffer=shm.buf).copy()
            keep = shared["keep"].astype(bool) if has_keep else None
            ground = shared["ground"].astype(bool) if has_ground else None
            points = shared[["x", "y", "z", "t"]] if has_t else shared[["x", "y", "z"]]
            pose = reg.register_points(points, stamp_ns, index, keep, ground)
            conn.send((stamp_ns, pose, reg.failures))
    finally:
        if shm is not None:
            shm.close()


def scaled_motion(delta: np.ndarray, f: float) -> np.ndarray:
    """The rigid motion delta applied f times (f may be fractional): its rotation vector and translation scaled.
    Closed form (Rodrigues): it runs on every frame of lopf live, where scipy's Rotation took 0.23 ms."""
    out = np.eye(4)
    out[:3, :3] = _rotation_exp(_rotation_log(delta[:3, :3]) * f)
    out[:3, 3] = delta[:3, 3] * f
    return out


def _angle(R: np.ndarray) -> float:
    """The angle (rad) of the rotation matrix R."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """The rotation vector of the rotation matrix R."""
    angle = _angle(R)
    vee = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * vee  # sin(angle) / angle -> 1
    if np.pi - angle < 1e-3:  # near a half turn the antisymmetric part vanishes: the axis from the symmetric
        B = ((R + R.T) / 2.0 - np.cos(angle) * np.eye(3)) / (1.0 - np.cos(angle))  # = axis axisᵀ
        axis = B[int(np.argmax(np.diag(B)))]
        axis = axis / np.linalg.norm(axis)
        sign = 1.0 if axis @ vee >= 0 else -1.0
        return sign * angle * axis
    return angle / (2.0 * np.sin(angle)) * vee


def _rotation_exp(w: np.ndarray) -> np.ndarray:
    """The rotation matrix of the rotation vector w."""
    angle = float(np.sqrt(w @ w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-9:
        return np.eye(3) + K
    K /= angle
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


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
