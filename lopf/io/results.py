"""The results folder of a run (DESIGN.md §3): a new folder every time, CSV files per stage, metrics."""

from __future__ import annotations

import csv
import json
from datetime import datetime
from itertools import count
from pathlib import Path

from lopf.types import FrameResult

COLUMNS = {
    "detections.csv": ["frame", "stamp_ns", "x", "y", "z", "score"],
    "tracks.csv": ["frame", "stamp_ns", "track_id", "x", "y", "z", "vx", "vy", "state"],
    "target.csv": ["frame", "stamp_ns", "target_id", "state", "x", "y", "z", "x_w", "y_w", "z_w"],
    "commands.csv": ["frame", "stamp_ns", "v_mps", "w_radps", "reason"],
}


def new_results_dir(base: Path, name: str) -> Path:
    """A folder `base/<date>_<time>_<name>[_k]` that did not exist before."""
    stamp = datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "run"
    for k in count():
        folder = base / (f"{stamp}_{safe}" + (f"_{k}" if k else ""))
        try:
            folder.mkdir(parents=True, exist_ok=False)
            return folder
        except FileExistsError:
            continue
    raise AssertionError("unreachable")


class ResultsWriter:
    """Writes one row per frame (and per detection, track) as results arrive."""

    def __init__(self, folder: Path, config_yaml: str, stages: list[str]):
        self.folder = folder
        (folder / "config.yaml").write_text(config_yaml)
        self._files, self._csv = {}, {}
        frame_cols = ["frame", "stamp_ns", "n_points", "read_ms", *(f"{s}_ms" for s in stages), "total_ms"]
        for name, cols in {"frames.csv": frame_cols, **COLUMNS}.items():
            f = (folder / name).open("w", newline="")
            self._files[name], self._csv[name] = f, csv.writer(f)
            self._csv[name].writerow(cols)
        self.stages = stages

    def write(self, r: FrameResult, read_ms: float) -> None:
        i, t = r.frame_index, r.stamp_ns
        step_ms = [r.timings_ms.get(s, 0.0) for s in self.stages]
        self._csv["frames.csv"].writerow(
            [i, t, r.n_points, _ms(read_ms), *map(_ms, step_ms), _ms(read_ms + sum(step_ms))]
        )
        for d in r.detections:
            self._csv["detections.csv"].writerow([i, t, *_m(d.center_m), f"{d.score:.4f}"])
        for tr in r.tracks:
            self._csv["tracks.csv"].writerow(
                [i, t, tr.track_id, *_m(tr.position_m), *_m(tr.velocity_mps), tr.state.value]
            )
        tg = r.target
        self._csv["target.csv"].writerow(
            [
                i,
                t,
                "" if tg.target_id is None else tg.target_id,
                tg.status.value,
                *_m(tg.position_sensor_m, 3),
                *_m(tg.position_world_m, 3),
            ]
        )
        if r.command is not None:
            c = r.command
            self._csv["commands.csv"].writerow([i, t, f"{c.v_mps:.4f}", f"{c.w_radps:.4f}", c.reason.value])

    def write_metrics(self, metrics: dict) -> Path:
        path = self.folder / "metrics.json"
        path.write_text(json.dumps(metrics, indent=2) + "\n")
        return path

    def close(self) -> None:
        for f in self._files.values():
            f.close()


def _ms(v: float) -> str:
    return f"{v:.3f}"


def _m(v, n: int | None = None) -> list[str]:
    if v is None:
        return [""] * (n or 0)
    return [f"{x:.4f}" for x in v]
