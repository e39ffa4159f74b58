"""The per-frame step (paper Fig. 2): pose, then detection; tracking and following join it as they land.
No I/O and no drawing here: drivers do that (the detector times its own stages for frames.csv)."""

from __future__ import annotations

import numpy as np

from lopf.config import LopfConfig
from lopf.detection.detector import Detector
from lopf.types import Frame, FrameResult


class Follower:
    STAGES: list[str] = list(Detector.STAGES)  # timed stages, in order (frames.csv columns)

    def __init__(self, detector: Detector):
        self.detector = detector
        self.T_world_sensor = np.eye(4)

    @classmethod
    def from_config(cls, cfg: LopfConfig) -> Follower:
        return cls(Detector.from_config(cfg))

    def step(self, frame: Frame) -> FrameResult:
        # pose: the known one when the source has it, else the first sensor frame is the world
        if frame.T_world_sensor is not None:
            self.T_world_sensor = frame.T_world_sensor
        # people in the scan
        found = self.detector.detect(frame.points)
        return FrameResult(
            frame_index=frame.index,
            stamp_ns=frame.stamp_ns,
            n_points=len(frame),
            timings_ms=found.timings_ms,
            detections=found.detections,
            clusters=found.clusters,
            T_world_sensor=self.T_world_sensor,
        )
