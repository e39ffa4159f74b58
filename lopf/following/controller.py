"""The following controller: a pure function of the target state, the previous command and the limits.

The target is kept `distance_m` ahead (dead band ±`distance_deadband_m`, while the target stands) at bearing 0
(dead band ±`bearing_deadband_deg`): forward speed proportional to the distance error plus the target's own speed
away from the robot, turn rate proportional to the bearing, both limited in size and in change per second (braking
by `max_decel_mps2`, which may exceed `max_accel_mps2`: a base brakes harder than it sets off). No forward motion
while the target is more than `max_forward_bearing_deg` off ahead (turn to it first). A zero command, at once, when
the target is not being tracked, when the newest data is older than `stale_s`. Non-ground points that are not the
target in the corridor ahead cap the forward speed at one from which the robot stops `corridor_length_m` short of
them (`safe_speed`): none when they lie closer, and slower the nearer they are. A robot allowed to back away from a
target that comes too close (`max_reverse_mps`) does so only while the target is within `max_forward_bearing_deg`
of ahead (backing away from someone beside it brings it no farther), and the same corridor behind it caps the
backing speed. Every command carries its reason.

The robot's base is taken to be the sensor frame projected on the ground (x ahead, y left); a mount that turns
the sensor is undone by the driver before the controller sees the target.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lopf.types import Command, CommandReason, TargetState, TargetStatus

FOLLOWED = (TargetStatus.TRACKING, TargetStatus.REACQUIRED)


def corridor_reach(cfg) -> float:
    """How far ahead the safety corridor is searched: `corridor_length_m` plus the stopping distance at the
    speed limit (0: no corridor)."""
    if cfg.corridor_length_m <= 0:
        return 0.0
    v = cfg.max_speed_mps
    return float(cfg.corridor_length_m + v * cfg.corridor_reaction_s + v * v / (2 * cfg.max_decel_mps2))


def safe_speed(cfg, obstacle_m: float) -> float:
    """The highest forward speed from which the robot stops `corridor_length_m` short of an obstacle `obstacle_m`
    ahead: what it covers in `corridor_reaction_s` and then braking at `max_decel_mps2` fits the distance left."""
    free = obstacle_m - cfg.corridor_length_m
    if not np.isfinite(free):
        return np.inf
    if free <= 0:
        return 0.0
    a, t = cfg.max_decel_mps2, cfg.corridor_reaction_s
    return float(a * (np.sqrt(t * t + 2 * free / a) - t))


MIN_ARC_RADIUS_M = 0.5  # the curved corridor bends no tighter than this ...
MAX_ARC_RADIUS_M = 1000.0  # ... and one flatter than this is straight


def path_curvature(target_xy: np.ndarray | None) -> float:
    """The curvature (1/m, left positive) of the arc that leaves the robot straight ahead and passes through the
    target (sensor frame): the path the robot drives to it, bent no tighter than `MIN_ARC_RADIUS_M` (0: no target,
    one behind, or one so nearly straight ahead that the arc's radius would exceed `MAX_ARC_RADIUS_M`)."""
    if target_xy is None or target_xy[0] <= 0:
        return 0.0
    x, y = float(target_xy[0]), float(target_xy[1])
    kappa = 2 * y / max(x * x + y * y, 1e-9)
    if abs(kappa) < 1 / MAX_ARC_RADIUS_M:
        return 0.0
    return float(np.clip(kappa, -1 / MIN_ARC_RADIUS_M, 1 / MIN_ARC_RADIUS_M))


def obstacle_distance(
    xyz: np.ndarray, ground: np.ndarray | None, cfg, target_xy: np.ndarray | None = None, behind: bool = False
) -> float:
    """How far ahead (x, sensor frame; `behind`: how far behind, -x) the nearest obstacle in the safety corridor
    lies: where the corridor, `corridor_width_m` wide, between its heights and out to `corridor_reach`, holds
    `corridor_min_points` non-ground points that are not within `target_clearance_m` of the target (inf: it does
    not). With `corridor_curved`, the corridor ahead bends along the arc to the target (`path_curvature`) and the
    distance is measured along it. `xyz`: (N, 3), or a point array (its x, y, z fields)."""
    reach = corridor_reach(cfg)
    if reach <= 0 or len(xyz) == 0:
        return np.inf
    x, y, z = (xyz[f] for f in "xyz") if xyz.dtype.names else (xyz[:, 0], xyz[:, 1], xyz[:, 2])
    if ground is not None and len(ground) != len(x):
        raise ValueError(f"corridor check: {len(ground)} ground flags for {len(x)} points")
    no_ground = np.zeros(0, dtype=bool)
    target = (np.inf, np.inf) if target_xy is None else (float(target_xy[0]), float(target_xy[1]))
    ahead = _in_corridor(
        -x if behind else x,
        y,
        z,
        no_ground if ground is None else np.asarray(ground, dtype=bool),
        reach,
        float(cfg.corridor_width_m) / 2,
        float(cfg.corridor_z_m[0]),
        float(cfg.corridor_z_m[1]),
        -target[0] if behind else target[0],
        target[1],
        float(cfg.target_clearance_m),
        path_curvature(target_xy) if cfg.corridor_curved and not behind else 0.0,
    )
    k = cfg.corridor_min_points
    if len(ahead) < k:
        return np.inf
    return float(np.partition(ahead, k - 1)[k - 1])


@njit(cache=True)
def _in_corridor(x, y, z, ground, length, half_width, z_lo, z_hi, tx, ty, clearance, curvature):
    """How far along the path (straight ahead, or the arc of `curvature`) each point in the corridor lies that is
    not ground (ground empty: none is) nor within clearance of (tx, ty)."""
    out = np.empty(len(x))
    count = 0
    radius = 1.0 / abs(curvature) if curvature != 0.0 else 0.0
    side = 1.0 if curvature >= 0.0 else -1.0
    for i in range(len(x)):
        if len(ground) and ground[i]:
            continue
        if not z_lo < z[i] < z_hi:
            continue
        if radius == 0.0:
            along, off = x[i], abs(y[i])
        else:  # about the arc's centre (0, radius), the turn mirrored to the left
            yy = side * y[i]
            along = radius * np.arctan2(x[i], radius - yy)  # arc length to the point's angle, 0 to pi radius
            off = abs(np.hypot(x[i], radius - yy) - radius)
        if 0.05 < along < length and off < half_width:
            if np.hypot(x[i] - tx, y[i] - ty) > clearance:
                out[count] = along
                count += 1
    return out[:count]


def command(
    target: TargetState,
    prev: Command | None,
    cfg,
    now_ns: int,
    data_ns: int,
    obstacle_m: float = np.inf,
    behind_m: float = np.inf,
) -> Command:
    """The command at `now_ns` for a target state computed from data of `data_ns`, with the nearest obstacle in the
    corridor `obstacle_m` ahead and `behind_m` behind (`obstacle_distance`)."""
    tid, state = target.target_id, target.status.value

    def stop(reason: CommandReason) -> Command:
        return Command(now_ns, 0.0, 0.0, reason, tid, state)

    if (now_ns - data_ns) * 1e-9 > cfg.stale_s:
        return stop(CommandReason.STALE_DATA)
    if target.status not in FOLLOWED or target.position_sensor_m is None:
        return stop(CommandReason.TARGET_LOST)
    x, y = float(target.position_sensor_m[0]), float(target.position_sensor_m[1])
    dist, bearing = float(np.hypot(x, y)), float(np.arctan2(y, x))
    # wanted speed and turn rate
    w = 0.0 if abs(bearing) <= np.radians(cfg.bearing_deadband_deg) else cfg.k_bearing * bearing
    err = dist - cfg.distance_m
    # the target's own speed away from the robot, fed forward: a walker is followed without a standing lag
    vel = target.velocity_sensor_mps
    away = 0.0 if vel is None or dist < 1e-6 else float(vel[0] * x + vel[1] * y) / dist
    v = 0.0 if abs(err) <= cfg.distance_deadband_m and abs(away) < 0.2 else cfg.k_distance * err + max(away, 0.0)
    if abs(bearing) > np.radians(cfg.max_forward_bearing_deg):
        v = 0.0
    v = float(np.clip(v, -cfg.max_reverse_mps, cfg.max_speed_mps))
    w = float(np.clip(w, -cfg.max_turn_radps, cfg.max_turn_radps))
    reason = CommandReason.FOLLOWING
    ahead, back = safe_speed(cfg, obstacle_m), safe_speed(cfg, behind_m)
    if v > ahead or v < -back:
        v, reason = float(np.clip(v, -back, ahead)), CommandReason.OBSTACLE
    # acceleration limits from the previous command (the first starts from rest one frame before; slowing for an
    # obstacle is not softened)
    if prev is None:
        prev = Command(now_ns - 100_000_000, 0.0, 0.0, CommandReason.HOLDING)
    dt = float(np.clip((now_ns - prev.stamp_ns) * 1e-9, 0.0, 1.0))
    lo, hi = speed_window(prev.v_mps, cfg.max_accel_mps2 * dt, cfg.max_decel_mps2 * dt)
    if reason != CommandReason.OBSTACLE:
        v = float(np.clip(v, lo, hi))
    else:  # towards zero at once, away from it by max_accel_mps2 only
        v = min(v, hi) if v > 0 or (v == 0 and prev.v_mps >= 0) else max(v, lo)
    dw = cfg.max_turn_accel_radps2 * dt
    w = float(np.clip(w, prev.w_radps - dw, prev.w_radps + dw))
    if reason == CommandReason.FOLLOWING and abs(v) < 1e-6 and abs(w) < 1e-6:
        reason = CommandReason.HOLDING
    return Command(now_ns, v, w, reason, tid, state)


def speed_window(v: float, accel: float, decel: float) -> tuple[float, float]:
    """The speeds reachable from `v` in one step: away from zero by `accel` at most, towards it (and past it) by
    `decel` at most."""
    if v > 0:
        return v - decel, v + accel
    if v < 0:
        return v - accel, v + decel
    return -accel, accel
