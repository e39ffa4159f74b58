"""The records that flow between lopf's stages (DESIGN.md §1). Units are in the names.

Frames: sensor frame x forward, y left, z up (REP 103). Poses are `T_world_sensor` (4×4, the sensor in the
world). Tracks live in the world frame (the first sensor frame when there is no odometry).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from lopf import points as pts


class TrackState(StrEnum):
    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"
    LOST = "lost"
    REMOVED = "removed"


class TargetStatus(StrEnum):
    NONE = "none"  # not yet selected
    TRACKING = "tracking"
    LOST = "lost"
    REACQUIRED = "reacquired"


class CommandReason(StrEnum):
    FOLLOWING = "following"
    HOLDING = "holding"
    TARGET_LOST = "target lost"
    STALE_DATA = "stale data"
    OBSTACLE = "obstacle"
    STOPPED = "stopped"  # the end of a live run


@dataclass(slots=True)
class Frame:
    """One sweep: `points` is an (N,) structured array (lopf.points), `stamp_ns` the time of its first point."""

    points: np.ndarray
    stamp_ns: int
    index: int = 0
    frame_id: str = "lidar"
    T_world_sensor: np.ndarray | None = None  # known pose (simulator, poses file), else None
    name: str = ""  # where it came from: a file name, "topic#message", "rotation k"

    def __len__(self) -> int:
        return len(self.points)

    @property
    def xyz(self) -> np.ndarray:
        return pts.xyz(self.points)


@dataclass(slots=True)
class Detection:
    """A person found in one frame, in the sensor frame."""

    center_m: np.ndarray  # (3,) cluster centroid
    size_m: np.ndarray  # (3,) box length, width, height
    yaw_rad: float
    score: float  # person probability
    n_points: int
    features: np.ndarray | None = None  # (F,) as fed to the classifier, kept for re-identification
    intensity_hist: np.ndarray | None = None  # (8,) share of the points in each intensity band (INTENSITY_BANDS)
    top_m: float = float("nan")  # height of the cluster's top above the ground (nan: no ground found)
    intensity_profile: np.ndarray | None = None  # (2,) mean intensity of the legs and of the torso (nan: unseen)


INTENSITY_BANDS = (0.0, 5.0, 10.0, 20.0, 35.0, 50.0, 75.0, 100.0, np.inf)  # Velodyne: 0-100 diffuse, above: retro


@dataclass(slots=True)
class Track:
    """A tracked person, in the world frame."""

    track_id: int
    state: TrackState
    position_m: np.ndarray  # (3,)
    velocity_mps: np.ndarray  # (2,) on the ground plane
    covariance: np.ndarray | None = None  # (2, 2) position covariance


@dataclass(slots=True)
class TargetState:
    status: TargetStatus = TargetStatus.NONE
    target_id: int | None = None
    position_sensor_m: np.ndarray | None = None  # (3,)
    position_world_m: np.ndarray | None = None  # (3,)
    velocity_sensor_mps: np.ndarray | None = None  # (2,) the target's ground velocity, axes of the sensor frame


@dataclass(slots=True)
class Command:
    """A motion command for the robot's base: forward speed and turn rate, with why."""

    stamp_ns: int
    v_mps: float
    w_radps: float
    reason: CommandReason
    target_id: int | None = None
    state: str = "none"  # the target's state when the command was made

    def to_json(self) -> dict:
        return {
            "stamp_ns": int(self.stamp_ns),
            "v_mps": round(float(self.v_mps), 4),
            "w_radps": round(float(self.w_radps), 4),
            "target_id": self.target_id,
            "state": self.state,
            "reason": self.reason.value,
        }


@dataclass(slots=True)
class FrameResult:
    """Everything one `Follower.step` produced for one frame."""

    frame_index: int
    stamp_ns: int
    n_points: int
    timings_ms: dict[str, float] = field(default_factory=dict)
    detections: list[Detection] = field(default_factory=list)
    tracks: list[Track] = field(default_factory=list)
    target: TargetState = field(default_factory=TargetState)
    command: Command | None = None
    T_world_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))
    clusters: object | None = None  # the detector's candidate clusters (lopf.detection.detector.Clusters)
    reid_verdicts: list[tuple[int, float]] = field(default_factory=list)  # (track id, decision) while lost
