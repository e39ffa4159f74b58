"""The closed loop in the simulator: the robot that carries the sensor is a unicycle driven by lopf's commands,
so what the sensor sees next depends on what lopf decided (the scripted trailing robot is replaced).

The robot has its own limits (speed, turn rate, acceleration): it follows a command as a real base would, not
instantly. A command made from sweep i takes effect at the end of sweep i plus a latency: a fixed one (the
default, so that a run repeats exactly on any machine) or the time this machine took for the step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from lopf.sim.robot import Robot
from lopf.types import Command

STEP_S = 0.01  # integration step of the unicycle
LATENCY_S = 0.05  # from the end of a sweep to its command acting, by default


@dataclass
class BaseLimits:
    max_speed_mps: float = 1.5
    max_turn_radps: float = 2.0
    max_accel_mps2: float = 1.5
    max_turn_accel_radps2: float = 4.0


class DrivenRobot(Robot):
    """A unicycle on the ground, driven by commands. Its state is integrated on a fixed grid as far as it is
    asked for; `drive` changes the command from a time on."""

    def __init__(self, ground, start: tuple[float, float, float], limits: BaseLimits | None = None, **kw):
        super().__init__(ground, **kw)
        self.limits = limits or BaseLimits()
        self.t = [0.0]
        self.state = [np.array([start[0], start[1], start[2], 0.0, 0.0])]  # x, y, yaw, v, w
        self.want = (0.0, 0.0)  # the command being followed (v, w)

    def _extend(self, t_end: float) -> None:
        lim = self.limits
        while self.t[-1] < t_end - 1e-9:
            x, y, yaw, v, w = self.state[-1]
            dv = np.clip(self.want[0], -lim.max_speed_mps, lim.max_speed_mps) - v
            dw = np.clip(self.want[1], -lim.max_turn_radps, lim.max_turn_radps) - w
            v += np.clip(dv, -lim.max_accel_mps2 * STEP_S, lim.max_accel_mps2 * STEP_S)
            w += np.clip(dw, -lim.max_turn_accel_radps2 * STEP_S, lim.max_turn_accel_radps2 * STEP_S)
            yaw_mid = yaw + 0.5 * w * STEP_S
            x, y = x + v * np.cos(yaw_mid) * STEP_S, y + v * np.sin(yaw_mid) * STEP_S
            self.t.append(self.t[-1] + STEP_S)
            self.state.append(np.array([x, y, yaw + w * STEP_S, v, w]))

    def drive(self, cmd: Command, t_s: float) -> None:
        """Follow `cmd` from simulated time t_s on."""
        self._extend(t_s)
        self.want = (float(cmd.v_mps), float(cmd.w_radps))

    def xy_yaw(self, t: float) -> tuple[float, float, float]:
        self._extend(t)
        k = min(int(np.searchsorted(self.t, t)), len(self.t) - 1)
        x, y, yaw = self.state[k][:3]
        return float(x), float(y), float(yaw)

    def speed(self, t: float) -> tuple[float, float]:
        self._extend(t)
        k = min(int(np.searchsorted(self.t, t)), len(self.t) - 1)
        return float(self.state[k][3]), float(self.state[k][4])


@dataclass
class FollowingStats:
    """The following metrics of a closed-loop run (true distances, from the simulator)."""

    distance_m: float
    errors: list[float] = field(default_factory=list)  # true distance to the target minus distance_m, followed
    min_target_m: float = float("inf")
    min_person_m: float = float("inf")
    lost_s: float = 0.0
    frames: int = 0
    step_ms: list[float] = field(default_factory=list)
    reasons: dict = field(default_factory=dict)

    def summary(self) -> dict:
        e = np.asarray(self.errors)
        step = np.asarray(self.step_ms) if self.step_ms else np.zeros(1)
        return {
            "frames": self.frames,
            "following_error_mean_m": float(e.mean()) if len(e) else None,
            "following_error_rms_m": float(np.sqrt(np.mean(e**2))) if len(e) else None,
            "min_distance_target_m": self.min_target_m if np.isfinite(self.min_target_m) else None,
            "min_distance_person_m": self.min_person_m if np.isfinite(self.min_person_m) else None,
            "time_lost_s": self.lost_s,
            "latency_ms_p50": float(np.percentile(step, 50)),
            "latency_ms_p95": float(np.percentile(step, 95)),
            "commands": dict(self.reasons),
        }


def run_closed_loop(
    sim, follower, frames: int, on_frame=None, settle_s: float = 3.0, latency_s: float | None = LATENCY_S
):
    """Drive the simulation's robot with the follower's commands for `frames` sweeps. `on_frame(frame, record,
    result)` is called for each. Following errors are counted once the target was first reached (after
    `settle_s`). A command acts `latency_s` after its sweep ends (None: after the time the step took here).
    Returns the FollowingStats."""
    from lopf.io.labels import label_frame
    from lopf.types import TargetStatus

    robot = sim.robot
    if not isinstance(robot, DrivenRobot):
        raise TypeError("run_closed_loop needs a simulation whose robot is a DrivenRobot (use closed_loop_sim)")
    stats = FollowingStats(follower.cfg.following.distance_m)
    period = 1.0 / sim.spec.rate_hz
    t_first = None
    for i in range(frames):
        frame, record = sim.frame(i)
        t0 = time.perf_counter()
        result = follower.step(frame)
        step_s = time.perf_counter() - t0
        stats.step_ms.append(step_s * 1e3)
        stats.frames += 1
        # the command acts from the end of this sweep plus the latency
        robot.drive(result.command, (i + 1) * period + (step_s if latency_s is None else latency_s))
        cmd = result.command
        stats.reasons[cmd.reason.value] = stats.reasons.get(cmd.reason.value, 0) + 1
        truth = label_frame(record)
        people = [b for b in truth.objects if b.is_person]
        target = next((b for b in people if b.target), None)
        for b in people:
            d = float(np.hypot(*b.center_m[:2]))
            stats.min_person_m = min(stats.min_person_m, d)
            if b is target:
                stats.min_target_m = min(stats.min_target_m, d)
        status = result.target.status
        if status == TargetStatus.LOST:
            stats.lost_s += period
        followed = status in (TargetStatus.TRACKING, TargetStatus.REACQUIRED)
        if followed and t_first is None:
            t_first = i * period
        if followed and target is not None and t_first is not None and i * period - t_first >= settle_s:
            stats.errors.append(float(np.hypot(*target.center_m[:2])) - stats.distance_m)
        if on_frame is not None:
            on_frame(frame, record, result)
    return stats


def closed_loop_sim(spec, limits: BaseLimits | None = None):
    """A Simulation of the scenario whose robot is driven by commands, starting where the scenario's robot
    starts."""
    from lopf.sim.simulator import Simulation

    sim = Simulation(spec)
    old = sim.robot
    x, y, yaw = old.xy_yaw(0.0)
    sim.robot = DrivenRobot(old.ground, (x, y, yaw), limits, mount=old.mount, vibration=old.vibration)
    if sim.world.give_way is not None:  # people step aside for the driven robot
        sim.world.give_way.robot = sim.robot
    return sim
