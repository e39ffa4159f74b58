"""Detection metrics of the paper (§IV) against label boxes, overall and by range band.

- ACC: clusters classified correctly / all clusters. A cluster is a person when most of its points lie in one
  person box (boxes are all real labels give; the simulator's hold their person's points).
- PPV: person detections that are person clusters / all person detections.
- recall: labelled people with at least `min_points` points in range, found by a person detection / all such.
- P_LCAS: detections whose box overlaps a person box / all detections; e: mean centroid distance of those (m).
Also the per-frame averages of Table V: candidate clusters and people detected. Where labels hold only in part
of the scan (KITTI's: what its camera sees), clusters elsewhere count in none of these.
"""

from __future__ import annotations

import numpy as np

from lopf.io.labels import LabelFrame

BANDS = ((0.0, 5.0), (5.0, 10.0), (10.0, 15.0), (15.0, 25.0))


def _corners(center, size, yaw) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    half = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * (np.asarray(size[:2]) / 2)
    return np.asarray(center[:2]) + half @ np.array([[c, s], [-s, c]])


def boxes_overlap(c1, s1, y1, c2, s2, y2) -> bool:
    """Whether two boxes yawed about z intersect (separating axes in the plane, intervals in z)."""
    if abs(c1[2] - c2[2]) > (s1[2] + s2[2]) / 2:
        return False
    a, b = _corners(c1, s1, y1), _corners(c2, s2, y2)
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


class _Counts:
    def __init__(self):
        self.clusters = self.correct = self.dets = self.true_dets = self.people = self.found = 0
        self.lcas_hits = 0
        self.errors: list[float] = []

    def summary(self) -> dict:
        ppv = self.true_dets / self.dets if self.dets else None
        recall = self.found / self.people if self.people else None
        f1 = (
            2 * ppv * recall / (ppv + recall)
            if ppv and recall
            else (0.0 if ppv is not None and recall is not None else None)
        )
        return {
            "clusters": self.clusters,
            "detections": self.dets,
            "people": self.people,
            "ACC": self.correct / self.clusters if self.clusters else None,
            "PPV": ppv,
            "recall": recall,
            "F1": f1,
            "P_LCAS": self.lcas_hits / self.dets if self.dets else None,
            "e_m": float(np.mean(self.errors)) if self.errors else None,
        }


class DetectionMetrics:
    def __init__(self, min_points: int = 10, max_range_m: float = 25.0):
        self.min_points, self.max_range = min_points, max_range_m
        self.all = _Counts()
        self.bands = {b: _Counts() for b in BANDS}
        self.frames = 0

    def _band(self, r: float) -> list[_Counts]:
        return [self.all] + [c for (lo, hi), c in self.bands.items() if lo <= r < hi]

    def add(self, xyz: np.ndarray, clusters, label: LabelFrame | None) -> None:
        """One frame: its points, the detector's clusters (lopf.detection.detector.Clusters) and its labels."""
        if label is None:
            return
        self.frames += 1
        people = [b for b in label.objects if b.is_person]
        inside = [b.contains(xyz) for b in people]
        k = len(clusters)
        member = clusters.labels >= 0
        counts = np.bincount(clusters.labels[member], minlength=k)
        owner = np.full(k, -1)  # the person box holding most of each cluster's points
        for j, m in enumerate(inside):
            hits = np.bincount(clusters.labels[member & m], minlength=k)
            owner = np.where((hits * 2 > counts) & (owner < 0), j, owner)
        truth = owner >= 0
        r = np.hypot(clusters.centroid[:, 0], clusters.centroid[:, 1])
        seen = label.in_view(clusters.centroid) | truth  # where the labels do not hold, a cluster is not counted
        for i in np.flatnonzero(seen):
            for c in self._band(r[i]):
                c.clusters += 1
                c.correct += int(truth[i] == clusters.is_person[i])
        found = set()
        for i in np.flatnonzero(clusters.is_person & seen):
            if truth[i]:
                found.add(int(owner[i]))
            hit = [
                j
                for j, b in enumerate(people)
                if boxes_overlap(
                    clusters.boxes.centroid[i],
                    clusters.boxes.size[i],
                    clusters.boxes.yaw[i],
                    b.center_m,
                    b.size_m,
                    b.yaw_rad,
                )
            ]
            for c in self._band(r[i]):
                c.dets += 1
                c.true_dets += int(truth[i])
                if hit:
                    c.lcas_hits += 1
                    c.errors.append(
                        min(float(np.linalg.norm(clusters.boxes.centroid[i] - people[j].center_m)) for j in hit)
                    )
        for j, b in enumerate(people):
            rb = float(np.hypot(*b.center_m[:2]))
            if int(inside[j].sum()) < self.min_points or rb > self.max_range:
                continue
            for c in self._band(rb):
                c.people += 1
                c.found += int(j in found)

    def summary(self) -> dict:
        out = self.all.summary()
        out["frames"] = self.frames
        out["candidate_clusters_per_frame"] = self.all.clusters / self.frames if self.frames else None
        out["people_detected_per_frame"] = self.all.dets / self.frames if self.frames else None
        out["by_range"] = {f"{lo:g}-{hi:g} m": c.summary() for (lo, hi), c in self.bands.items()}
        return out
