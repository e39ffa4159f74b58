"""The per-frame step (paper Fig. 2): pose, detection, tracking, the target; following joins it as it lands.
No I/O and no drawing here: drivers do that (stages time themselves for frames.csv)."""

from __future__ import annotations

import logging
import time
from collections import Counter

import numpy as np

from lopf.config import LopfConfig
from lopf.detection.detector import Detector
from lopf.following.controller import command, obstacle_distance
from lopf.odometry import Odometry
from lopf.tracking.reid import Reidentifier
from lopf.tracking.target import TargetManager
from lopf.tracking.tracker import Observation, Tracker, appearance_vector
from lopf.types import Frame, FrameResult

log = logging.getLogger(__name__)


class Follower:
    # timed stages (frames.csv columns)
    STAGES: list[str] = ["odometry", *Detector.STAGES, "tracking", "target", "control"]

    def __init__(
        self, detector: Detector, odometry: Odometry, tracker: Tracker, target: TargetManager, cfg: LopfConfig
    ):
        self.detector, self.odometry, self.tracker, self.target, self.cfg = detector, odometry, tracker, target, cfg
        self.T_world_sensor = np.eye(4)
        self.last_ns: int | None = None
        self.issues: Counter = Counter()  # frames out of time order, repeated, after a long gap
        self.command = None  # the last motion command
        self._last: FrameResult | None = None

    @classmethod
    def from_config(cls, cfg: LopfConfig) -> Follower:
        reid = Reidentifier(cfg.reid) if cfg.reid.enabled else None
        return cls(
            Detector.from_config(cfg),
            Odometry(cfg.odometry),
            Tracker(cfg.tracking),
            TargetManager(cfg.target, reid),
            cfg,
        )

    @property
    def reid(self) -> Reidentifier | None:
        return self.target.reid

    def close(self) -> None:
        if self.reid is not None:
            self.reid.close()
        self.odometry.close()

    def step(self, frame: Frame, now_ns: int | None = None) -> FrameResult:
        """One frame. `now_ns`: when its command is made (live: the wall clock; default the end of the sweep)."""
        ms: dict[str, float] = {}
        in_order = self.last_ns is None or frame.stamp_ns > self.last_ns
        if not in_order:
            self.issues["repeated frames" if frame.stamp_ns == self.last_ns else "frames out of time order"] += 1
            if self.issues.total() == 1:
                log.warning("frame %d: its stamp is not after the last frame's; it is not tracked", frame.index)
        elif self.last_ns is not None and (frame.stamp_ns - self.last_ns) * 1e-9 > 1.0:
            self.issues["gaps over 1 s"] += 1
        # people in the scan (in the sensor frame: no pose needed)
        found = self.detector.detect(frame.points)
        ms.update(found.timings_ms)
        # pose (the odometry may leave out the ground the detector found)
        t = time.perf_counter()
        if in_order:
            people = person_points(found.clusters) if self.cfg.odometry.drop_people else None
            self.T_world_sensor = self.odometry.pose(frame, found.ground, people)
        ms["odometry"] = (time.perf_counter() - t) * 1e3
        result = FrameResult(
            frame_index=frame.index,
            stamp_ns=frame.stamp_ns,
            n_points=len(frame),
            timings_ms=ms,
            detections=found.detections,
            clusters=found.clusters,
            T_world_sensor=self.T_world_sensor,
        )
        if not in_order:  # tracks, target and command as they were
            if self._last is not None:
                result.tracks, result.target, result.command = self._last.tracks, self._last.target, self.command
            return result
        self.last_ns = frame.stamp_ns
        # tracks in the world frame
        t = time.perf_counter()
        people, weak, pieces = self._observations(found.clusters)
        sensor_xy = self.T_world_sensor[:2, 3]
        result.tracks = self.tracker.step(frame.stamp_ns, people, weak, sensor_xy, pieces, self.target.track_id)
        ms["tracking"] = (time.perf_counter() - t) * 1e3
        # the target
        t = time.perf_counter()
        result.target = self.target.step(frame.stamp_ns, self.tracker.tracks, result.tracks, self.T_world_sensor)
        result.reid_verdicts = list(self.target.verdicts)
        ms["target"] = (time.perf_counter() - t) * 1e3
        # the motion command
        t = time.perf_counter()
        tg = result.target
        fc = self.cfg.following
        ahead = obstacle_distance(frame.points, found.ground, fc, tg.position_sensor_m)
        behind = np.inf if fc.max_reverse_mps <= 0 else obstacle_distance(frame.points, found.ground, fc, None, True)
        now = frame.stamp_ns + 100_000_000 if now_ns is None else now_ns
        self.command = command(tg, self.command, fc, now, frame.stamp_ns, ahead, behind)
        result.command = self.command
        ms["control"] = (time.perf_counter() - t) * 1e3
        self._last = result
        return result

    def _observations(self, clusters) -> tuple[list[Observation], list[Observation], list[Observation]]:
        """Person detections, the weaker clusters that may keep a track alive, and the pieces of clusters clustered
        again that the network calls people (only the target's track may take them), in the world frame."""
        if clusters is None or len(clusters) == 0:
            return [], [], []
        T = self.T_world_sensor
        c = body_centres(clusters.centroid, self.cfg.tracking.centre_offset_m) @ T[:3, :3].T + T[:3, 3]
        person = clusters.is_person
        retried = np.zeros(len(clusters), bool) if clusters.retried is None else clusters.retried
        piece = retried & (clusters.score > self.detector.classifier.threshold)
        weak = ~person & ~retried & (clusters.score > self.cfg.tracking.weak_score)
        pf = self.cfg.tracking.filter == "pf"  # only the particle filter weighs appearance
        out: tuple[list, list, list] = ([], [], [])
        for which, mask in ((0, person), (1, weak), (2, piece)):
            for i in np.flatnonzero(mask):
                d = clusters.detection(i)
                out[which].append(Observation(c[i, :2], float(c[i, 2]), d, appearance_vector(d) if pf else None))
        return out


def person_points(clusters) -> np.ndarray | None:
    """(N_frame,) whether each point of the frame belongs to a cluster the detector calls a person."""
    if clusters is None or len(clusters) == 0 or not clusters.is_person.any():
        return None
    lab = clusters.labels
    out = lab >= 0
    out[out] = clusters.is_person[lab[out]]
    return out


def body_centres(centroid: np.ndarray, offset_m: float) -> np.ndarray:
    """(K, 3) centres of the bodies whose near sides have these centroids (sensor frame): each moved `offset_m`
    away from the sensor on the ground plane."""
    if offset_m <= 0 or len(centroid) == 0:
        return centroid
    r = np.hypot(centroid[:, 0], centroid[:, 1])
    out = np.array(centroid, dtype=np.float64)
    out[:, :2] *= np.where(r > 1e-6, (r + offset_m) / np.maximum(r, 1e-6), 1.0)[:, None]
    return out
