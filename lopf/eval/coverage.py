"""How labels cover a recording: frames labelled, objects and people, and the points inside each person box."""

from __future__ import annotations

import numpy as np

from lopf.io.labels import LabelFrame, Labels
from lopf.types import Frame


class LabelCoverage:
    def __init__(self, labels: Labels):
        self.labels = labels
        self.frames_seen = self.frames_labelled = self.objects = 0
        self.person_points: list[int] = []
        self.person_range_m: list[float] = []
        self.stamp_mismatch = 0

    def add(self, frame: Frame, lf: LabelFrame | None) -> LabelFrame | None:
        """Count a frame's labels; returns them when they belong to this frame (None when their stamp says they
        are another frame's: such labels are not scored)."""
        self.frames_seen += 1
        if lf is None:
            return None
        if lf.stamp_ns is not None and abs(lf.stamp_ns - frame.stamp_ns) > 50_000_000:
            self.stamp_mismatch += 1
            return None
        self.frames_labelled += 1
        self.objects += len(lf.objects)
        xyz = frame.xyz
        for box in lf.objects:
            if box.is_person:
                self.person_points.append(int(box.contains(xyz).sum()))
                self.person_range_m.append(float(np.hypot(*box.center_m[:2])))
        return lf

    def summary(self) -> dict:
        pts = np.asarray(self.person_points)
        return {
            "format": self.labels.format,
            "path": str(self.labels.path),
            "frames_in_run": self.frames_seen,
            "frames_labelled": self.frames_labelled,
            "objects": self.objects,
            "persons": len(pts),
            "person_points_median": float(np.median(pts)) if len(pts) else None,
            "persons_without_points": int((pts == 0).sum()),
            "person_range_m_median": float(np.median(self.person_range_m)) if len(pts) else None,
            "label_entries_unmatched": len(self.labels.unmatched),
            "frames_with_stamp_mismatch": self.stamp_mismatch,
        }
