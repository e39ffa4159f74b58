"""Rerun recordings. Entity paths mirror the frames: `world/lidar` is the sensor in the world and
`world/lidar/points` its scan, `world/lidar/clusters` its candidate clusters; `world/detections` (boxes),
`world/tracks`, `world/target` (with `world/target/trajectory`), `world/reid` (the re-identifier's verdicts while
the target is lost) and `world/robot` sit beside it; `log/target` notes every change of the target's state.
Two timelines: `sensor_time` (the frame's stamp) and `frame` (its index)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lopf.config import VizConfig
from lopf.types import Frame, FrameResult

# Anchors of a perceptually ordered colour map (blue -> cyan -> green -> yellow -> red).
_ANCHORS = np.array(
    [[48, 18, 59], [40, 120, 230], [30, 200, 190], [120, 240, 90], [240, 200, 40], [220, 80, 20], [122, 4, 3]],
    dtype=np.float64,
)


_ID_COLOURS = np.array(
    [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [220, 190, 255],
    ],
    dtype=np.uint8,
)


def colormap(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(N, 3) uint8 colours of values scaled from [lo, hi]."""
    s = np.clip((np.asarray(values, np.float64) - lo) / max(hi - lo, 1e-9), 0, 1) * (len(_ANCHORS) - 1)
    i = np.minimum(s.astype(int), len(_ANCHORS) - 2)
    f = (s - i)[:, None]
    return ((1 - f) * _ANCHORS[i] + f * _ANCHORS[i + 1]).astype(np.uint8)


class RerunVisualizer:
    def __init__(self, path: Path, cfg: VizConfig):
        import rerun as rr

        self.rr, self.cfg = rr, cfg
        self.rec = rr.RecordingStream("lopf")
        self.rec.save(str(path))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._trajectory: list[np.ndarray] = []
        self._status = ""
        self._had_verdicts = False

    TRAJECTORY = 300  # positions of the target's trail

    def log_frame(self, frame: Frame, result: FrameResult) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=frame.index)
        rec.set_time("sensor_time", timestamp=frame.stamp_ns * 1e-9)
        pose = result.T_world_sensor
        rec.log("world/lidar", rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
        rec.log(
            "world/lidar/points",
            rr.Points3D(frame.xyz, colors=self._colors(frame.points), radii=self.cfg.point_radius_m),
        )
        cl = result.clusters
        if cl is not None:  # every candidate cluster in a colour of its own; people in red, others grey-blue
            member = cl.labels >= 0
            lab = cl.labels[member]
            colours = np.where(cl.is_person[lab][:, None], [255, 60, 40], _ID_COLOURS[lab % len(_ID_COLOURS)] // 2 + 60)
            rec.log(
                "world/lidar/clusters",
                rr.Points3D(frame.xyz[member], colors=colours.astype(np.uint8), radii=1.5 * self.cfg.point_radius_m),
            )
        boxes = [(d.center_m, d.size_m, d.yaw_rad, f"person {d.score:.2f}") for d in result.detections]
        self._log_boxes("world/detections", pose, boxes)
        self._log_tracks(result)

    def _log_tracks(self, result: FrameResult) -> None:
        """Tracks in their id's colour, the target ringed, its smoothed trajectory, the re-identifier's verdicts."""
        rr, rec = self.rr, self.rec
        live = [t for t in result.tracks if t.state.value in ("confirmed", "lost")]
        if live:
            rec.log(
                "world/tracks",
                rr.Points3D(
                    np.array([t.position_m for t in live]),
                    colors=_ID_COLOURS[np.array([t.track_id for t in live]) % len(_ID_COLOURS)],
                    radii=[0.12 if t.state.value == "confirmed" else 0.06 for t in live],
                    labels=[f"{t.track_id}" + ("" if t.state.value == "confirmed" else " (lost)") for t in live],
                ),
            )
        else:
            rec.log("world/tracks", rr.Clear(recursive=False))
        tg = result.target
        if tg.position_world_m is not None:
            self._trajectory.append(tg.position_world_m.copy())
            del self._trajectory[: -self.TRAJECTORY]
            colour = [40, 220, 60] if tg.status.value in ("tracking", "reacquired") else [240, 160, 20]
            rec.log(
                "world/target",
                rr.Points3D(
                    [tg.position_world_m],
                    colors=[colour],
                    radii=0.25,
                    labels=[f"target {tg.target_id}: {tg.status.value}"],
                ),
            )
            rec.log(
                "world/target/trajectory", rr.LineStrips3D([np.array(self._trajectory)], colors=[colour], radii=0.02)
            )
        if tg.status.value != self._status:
            rec.log("log/target", rr.TextLog(f"target {tg.target_id}: {tg.status.value}"))
            self._status = tg.status.value
        verdicts = getattr(result, "reid_verdicts", None) or []
        if verdicts:
            pos = {t.track_id: t.position_m for t in result.tracks}
            shown = [(i, s) for i, s in verdicts if i in pos]
            if shown:
                rec.log(
                    "world/reid",
                    rr.Points3D(
                        np.array([pos[i] + [0, 0, 1.0] for i, _ in shown]),
                        colors=[[40, 220, 60] if s > 0 else [220, 40, 40] for _, s in shown],
                        radii=0.05,
                        labels=[f"re-id {s:+.2f}" for _, s in shown],
                    ),
                )
        elif self._had_verdicts:
            rec.log("world/reid", rr.Clear(recursive=False))
        self._had_verdicts = bool(verdicts)

    def _log_boxes(self, path: str, pose: np.ndarray, boxes: list) -> None:
        """Boxes given in the sensor frame, logged in the world frame."""
        rr = self.rr
        if not boxes:
            self.rec.log(path, rr.Clear(recursive=False))
            return
        c = np.array([b[0] for b in boxes]) @ pose[:3, :3].T + pose[:3, 3]
        yaw = np.array([b[2] for b in boxes]) + np.arctan2(pose[1, 0], pose[0, 0])
        quats = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], 1)
        self.rec.log(
            path,
            rr.Boxes3D(
                centers=c,
                half_sizes=np.array([b[1] for b in boxes]) / 2,
                quaternions=quats,
                labels=[b[3] for b in boxes],
                colors=[255, 80, 40],
            ),
        )

    def _colors(self, points: np.ndarray) -> np.ndarray:
        by = self.cfg.color_by
        if by == "intensity" and "intensity" in points.dtype.names:
            return colormap(points["intensity"], 0, 100)
        if by == "ring" and "ring" in points.dtype.names:
            return colormap(points["ring"], 0, max(int(points["ring"].max(initial=0)), 1))
        return colormap(points["z"], -2.0, 2.0)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
