"""Offline runs: pull frames from a source, step the Follower, hand each result to the sinks."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lopf.config import LopfConfig, dump_config
from lopf.errors import LopfError
from lopf.eval.coverage import LabelCoverage
from lopf.eval.detection import DetectionMetrics
from lopf.eval.tracking import TrackingMetrics
from lopf.io.base import Source
from lopf.io.labels import Labels
from lopf.io.results import ResultsWriter
from lopf.pipeline import Follower
from lopf.types import Frame
from lopf.viz import make_visualizer

log = logging.getLogger(__name__)


@dataclass
class RunSummary:
    folder: Path
    n_frames: int = 0
    n_points: list[int] = field(default_factory=list)
    read_ms: list[float] = field(default_factory=list)
    step_ms: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    skipped: dict[str, int] = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    rrd: Path | None = None
    issues: dict = field(default_factory=dict)

    def table(self) -> list[tuple[str, str]]:
        """(name, value) rows of the end-of-run table."""
        rows = [("frames", str(self.n_frames))]
        if self.n_frames:
            rows += [
                ("points per frame (median)", f"{np.median(self.n_points):.0f}"),
                ("read ms p50 / p95", _p50_p95(self.read_ms)),
                ("step ms p50 / p95", _p50_p95(self.step_ms)),
                ("frames per second", f"{self.n_frames / max(self.wall_s, 1e-9):.1f}"),
            ]
        rows += [(f"skipped: {k}", str(v)) for k, v in self.skipped.items()]
        rows += [(f"issue: {k}", str(v)) for k, v in self.issues.items()]
        trk = self.metrics.get("tracking")
        if trk and trk["frames"]:
            rows.append(("target: tt / ids / swaps", f"{_fmt(trk['tt'])} / {trk['ids']} / {trk['swaps']}"))
            rows.append(
                (
                    "recaptures (correct / wrong)",
                    f"{trk['recaptures']} ({trk['recaptures_correct']} / {trk['recaptures_wrong']})",
                )
            )
            rows.append(("target error RMS (m)", _fmt(trk["target_error_rms_m"])))
            rows.append(("MOTA / MOTP (m) / IDF1", " / ".join(_fmt(trk[k]) for k in ("MOTA", "MOTP_m", "IDF1"))))
        det = self.metrics.get("detection")
        if det and det["frames"]:
            rows.append(("detection PPV / recall / ACC", " / ".join(_fmt(det[k]) for k in ("PPV", "recall", "ACC"))))
            rows.append(("P_LCAS / e (m)", f"{_fmt(det['P_LCAS'])} / {_fmt(det['e_m'])}"))
            rows.append(
                (
                    "clusters / people per frame",
                    f"{det['candidate_clusters_per_frame']:.2f} / {det['people_detected_per_frame']:.2f}",
                )
            )
        return rows


class OfflineRun:
    """`folder` is the run's new results folder (io.results.new_results_dir)."""

    def __init__(
        self,
        source: Source,
        cfg: LopfConfig,
        folder: Path,
        rrd: Path | None = None,
        labels: Labels | None = None,
        start: int = 0,
        n_frames: int | None = None,
    ):
        if rrd is not None and rrd.exists():
            raise LopfError(f"{rrd}: exists already; lopf never overwrites (choose a new name)")
        self.source, self.cfg, self.labels = source, cfg, labels
        self.start, self.stop = start, None if n_frames is None else start + n_frames
        self.folder, self.rrd = folder, rrd

    def run(self, progress=None) -> RunSummary:
        """Run every frame; `progress(advance)` is called once per frame when given."""
        summary = RunSummary(folder=self.folder, rrd=self.rrd)
        writer = ResultsWriter(self.folder, dump_config(self.cfg), Follower.STAGES)
        viz = make_visualizer(self.rrd, self.cfg.viz)
        follower = Follower.from_config(self.cfg)
        coverage = LabelCoverage(self.labels) if self.labels else None
        detection = DetectionMetrics(max_range_m=self.cfg.roi.max_range_m) if self.labels else None
        tracking = TrackingMetrics() if self.labels else None
        t_start = time.perf_counter()
        try:
            for frame, read_ms in self._timed_frames():
                t0 = time.perf_counter()
                result = follower.step(frame)
                summary.step_ms.append((time.perf_counter() - t0) * 1e3)
                writer.write(result, read_ms)
                viz.log_frame(frame, result)
                if coverage:
                    truth = coverage.add(frame, self.labels.get(frame.index))
                    detection.add(frame.xyz, result.clusters, truth)
                    tracking.add(result, truth)
                summary.read_ms.append(read_ms)
                summary.n_points.append(len(frame))
                summary.n_frames += 1
                if progress:
                    progress(1)
        finally:
            summary.wall_s = time.perf_counter() - t_start
            follower.close()
            writer.close()
            viz.close()
        summary.skipped = dict(self.source.skipped)
        summary.issues = dict(follower.issues)
        if follower.odometry.failures:
            summary.issues["odometry failures (extrapolated)"] = follower.odometry.failures
        if coverage:
            cov = coverage.summary()
            if cov["frames_with_stamp_mismatch"]:
                summary.issues["labels of another stamp (not scored)"] = cov["frames_with_stamp_mismatch"]
            if cov["label_entries_unmatched"]:
                summary.issues["label entries for no frame of the run"] = cov["label_entries_unmatched"]
            summary.metrics = {
                "labels": cov,
                "detection": detection.summary(),
                "tracking": tracking.summary(),
                "speed": _speed(summary),
            }
            writer.write_metrics(summary.metrics)
        return summary

    def _timed_frames(self) -> Iterator[tuple[Frame, float]]:
        frames = self.source.frames(self.start, self.stop)
        while True:
            t0 = time.perf_counter()
            frame = next(frames, None)
            if frame is None:
                return
            yield frame, (time.perf_counter() - t0) * 1e3


def _speed(s: RunSummary) -> dict:
    """Frames per second of the whole run and the per-frame latency of the step (ms)."""
    step = np.asarray(s.step_ms) if s.step_ms else np.zeros(1)
    return {
        "fps": s.n_frames / max(s.wall_s, 1e-9),
        "latency_ms_p50": float(np.percentile(step, 50)),
        "latency_ms_p95": float(np.percentile(step, 95)),
    }


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def _p50_p95(values: list[float]) -> str:
    return f"{np.percentile(values, 50):.2f} / {np.percentile(values, 95):.2f}"
