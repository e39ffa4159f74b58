"""The per-frame step (paper Fig. 2). Detection, tracking and following join it as they land; today a frame
passes through with its pose. No I/O, no timing, no drawing here: drivers do that."""

from __future__ import annotations

import numpy as np

from lopf.config import LopfConfig
from lopf.types import Frame, FrameResult


class Follower:
    STAGES: list[str] = []  # names of the timed stages, in order (frames.csv columns)

    def __init__(self):
        self.T_world_sensor = np.eye(4)

    @classmethod
    def from_config(cls, cfg: LopfConfig) -> Follower:
        return cls()

    def step(self, frame: Frame) -> FrameResult:
        # pose: the known one when the source has it, else the first sensor frame is the world
        if frame.T_world_sensor is not None:
            self.T_world_sensor = frame.T_world_sensor
        return FrameResult(
            frame_index=frame.index, stamp_ns=frame.stamp_ns, n_points=len(frame), T_world_sensor=self.T_world_sensor
        )
