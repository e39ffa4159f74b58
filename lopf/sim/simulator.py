"""Running a scenario: frame i is turn i of the sensor, with its labels.jsonl record."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from lopf.sensors import get_sensor
from lopf.sim.lidar import SpinningLidar
from lopf.sim.scenario import ScenarioSpec, build
from lopf.types import Frame

EPOCH_NS = 1_700_000_000_000_000_000  # simulated time 0, as a plausible wall-clock stamp


class Simulation:
    def __init__(self, spec: ScenarioSpec, noise: bool = True):
        self.spec = spec
        self.world, self.robot = build(spec)
        self.sensor = get_sensor(spec.sensor)
        chunk_s = 0.025 if spec.sweep_motion else 1.0 / spec.rate_hz
        self.lidar = SpinningLidar(self.sensor, spec.rate_hz, seed=spec.seed, noise=noise, chunk_s=chunk_s)

    def __len__(self) -> int:
        return self.spec.frames

    def frame(self, i: int) -> tuple[Frame, dict]:
        sweep = self.lidar.sweep(self.world, self.robot, i)
        stamp_ns = EPOCH_NS + int(round(sweep.stamp_s * 1e9))
        frame = Frame(
            points=sweep.points,
            stamp_ns=stamp_ns,
            index=i,
            frame_id="lidar",
            T_world_sensor=sweep.T_world_sensor,
            name=f"{self.spec.name} frame {i}",
        )
        label = {
            "frame": i,
            "stamp_ns": stamp_ns,
            "sensor_pose": np.round(sweep.T_world_sensor, 6).tolist(),
            "objects": sweep.objects,
        }
        return frame, label

    def __iter__(self) -> Iterator[tuple[Frame, dict]]:
        for i in range(self.spec.frames):
            yield self.frame(i)
