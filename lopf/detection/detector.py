"""Points in, people out: the detection chain of the paper's Fig. 2 — region of interest, ground plane, outlier
removal, Euclidean clusters split by dp-means, size filters, the five features, the CNN."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from lopf.detection import kernels
from lopf.detection.classifier import Classifier
from lopf.detection.clustering import Boxes, Clusterer
from lopf.detection.features import Features, compute_features
from lopf.detection.ground import GroundPlane
from lopf.detection.neighbours import neighbourhood
from lopf.detection.outliers import OutlierFilter
from lopf.sensors import get_sensor
from lopf.types import INTENSITY_BANDS, Detection


@dataclass
class Clusters:
    """Every candidate cluster of a frame: `labels` gives each frame point's cluster (-1: none)."""

    labels: np.ndarray  # (N_frame,)
    boxes: Boxes
    centroid: np.ndarray  # (K, 3) mean of the points
    n_points: np.ndarray  # (K,)
    features: Features
    score: np.ndarray  # (K,) person probability
    is_person: np.ndarray  # (K,)
    intensity_hist: np.ndarray | None = None  # (K, 8)
    top_m: np.ndarray | None = None  # (K,) top above the ground
    profile: np.ndarray | None = None  # (K, 2) mean intensity of legs and torso
    retried: np.ndarray | None = None  # (K,) a piece of a cluster clustered again: never a person on its own

    def __len__(self) -> int:
        return len(self.score)

    def detection(self, i: int) -> Detection:
        """Cluster i as a Detection (sensor frame), with what re-identification needs."""
        f = self.features
        return Detection(
            center_m=self.centroid[i],
            size_m=self.boxes.size[i],
            yaw_rad=float(self.boxes.yaw[i]),
            score=float(self.score[i]),
            n_points=int(self.n_points[i]),
            features=np.concatenate([[f.f1[i], f.f2[i]], f.f3[i].ravel(), f.f4[i].ravel(), f.f5[i].ravel()]),
            intensity_hist=None if self.intensity_hist is None else self.intensity_hist[i],
            top_m=float("nan") if self.top_m is None else float(self.top_m[i]),
            intensity_profile=None if self.profile is None else self.profile[i],
        )


@dataclass
class Segments:
    """The non-ground points kept (xyz, and their index in the frame) and their cluster labels (-1: none)."""

    xyz: np.ndarray
    index: np.ndarray
    labels: np.ndarray
    boxes: Boxes
    retried: np.ndarray  # (K,) clusters that are pieces of one clustered again (clustering.retry_factor)
    ground: np.ndarray  # (N_frame,) bool
    n_frame: int
    height: np.ndarray | None = None  # of the kept points above the ground plane (None: no plane)

    def frame_labels(self) -> np.ndarray:
        out = np.full(self.n_frame, -1, dtype=np.int64)
        out[self.index] = self.labels
        return out


@dataclass
class DetectionOutput:
    detections: list[Detection]
    clusters: Clusters
    ground: np.ndarray  # (N_frame,) bool
    timings_ms: dict[str, float] = field(default_factory=dict)


class Detector:
    STAGES = ("roi", "ground", "outliers", "clusters", "features", "cnn")

    def __init__(
        self,
        classifier: Classifier | None,
        ground: GroundPlane | None = None,
        outliers: OutlierFilter | None = None,
        clusterer: Clusterer | None = None,
        min_range_m: float = 0.4,
        max_range_m: float = 32.0,
        max_height_m: float = 2.4,
        min_visible_fraction: float = 0.4,
        visible_height_m: float = 1.5,
        elevations_deg: tuple[float, ...] | None = None,
    ):
        self.classifier = classifier
        self.ground = ground or GroundPlane()
        self.outliers = outliers or OutlierFilter()
        self.clusterer = clusterer or Clusterer()
        self.min_range, self.max_range, self.max_height = min_range_m, max_range_m, max_height_m
        self._columns: int | None = None  # azimuth columns of the scan, found on the first frame with rings
        self.min_visible, self.visible_height = min_visible_fraction, visible_height_m
        # the sensor's beams (default a VLP-16's): the lowest, the highest and the usual gap between two
        e = np.sort(np.radians(np.asarray(elevations_deg or get_sensor("vlp16").elevations_deg, dtype=float)))
        self._beams = (
            float(np.tan(e[0])),
            float(np.tan(e[-1])),
            float(np.tan(np.median(np.diff(e)))) if len(e) > 1 else 0.0,
        )

    @classmethod
    def from_config(cls, cfg, classifier: Classifier | None = None, front_end_only: bool = False) -> Detector:
        """The detector of a LopfConfig; `front_end_only` stops before the features (no checkpoint needed)."""
        if classifier is None and not front_end_only:
            classifier = Classifier.from_config(cfg.classifier)
        return cls(
            classifier,
            GroundPlane.from_config(cfg.ground),
            OutlierFilter.from_config(cfg.outliers),
            Clusterer.from_config(cfg.clustering),
            cfg.roi.min_range_m,
            cfg.roi.max_range_m,
            cfg.roi.max_height_m,
            cfg.classifier.min_visible_fraction,
            cfg.classifier.visible_height_m,
            get_sensor(cfg.source.sensor).elevations_deg,
        )

    def reset(self) -> None:
        """Forget the ground prior and the scan's layout (a new recording)."""
        self.ground.reset()
        self._columns = None

    def segment(self, points: np.ndarray, ms: dict | None = None) -> Segments:
        """Region of interest, ground, outliers, clusters: everything before the features."""
        ms = {} if ms is None else ms
        t = time.perf_counter()

        def lap(stage: str) -> None:
            nonlocal t
            now = time.perf_counter()
            ms[stage] = (now - t) * 1e3
            t = now

        n = len(points)
        ring = points["ring"] if "ring" in points.dtype.names else None
        # region of interest: finite points within range
        roi, xyz = kernels.region_of_interest(points["x"], points["y"], points["z"], self.min_range, self.max_range)
        lap("roi")
        # ground plane by RANSAC with last frame's plane as prior; keep what is above it and below max height
        ground = np.zeros(n, dtype=bool)
        height = self.ground.fit(xyz)
        if height is not None:
            xyz, height, roi, ring_kept = kernels.above_ground(
                xyz,
                height,
                roi,
                np.zeros(0, np.uint16) if ring is None else ring,
                self.ground.distance_m,
                self.ground.distance_per_m,
                self.max_height,
                ground,
            )
            ring = None if ring is None else ring_kept
        elif ring is not None:
            ring = ring[roi]
        lap("ground")
        # statistical outlier removal on the non-ground points
        p = xyz
        nb = neighbourhood(p, ring, self.clusterer.neighbours, self._columns)
        self._columns = getattr(nb, "cols", None)
        nb.keep(self.outliers.inliers(p, nb))
        lap("outliers")
        # Euclidean clusters, dp-means splits, size filters
        labels, boxes, retried = self.clusterer.cluster(p, nb, height)
        lap("clusters")
        return Segments(p, roi, labels, boxes, retried, ground, n, height)

    def too_short(self, boxes: Boxes) -> np.ndarray:
        """(K,) clusters shorter than `min_visible_fraction` of what the sensor shows of a person
        `visible_height_m` tall at their range: from where its lowest beam meets the body (or the ground) to where
        its highest does (or the head), less one gap between beams (a body's top and bottom fall between beams).
        Needs the ground plane (the sensor's height above it); none is short without one."""
        k = len(boxes.yaw)
        if self.min_visible <= 0 or self.ground.plane is None or k == 0:
            return np.zeros(k, dtype=bool)
        lo, hi, gap = self._beams
        above = float(self.ground.plane[1])  # the sensor's height above the plane (the plane's value at the origin)
        r = np.hypot(boxes.centroid[:, 0], boxes.centroid[:, 1])
        seen = np.minimum(self.visible_height, above + r * hi) - np.maximum(0.0, above + r * lo) - r * gap
        return boxes.size[:, 2] < self.min_visible * seen

    def detect(self, points: np.ndarray) -> DetectionOutput:
        ms: dict[str, float] = {}
        seg = self.segment(points, ms)
        t = time.perf_counter()
        p, labels, boxes = seg.xyz, seg.labels, seg.boxes
        k = len(boxes.yaw)
        feats = compute_features(p, labels, k, self.classifier.spec)
        ms["features"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        score = self.classifier.person_probability(feats)
        ms["cnn"] = (time.perf_counter() - t) * 1e3
        # per cluster: count, centroid and the cues of re-identification, in one pass
        has_i = "intensity" in points.dtype.names
        cnt, centroid, hist, top, profile = kernels.cluster_summary(
            p,
            labels,
            k,
            points["intensity"] if has_i else np.zeros(0, np.float32),
            seg.index,
            np.zeros(0) if seg.height is None else seg.height,
            np.asarray(INTENSITY_BANDS),
        )
        # a piece of a cluster clustered again (a person beside a wall, or the wall's own door frames and corners)
        # is no person detection: only the target's track may take it (the tracker's step 2b)
        person = (score > self.classifier.threshold) & ~seg.retried & ~self.too_short(boxes)
        clusters = Clusters(
            seg.frame_labels(), boxes, centroid, cnt, feats, score, person, hist, top, profile, seg.retried
        )
        dets = [clusters.detection(i) for i in np.flatnonzero(person)]
        return DetectionOutput(dets, clusters, seg.ground, ms)
