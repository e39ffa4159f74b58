"""Visualisers: rerun recordings, or nothing. Chosen once, so the frame loop never asks `if viz`."""

from __future__ import annotations

from pathlib import Path

from lopf.config import VizConfig
from lopf.types import Frame, FrameResult


class NullVisualizer:
    """Logs nothing."""

    def log_frame(self, frame: Frame, result: FrameResult) -> None:
        pass

    def close(self) -> None:
        pass


def make_visualizer(rrd_path: Path | None, cfg: VizConfig | None = None):
    """A RerunVisualizer saving to `rrd_path`, or a NullVisualizer when there is none."""
    if rrd_path is None:
        return NullVisualizer()
    from lopf.viz.rerun_viz import RerunVisualizer

    return RerunVisualizer(rrd_path, cfg or VizConfig())
